"""The dashboard page in a real headless Chromium against a real uvicorn: sign-in, the fleet
table with a seeded fault, rendered SVG plots, acknowledge (checked in the database), no console
errors and no request leaving the loopback host; cookie, CSRF and security headers."""

from __future__ import annotations

import uuid

import httpx
import pytest

from app.models import Fault

pytestmark = pytest.mark.timeout(120)


def sign_in(page, served, key: str) -> None:
    page.goto(served["base"] + "/dashboard")
    assert page.url.endswith("/dashboard/login")
    page.fill("#api_key", key)
    page.click("button[type=submit]")
    page.wait_for_url(served["base"] + "/dashboard")


def _svg_paths(page) -> int:
    return page.locator("svg.chart path").count()


@pytest.mark.slow
def test_reader_sees_the_fleet_the_fault_and_the_plots(page, served, screenshots):
    sign_in(page, served, served["reader"])
    row = page.locator("table.fleet tr.row-fault")
    assert row.count() == 1 and "zafira-001" in row.inner_text()
    assert row.locator(".badge.status-fault").inner_text() == "fault"
    assert page.locator("table.fleet tr.row-no_recent_data").count() == 1
    assert page.locator("table.faults").inner_text().count("tyre under inflation") == 1
    assert page.locator("button.ack").count() == 0  # a reader cannot acknowledge
    page.screenshot(path=screenshots / "fleet.png", full_page=True)

    page.click("table.fleet a:text('zafira-001')")
    page.wait_for_selector("svg.chart")
    assert "front left" in page.locator("h2").first.inner_text()
    assert page.locator("svg.chart").count() == 5  # 3 trends + 2 transfer functions
    assert _svg_paths(page) >= 9  # one per series: 3 ratios, 2 frequencies, 2 x 2 curves
    prognosis = page.locator("table.prognosis tbody tr")
    assert prognosis.count() == 3  # tyre, damper, spring of the corner shown
    assert "reached" in prognosis.first.inner_text()  # the seeded tyre is 29 % low
    box = page.locator("svg.chart").first.bounding_box()
    assert box["width"] > 300 and box["height"] > 100  # rendered, not collapsed
    page.screenshot(path=screenshots / "vehicle.png", full_page=True)

    page.click("table.faults a:text('tyre under inflation')")
    page.wait_for_selector("table.evidence")
    assert "tyre stiffness ratio" in page.locator("table.evidence").inner_text()
    assert _svg_paths(page) >= 4
    page.screenshot(path=screenshots / "fault.png", full_page=True)
    assert page.errors == [] and page.foreign == []


def test_admin_acknowledges_a_fault(page, served, screenshots):
    fault_id = served["fleet"]["open_fault_id"]
    sign_in(page, served, served["admin"])
    page.goto(f"{served['base']}/dashboard/faults/{fault_id}")
    page.click("button.ack")
    page.wait_for_selector(".message")
    assert "acknowledged" in page.locator(".message").inner_text()
    assert "acknowledged by admin token" in page.locator("p.summary").inner_text()
    page.screenshot(path=screenshots / "fault-acknowledged.png", full_page=True)
    with served["database"].read() as session:
        fault = session.get(Fault, uuid.UUID(fault_id))
        assert fault.status == "acknowledged" and fault.acknowledged_at is not None
        assert fault.acknowledged_by == "admin token (RIDEWATCH_ADMIN_TOKEN)"
    page.goto(served["base"] + "/dashboard")  # still listed, with its status and its size
    row = page.locator(f"table.faults tr[data-fault='{fault_id}']")
    assert row.locator(".badge.status-acknowledged").count() == 1
    assert " ± " in row.inner_text()
    assert page.locator(".tile.status-fault .count").inner_text() == "1"
    assert page.errors == [] and page.foreign == []


def test_session_cookie_csrf_and_headers(page, browser, served):
    sign_in(page, served, served["reader"])
    (cookie,) = [c for c in page.context.cookies() if c["name"] == "rw_session"]
    assert cookie["httpOnly"] and cookie["sameSite"] == "Strict"
    assert served["reader"] not in cookie["value"]
    jar = {"rw_session": cookie["value"]}
    with httpx.Client(base_url=served["base"], cookies=jar) as client:
        page_response = client.get("/dashboard")
        assert page_response.status_code == 200
        headers = page_response.headers
        assert "default-src 'self'" in headers["content-security-policy"]
        assert "frame-ancestors 'none'" in headers["content-security-policy"]
        assert headers["x-content-type-options"] == "nosniff"
        assert headers["referrer-policy"] == "no-referrer"
        fault_id = served["fleet"]["resolved_fault_id"]
        forged = client.post(f"/dashboard/faults/{fault_id}/resolve", content="csrf_token=x",
                             headers={"content-type": "application/x-www-form-urlencoded"})
        assert forged.status_code == 403
        tampered = client.get("/dashboard", cookies={"rw_session": cookie["value"][:-2] + "00"},
                              follow_redirects=False)
        assert tampered.status_code == 303 and tampered.headers["location"] == "/dashboard/login"
