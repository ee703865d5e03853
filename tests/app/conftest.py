"""Service fixtures: an app on the test's database, a registered vehicle, a batch."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from ingest_helpers import ADMIN_TOKEN, ZAFIRA, make_batch, register

from app.cli import main
from app.core.config import Settings, get_settings
from app.core.db import Database
from app.main import create_app


@pytest.fixture
def settings(database_url) -> Settings:
    return Settings(database_url=database_url, admin_token=ADMIN_TOKEN, db_lock_timeout_s=1.0)


@pytest.fixture
def client(settings):
    with TestClient(create_app(settings)) as test_client:
        yield test_client


@pytest.fixture
def database(settings):
    db = Database.from_url(settings.database_url)
    yield db
    db.dispose()


@pytest.fixture
def device_token(client) -> str:
    """The device token of the registered zafira-001."""
    return register(client, ZAFIRA)


@pytest.fixture
def batch() -> dict:
    return make_batch()


@pytest.fixture
def cli(database_url, monkeypatch, capsys):
    """``cli(*argv) -> (status, stdout, stderr)`` on the test's database."""
    monkeypatch.setenv("RIDEWATCH_DATABASE_URL", database_url)
    get_settings.cache_clear()

    def run(*argv: str) -> tuple[int, str, str]:
        status = main(list(argv))
        out, err = capsys.readouterr()
        return status, out, err

    yield run
    get_settings.cache_clear()
