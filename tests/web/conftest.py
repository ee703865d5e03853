"""Browser fixtures: the service under a real uvicorn on a loopback port, Debian's Chromium
driven by Playwright (never a downloaded browser). Outside CI the browser tests skip when
Chromium or Playwright is missing; in CI (``CI=true``) they fail instead."""

from __future__ import annotations

import os
import shutil
import socket
import threading
import time
import urllib.parse
from pathlib import Path

import pytest
import uvicorn

from app.auth.service import issue_token
from app.core import migrations
from app.core.config import Settings
from app.core.db import Database
from app.main import create_app
from app.tools.bench.dashboard import seed_example

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless=new", "--no-sandbox", "--disable-gpu",
                 "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--no-first-run"]
ADMIN_TOKEN = "admin-token-for-browser-tests-0123456789"


def _require(ok: bool, message: str) -> None:
    if not ok:
        if os.environ.get("CI") == "true":
            pytest.fail(message + "; CI must run the browser tests")
        pytest.skip(message)


@pytest.fixture(scope="module")
def browser():
    _require(Path(CHROMIUM).exists() or shutil.which("chromium") is not None,
             "Debian's chromium not installed")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _require(False, "playwright (dev extras) not installed")
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM if Path(CHROMIUM).exists()
                                    else shutil.which("chromium"), args=CHROMIUM_ARGS)
        yield browser
        browser.close()


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    """A seeded database and the service on it under uvicorn: (base URL, database, keys)."""
    path = tmp_path_factory.mktemp("web") / "ridewatch.db"
    url = f"sqlite:///{path}"
    migrations.upgrade(url)
    database = Database.from_url(url)
    fleet = seed_example(database)
    with database.write() as session:
        reader = issue_token(session, "reader", label="ops screen")
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    app = create_app(Settings(database_url=url, admin_token=ADMIN_TOKEN))
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:  # no wall-clock guess: pytest-timeout bounds a hang
        assert thread.is_alive(), "uvicorn did not start"
        time.sleep(0.05)
    yield {"base": f"http://127.0.0.1:{port}", "database": database, "fleet": fleet,
           "reader": reader, "admin": ADMIN_TOKEN}
    server.should_exit = True
    thread.join(10)
    database.dispose()


@pytest.fixture(scope="module")
def screenshots(tmp_path_factory) -> Path:
    """Where screenshots go: $RIDEWATCH_SCREENSHOT_DIR if set (to look at them), else a temp dir."""
    target = os.environ.get("RIDEWATCH_SCREENSHOT_DIR")
    path = Path(target) if target else tmp_path_factory.mktemp("screenshots")
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture
def page(browser, served):
    """A fresh browser context at 1280x900; records page errors (console errors too) and
    refuses, recording it, any request to another host or port than the service's."""
    context = browser.new_context(viewport={"width": 1280, "height": 900})
    page = context.new_page()
    page.errors, page.foreign = [], []
    page.on("console", lambda m: m.type == "error" and page.errors.append(m.text))
    page.on("pageerror", lambda e: page.errors.append(str(e)))
    own = urllib.parse.urlsplit(served["base"]).netloc

    def guard(route):
        if urllib.parse.urlsplit(route.request.url).netloc != own:
            page.foreign.append(route.request.url)
            return route.abort()
        return route.continue_()

    page.route("**/*", guard)
    yield page
    context.close()
