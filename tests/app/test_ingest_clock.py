"""Data times against the server's clock: uploads outside the window are refused, and a batch
stamped far ahead (stored before the check existed) cannot stop the analysis of real data.

The window is set explicitly here (the suite widens it for its fixed December 2026 data),
and every data time is relative to the real clock, so the tests hold on any date.
"""

from __future__ import annotations

import datetime as dt

import pytest
from fastapi.testclient import TestClient
from ingest_helpers import ADMIN, ADMIN_TOKEN, ZAFIRA, error_of, make_batch, post_batch, register
from sqlalchemy import text

from app.analysis.config import WorkerSettings
from app.analysis.repository import window_starts
from app.analysis.worker import AnalysisWorker
from app.core.config import Settings
from app.core.db import Database
from app.ingest import repository, service
from app.ingest.schemas import BatchIn
from app.ingest.writer import commit_group
from app.main import create_app
from app.tools.demo import demo_drive
from app.tools.gateway_sim import rfc3339, stream_batches
from detectors.windows import WINDOW_S

AHEAD_S, AGE_DAYS = 300.0, 30.0


@pytest.fixture
def fleet_settings(database_url) -> Settings:
    """The service with the documented default window (5 minutes ahead, 30 days behind)."""
    return Settings(database_url=database_url, admin_token=ADMIN_TOKEN, db_lock_timeout_s=1.0,
                    rate_limit_per_s=1e4, rate_limit_burst=10_000,
                    max_clock_ahead_s=AHEAD_S, max_data_age_days=AGE_DAYS)


@pytest.fixture
def fleet_client(fleet_settings):
    with TestClient(create_app(fleet_settings)) as test_client:
        yield test_client


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC).replace(microsecond=0)


def test_the_defaults_are_minutes_ahead_and_a_month_behind():
    fields = Settings.model_fields
    assert fields["max_clock_ahead_s"].default == AHEAD_S
    assert fields["max_data_age_days"].default == AGE_DAYS


@pytest.mark.parametrize("offset", [dt.timedelta(days=365 * 74), dt.timedelta(days=1),
                                    dt.timedelta(seconds=AHEAD_S + 60),
                                    dt.timedelta(days=-(AGE_DAYS + 1)), None],
                         ids=["2100", "a-day-ahead", "6-min-ahead", "31-days-old", "1970"])
def test_a_batch_outside_the_window_is_422_naming_started_at(fleet_client, offset):
    token = register(fleet_client, ZAFIRA)
    at = (dt.datetime(1970, 1, 1, tzinfo=dt.UTC) if offset is None
          else _now() + offset)
    response = post_batch(fleet_client, token, make_batch(started_at=rfc3339(at)))
    assert response.status_code == 422, response.text
    assert error_of(response)["field"] == "started_at"
    batches = fleet_client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).json()["batches"]
    assert batches["count"] == 0


def test_buffered_and_slightly_fast_data_is_welcome(fleet_client):
    token = register(fleet_client, ZAFIRA)
    # 29 days old (a gateway that was offline), and a clock 2 minutes fast
    for sequence, offset in enumerate((dt.timedelta(days=-29), dt.timedelta(minutes=2)), 1):
        body = make_batch(sequence=sequence, seed=sequence, started_at=rfc3339(_now() + offset))
        assert post_batch(fleet_client, token, body).status_code == 201


@pytest.mark.slow
def test_a_batch_stamped_2100_does_not_stop_the_analysis_of_real_data(
        fleet_client, fleet_settings):
    """The batch of 2100 is stored as it was before uploads were checked; the real drive (two
    minutes ending now) then arrives batch by batch, analysed after each: every window is
    judged on the data (none too_short) and analyzed_through follows the real data."""
    token = register(fleet_client, ZAFIRA)
    database = Database.from_url(fleet_settings.database_url)
    with database.read() as session:
        nodes = repository.nodes_by_id(session, ZAFIRA["vehicle_id"])
    future = make_batch(sequence=1, started_at="2100-01-01T00:00:00Z")
    (stored,) = commit_group(database, [service.prepare(BatchIn.model_validate(future), nodes,
                                                        service.ANY_DATA_TIME)])
    assert stored.status == "stored"
    t0 = _now() - dt.timedelta(minutes=2)
    drive = demo_drive(2.0, "none", 0.0, 0.0, rate_hz=200.0, seed=4)
    worker = AnalysisWorker(database, WorkerSettings(in_process=False), "w")
    for batch in stream_batches(drive, ZAFIRA["vehicle_id"], t0, first_sequence=2):
        assert post_batch(fleet_client, token, batch).status_code == 201
        worker.run_until_idle()
    health = fleet_client.get("/api/v1/vehicles/zafira-001/health", headers=ADMIN).json()
    assert dt.datetime.fromisoformat(health["analyzed_through"]) == t0 + dt.timedelta(minutes=2)
    assert health["late_batches"] == 0
    with database.read() as session:
        starts = [s for _, s, _ in window_starts(session, ZAFIRA["vehicle_id"])]
        reasons = set(session.scalars(text("SELECT reason FROM analysis_windows")))
    assert starts == [t0 + dt.timedelta(seconds=k * WINDOW_S) for k in range(4)]
    assert "too_short" not in reasons
    database.dispose()
