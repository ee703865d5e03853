"""Crash safety of the analysis: a `ridewatch worker` process SIGKILLed in the middle of a
vehicle's data, after its first committed step, then restarted: no window lost, none analysed
twice, and the detector state carries on as if the worker had never died (every window equals
the pipeline over the whole drive in one go)."""

from __future__ import annotations

import datetime as dt
import os
import signal
import subprocess
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient
from ingest_helpers import ADMIN, ZAFIRA, register, replay_settings, upload_all
from sqlalchemy import func, select, text
from test_analysis import T0, VEHICLE, _float32
from test_server import RIDEWATCH

from app.core.db import Database
from app.main import create_app
from app.models import AnalysisWindow, AnalysisWork
from app.tools.gateway_sim import stream_batches
from detectors.baseline import BASELINE_MOVING_S
from detectors.pipeline import analyse_stream
from detectors.windows import WINDOW_S
from model.parameters import load_profile
from model.sensors import simulate_drive

DRIVE_S = 900.0  # 15 min at 200 Hz: 30 windows
N_WINDOWS = int(DRIVE_S / WINDOW_S)
WINDOWS_PER_STEP = 3


@pytest.fixture(scope="module")
def drive():
    """The drive as stored (float32), and the pipeline over all of it in one go."""
    stream = _float32(simulate_drive(load_profile(), DRIVE_S, 60.0, rate_hz=200.0, seed=5))
    return stream, analyse_stream(stream, load_profile())


def _worker(database_url: str, *args: str, **env: str) -> subprocess.Popen:
    environment = {**os.environ, "RIDEWATCH_DATABASE_URL": database_url,
                   "RIDEWATCH_WORKER_MAX_WINDOWS_PER_CLAIM": str(WINDOWS_PER_STEP),
                   "RIDEWATCH_WORKER_POLL_INTERVAL_S": "0.1", **env}
    return subprocess.Popen([RIDEWATCH, "worker", "--log-level", "warning", *args],
                            env=environment, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)


def _windows(database: Database) -> int:
    with database.read() as session:
        return session.scalar(select(func.count()).select_from(AnalysisWindow))


def _claimed_by(database: Database) -> str | None:
    with database.read() as session:
        return session.scalar(select(AnalysisWork.claimed_by))


@pytest.fixture
def settings(database_url):
    return replay_settings(database_url)


@pytest.mark.slow
def test_worker_sigkilled_mid_analysis_resumes_without_loss_or_repeat(settings, drive):
    stream, whole = drive
    with TestClient(create_app(settings)) as client:
        token = register(client, ZAFIRA)
        upload_all(client, token, stream_batches(stream, VEHICLE, T0, batch_s=60.0))
    database = Database.from_url(settings.database_url)
    try:
        first = _worker(settings.database_url)
        while not (_windows(database) and f":{first.pid}:" in (_claimed_by(database) or "")):
            # pytest-timeout bounds a hang
            assert first.poll() is None, first.stdout.read().decode()
            time.sleep(0.01)
        first.send_signal(signal.SIGKILL)  # a step committed, the next one claimed and under way
        first.wait()
        done = _windows(database)
        assert 0 < done < N_WINDOWS and done % WINDOWS_PER_STEP == 0
        time.sleep(1.1)  # the dead worker's claim is now older than the new worker's stale limit
        second = _worker(settings.database_url, "--until-idle", RIDEWATCH_WORKER_STALE_AFTER_S="1")
        output = second.communicate(timeout=90)[0].decode()
        assert second.returncode == 0, output
        assert f"{N_WINDOWS - done} windows analysed" in output, output

        with database.read() as session:
            repeats = session.execute(text(
                "SELECT vehicle_id, position, started_at, detector_version, count(*) "
                "FROM analysis_windows GROUP BY vehicle_id, position, started_at, "
                "detector_version HAVING count(*) > 1")).all()
            rows = session.execute(
                select(AnalysisWindow.started_at, AnalysisWindow.analysed_by,
                       AnalysisWindow.tyre_stiffness_ratio, AnalysisWindow.damper_ratio,
                       AnalysisWindow.spring_ratio)
                .order_by(AnalysisWindow.started_at)).all()
            pending = session.scalar(select(func.count()).select_from(AnalysisWork))
    finally:
        database.dispose()
    assert repeats == [] and pending == 0
    assert [s for s, *_ in rows] == [T0 + dt.timedelta(seconds=WINDOW_S * k)
                                     for k in range(N_WINDOWS)]
    pids = [int(by.split(":")[1]) for _, by, *_ in rows]
    assert pids == [first.pid] * done + [second.pid] * (N_WINDOWS - done)
    expected = [(r["front_left"].tyre_stiffness_ratio.value, r["front_left"].damper_ratio.value,
                 r["front_left"].spring_ratio.value) for r in whole.results]
    np.testing.assert_allclose(np.array([r[2:] for r in rows], float), np.array(expected),
                               rtol=1e-6)
    with TestClient(create_app(settings)) as client:
        health = client.get(f"/api/v1/vehicles/{VEHICLE}/health", headers=ADMIN).json()
    assert dt.datetime.fromisoformat(health["analyzed_through"]) == T0 + dt.timedelta(
        seconds=DRIVE_S)
    assert health["baseline"]["status"] == "ready"
    assert health["baseline"]["progress_s"] == BASELINE_MOVING_S
