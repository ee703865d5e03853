"""Migrations and models agree; the service refuses a schema behind head; health probes."""

from __future__ import annotations

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from fastapi.testclient import TestClient
from ingest_helpers import ADMIN_TOKEN
from sqlalchemy import text

from app.core import migrations
from app.core.config import Settings
from app.core.db import make_engine
from app.core.errors import SchemaOutOfDate
from app.main import create_app
from app.models import Base


def test_models_and_migrations_agree(empty_database_url):
    migrations.upgrade(empty_database_url)
    engine = make_engine(empty_database_url)
    with engine.connect() as connection:
        context = MigrationContext.configure(connection, opts={"compare_type": True})
        assert compare_metadata(context, Base.metadata) == []
    assert migrations.current_revision(engine) == migrations.head_revision()
    engine.dispose()


def test_downgrade_to_base_and_up_again(database_url):
    command.downgrade(migrations.alembic_config(database_url), "base")
    engine = make_engine(database_url)
    assert migrations.current_revision(engine) is None
    migrations.upgrade(database_url)
    assert migrations.current_revision(engine) == migrations.head_revision()
    engine.dispose()


def test_service_refuses_to_start_on_schema_behind_head(empty_database_url):
    app = create_app(Settings(database_url=empty_database_url, admin_token=ADMIN_TOKEN))
    with pytest.raises(SchemaOutOfDate, match="run `ridewatch db upgrade`"):
        with TestClient(app):
            pass


def test_readiness_follows_the_schema(database_url):
    with TestClient(create_app(Settings(database_url=database_url))) as client:
        assert client.get("/livez").json() == {"status": "alive", "schema_revision": None}
        ready = client.get("/readyz")
        assert ready.status_code == 200 and ready.json()["schema_revision"] == migrations.head_revision()
        command.downgrade(migrations.alembic_config(database_url), "base")
        response = client.get("/readyz")
        assert response.status_code == 503
        assert "ridewatch db upgrade" in response.json()["error"]["message"]
        assert client.get("/livez").status_code == 200


@pytest.mark.parametrize("database_url", ["postgresql"], indirect=True)
def test_postgresql_stores_samples_out_of_line_without_compressing(database_url):
    """Revision 0005: chunk samples are EXTERNAL (no pglz attempt, which float32 noise never
    passes); downgrading restores PostgreSQL's default, EXTENDED."""
    engine = make_engine(database_url)

    def storage() -> str:
        with engine.connect() as connection:
            return connection.execute(text(
                "SELECT attstorage FROM pg_attribute WHERE attrelid = 'chunks'::regclass "
                "AND attname = 'samples'")).scalar_one()

    assert storage() == "e"
    command.downgrade(migrations.alembic_config(database_url), "0004")
    assert storage() == "x"
    engine.dispose()
