"""Database locked past the timeout, or refusing connections: 503 with Retry-After, nothing kept."""

from __future__ import annotations

import contextlib

import pytest
from fastapi.testclient import TestClient
from ingest_helpers import ADMIN, ADMIN_TOKEN, ZAFIRA, error_of, make_batch, post_batch, register
from sqlalchemy import text
from sqlalchemy.engine import make_url

from app.core.config import Settings
from app.core.db import Database
from app.main import create_app


@contextlib.contextmanager
def write_lock_held(url: str):
    """Another connection holding the lock every upload needs."""
    db = Database.from_url(url)
    with db.write() as session:  # on SQLite: BEGIN IMMEDIATE, the database's write lock
        session.execute(text("SELECT 1") if db.engine.dialect.name == "sqlite"
                        else text("LOCK TABLE batches IN ACCESS EXCLUSIVE MODE"))
        yield
    db.dispose()


def test_locked_database_is_503_then_retry_succeeds(database_url):
    settings = Settings(database_url=database_url, admin_token=ADMIN_TOKEN,
                        db_lock_timeout_s=0.3, retry_after_s=7)
    with TestClient(create_app(settings)) as client:
        token = register(client, ZAFIRA)
        batch = make_batch()
        with write_lock_held(database_url):
            response = post_batch(client, token, batch)
        assert response.status_code == 503, response.text
        assert error_of(response)["code"] == "unavailable"
        assert response.headers["Retry-After"] == "7"
        stats = client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).json()["batches"]
        assert stats["count"] == 0
        assert post_batch(client, token, batch).status_code == 201


@pytest.mark.parametrize("database_url", ["postgresql"], indirect=True)
def test_database_refusing_connections_is_503(request, database_url):
    """A PostgreSQL server can refuse connections (an SQLite file cannot)."""
    cluster = request.getfixturevalue("pg_cluster")
    name = make_url(database_url).database
    settings = Settings(database_url=database_url, admin_token=ADMIN_TOKEN, db_lock_timeout_s=0.5)
    with TestClient(create_app(settings)) as client:
        token = register(client, ZAFIRA)
        cluster.execute(f"ALTER DATABASE {name} ALLOW_CONNECTIONS false")
        cluster.execute(f"SELECT pg_terminate_backend(pid) FROM pg_stat_activity "
                        f"WHERE datname = '{name}'")
        try:
            for response in (post_batch(client, token, make_batch()),
                             client.get("/readyz")):
                assert response.status_code == 503, response.text
                assert error_of(response)["code"] == "unavailable"
                assert int(response.headers["Retry-After"]) >= 1
        finally:
            cluster.execute(f"ALTER DATABASE {name} ALLOW_CONNECTIONS true")
        assert post_batch(client, token, make_batch()).status_code == 201
