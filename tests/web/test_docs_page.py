"""/docs and /redoc in a real headless Chromium with every request to a host other than the
service's refused: the documentation renders from the assets installed with the package and
shows every operation of the OpenAPI description."""

from __future__ import annotations

import httpx
import pytest

pytestmark = [pytest.mark.timeout(120), pytest.mark.slow]


def _operations(served) -> list[tuple[str, str]]:
    schema = httpx.get(served["base"] + "/openapi.json").json()
    return [(method, path) for path, ops in schema["paths"].items() for method in ops]


def test_swagger_ui_renders_every_operation_offline(page, served, screenshots):
    page.goto(served["base"] + "/docs")
    page.wait_for_selector(".opblock")
    operations = _operations(served)
    assert page.locator(".opblock").count() == len(operations)
    shown = page.locator(".opblock-summary-path").all_inner_texts()
    assert {p.replace("\u200b", "") for p in shown} == {path for _, path in operations}
    tags = {t["name"] for t in httpx.get(served["base"] + "/openapi.json").json()["tags"]}
    for tag in tags:  # each group with its description
        assert page.locator(f"#operations-tag-{tag}").count() == 1, tag
    page.screenshot(path=screenshots / "docs.png")
    assert page.errors == [] and page.foreign == []


def test_redoc_renders_offline(page, served, screenshots):
    page.goto(served["base"] + "/redoc")
    page.wait_for_selector("h1:has-text('ridewatch')")
    page.wait_for_selector("h2:has-text('Fleet overview')")
    page.screenshot(path=screenshots / "redoc.png")
    # ReDoc's sidebar links its maker's logo from the web; the page's policy refuses it
    # before any request is made (the one console error)
    assert all("violates the following Content Security Policy" in e for e in page.errors)
    assert page.foreign == []
