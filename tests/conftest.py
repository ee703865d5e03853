"""Database fixtures: every database test runs on real SQLite and real PostgreSQL.

PostgreSQL: one throwaway cluster per session (``app.tools.postgres``), a
template database migrated once, and per test a fresh copy of it, dropped
afterwards. SQLite: a migrated template file copied per test. Without
PostgreSQL binaries the PostgreSQL cases skip, except in CI (``CI=true``),
where they fail.
"""

from __future__ import annotations

import itertools
import os
import shutil

import pytest

from app.core import migrations
from app.tools.postgres import ThrowawayPostgres, find_bindir

DATABASES = ("sqlite", "postgresql")
#: The suite's batches carry fixed data times (December 2026), which the service's data-time
#: window (RIDEWATCH_MAX_CLOCK_AHEAD_S, _MAX_DATA_AGE_DAYS: minutes ahead of its clock to 30
#: days behind) refuses as the real clock moves on. The suite widens it to a century each way
#: for every app and server process it starts; the window's own tests set it explicitly.
CENTURY_DAYS = 36525
os.environ.setdefault("RIDEWATCH_MAX_CLOCK_AHEAD_S", str(CENTURY_DAYS * 86400))
os.environ.setdefault("RIDEWATCH_MAX_DATA_AGE_DAYS", str(CENTURY_DAYS))
_counter = itertools.count()


@pytest.fixture(scope="session")
def pg_cluster():
    if find_bindir() is None:
        message = "PostgreSQL binaries not found (Debian package postgresql)"
        if os.environ.get("CI") == "true":
            pytest.fail(message + "; CI must run the PostgreSQL tests")
        pytest.skip(message)
    with ThrowawayPostgres() as cluster:
        migrations.upgrade(cluster.create_database("ridewatch_template"))
        yield cluster


@pytest.fixture(scope="session")
def sqlite_template(tmp_path_factory):
    path = tmp_path_factory.mktemp("sqlite-template") / "template.db"
    migrations.upgrade(f"sqlite:///{path}")
    return path


def _fresh_database(request, tmp_path, migrated: bool) -> str:
    kind = request.param
    if kind == "sqlite":
        path = tmp_path / "ridewatch.db"
        if migrated:
            shutil.copy(request.getfixturevalue("sqlite_template"), path)
        return f"sqlite:///{path}"
    cluster: ThrowawayPostgres = request.getfixturevalue("pg_cluster")
    name = f"test_{os.getpid()}_{next(_counter)}"
    url = cluster.create_database(name, template="ridewatch_template" if migrated else None)
    request.addfinalizer(lambda: cluster.drop_database(name))
    return url


@pytest.fixture(params=DATABASES)
def database_url(request, tmp_path) -> str:
    """URL of a fresh database migrated to head, SQLite and PostgreSQL in turn."""
    return _fresh_database(request, tmp_path, migrated=True)


@pytest.fixture(params=DATABASES)
def empty_database_url(request, tmp_path) -> str:
    """URL of a fresh database with no schema at all, SQLite and PostgreSQL in turn."""
    return _fresh_database(request, tmp_path, migrated=False)


def pytest_collection_modifyitems(items):
    for item in items:
        params = getattr(getattr(item, "callspec", None), "params", {})
        if "postgresql" in (params.get("database_url"), params.get("empty_database_url")):
            item.add_marker(pytest.mark.postgres)
