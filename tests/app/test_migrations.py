"""Migrations and models agree; the service refuses a schema behind head; health probes."""

from __future__ import annotations

import datetime as dt
import uuid

import pytest
from alembic import command
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext
from fastapi.testclient import TestClient
from ingest_helpers import ADMIN_TOKEN
from sqlalchemy import insert, select, text

from app.core import migrations
from app.core.config import Settings
from app.core.db import make_engine
from app.core.errors import SchemaOutOfDate
from app.main import create_app
from app.models import (
    AnalysedBatch,
    AnalysisWindow,
    AnalysisWindowCount,
    AnalysisWork,
    Base,
    Batch,
    Vehicle,
)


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
        assert ready.status_code == 200
        assert ready.json()["schema_revision"] == migrations.head_revision()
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


def test_late_batches_left_unanalysed_are_queued_for_the_worker(database_url):
    """Revision 0006: a ledger row ``late`` of the old meaning (left unanalysed) leaves the
    ledger, and its vehicle's work row is widened back to its data, so the worker analyses it."""
    command.downgrade(migrations.alembic_config(database_url), "0005")
    engine = make_engine(database_url)
    t0 = dt.datetime(2026, 12, 12, 10, tzinfo=dt.UTC)
    late_id, analysed_id = uuid.uuid4(), uuid.uuid4()
    with engine.begin() as connection:
        connection.execute(insert(Vehicle.__table__), [{"vehicle_id": "v", "profile": "p",
                                                        "parameters": {}, "registered_at": t0}])
        connection.execute(insert(Batch.__table__), [
            {"batch_id": batch_id, "vehicle_id": "v", "gateway_id": "g", "sequence": k,
             "started_at": t0 + dt.timedelta(minutes=k),
             "ended_at": t0 + dt.timedelta(minutes=k, seconds=10), "n_samples": 1,
             "fingerprint": "f", "late": False, "gap_before": 0, "received_at": t0}
            for k, batch_id in ((1, late_id), (2, analysed_id))])
        connection.execute(insert(AnalysedBatch.__table__), [
            {"batch_id": late_id, "vehicle_id": "v", "status": "late", "recorded_at": t0},
            {"batch_id": analysed_id, "vehicle_id": "v", "status": "analysed",
             "recorded_at": t0}])
        connection.execute(insert(AnalysisWork.__table__), [
            {"vehicle_id": "v", "pending_from": t0 + dt.timedelta(minutes=5),
             "pending_until": t0 + dt.timedelta(minutes=6), "pending_batches": 1,
             "version": 3, "enqueued_at": t0}])
    migrations.upgrade(database_url)
    with engine.connect() as connection:
        ledger = connection.execute(select(AnalysedBatch.__table__.c.batch_id)).scalars().all()
        work = connection.execute(select(AnalysisWork.__table__)).one()
    engine.dispose()
    assert ledger == [analysed_id]
    assert (work.pending_from, work.pending_until) == (t0 + dt.timedelta(minutes=1),
                                                      t0 + dt.timedelta(minutes=6))
    assert (work.pending_batches, work.version) == (2, 4)


def test_window_counts_start_from_the_stored_windows(database_url):
    """Revision 0010: the per-reason counters start at the windows already stored."""
    command.downgrade(migrations.alembic_config(database_url), "0009")
    engine = make_engine(database_url)
    t0 = dt.datetime(2026, 12, 12, 10, tzinfo=dt.UTC)
    reasons = ["ok", "ok", "ok", "stationary", "no_speed"]
    with engine.begin() as connection:
        connection.execute(insert(Vehicle.__table__), [
            {"vehicle_id": v, "profile": "p", "parameters": {}, "registered_at": t0}
            for v in ("a", "b")])
        connection.execute(insert(AnalysisWindow.__table__), [
            {"vehicle_id": vehicle_id, "position": "front_left",
             "started_at": t0 + dt.timedelta(minutes=k), "ended_at": t0 + dt.timedelta(
                 minutes=k + 1), "detector_version": "v", "usable": reason == "ok",
             "reason": reason, "analysed_by": "w", "analysed_at": t0}
            for vehicle_id in ("a", "b") for k, reason in enumerate(reasons)
            if vehicle_id == "a" or reason == "ok"])
    migrations.upgrade(database_url)
    with engine.connect() as connection:
        counts = connection.execute(select(AnalysisWindowCount.__table__)).all()
    engine.dispose()
    assert sorted((c.vehicle_id, c.reason, c.windows) for c in counts) == [
        ("a", "no_speed", 1), ("a", "ok", 3), ("a", "stationary", 1), ("b", "ok", 3)]
