"""Late batches of a car instrumented at all four corners, on SQLite and PostgreSQL.

Such a car sends several batches for the same seconds (nine channels are more than a batch
holds). A batch that arrives after its data time was analysed is analysed at the corners whose
nodes it carries and only where no window has judged the data yet; a batch counts as used (the
ledger retention reads) only once a judged window covered its data. The references: the windows
stored before the late batch arrived (they stay as they are), and the detectors' own calls
(no window judged twice at a corner).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import uuid

import numpy as np
import pytest
from ingest_helpers import ADMIN, ADMIN_TOKEN, upload_all
from sqlalchemy import select

from app.analysis import step
from app.analysis.assembly import BatchSpan, WindowSpan, from_data_s, plan_late_runs
from app.analysis.config import WorkerSettings
from app.analysis.worker import AnalysisWorker
from app.core.config import Settings
from app.core.db import Database
from app.models import AnalysedBatch, AnalysisWindow, Chunk, DetectorStateRecord
from app.ops.retention import apply_retention
from app.tools.gateway_sim import stream_batches
from detectors.windows import UNJUDGED, WINDOW_S
from model.parameters import CORNERS, load_profile
from model.sensors import Channel, SensorStream, simulate_drive

T0 = dt.datetime(2026, 12, 12, 10, 0, tzinfo=dt.UTC)
VEHICLE = "four-corners"
NODES = [{"node_id": f"{kind}-{p}", "sensor": sensor, "position": p, "sensitivity": 1.0}
         for p in CORNERS for kind, sensor in (("vib", "accelerometer"), ("dtps", "tyre_pressure"))
         ] + [{"node_id": "can", "sensor": "speed"}]
DRIVE_S = 240.0
FAR_FUTURE = dt.datetime.now(dt.UTC) + dt.timedelta(days=10_000)


@pytest.fixture
def settings(database_url) -> Settings:
    return Settings(database_url=database_url, admin_token=ADMIN_TOKEN, db_lock_timeout_s=1.0,
                    rate_limit_per_s=1e4, rate_limit_burst=10_000)


@pytest.fixture(scope="module")
def drive() -> SensorStream:
    """4 min at 200 Hz, 60 km/h, healthy, every corner instrumented; float32 as stored."""
    stream = simulate_drive(load_profile(), DRIVE_S, 60.0, positions=CORNERS, rate_hz=200.0,
                            seed=5)
    return dataclasses.replace(stream, channels=tuple(
        dataclasses.replace(c, samples=c.samples.astype(np.float32).astype(float))
        for c in stream.channels))


def _part(stream: SensorStream, keep) -> SensorStream:
    return dataclasses.replace(stream, channels=tuple(c for c in stream.channels if keep(c)))


def _batches(stream: SensorStream, gateway_id: str, batch_s: float) -> list[dict]:
    return list(stream_batches(stream, VEHICLE, T0, nodes=NODES, gateway_id=gateway_id,
                               batch_s=batch_s))


def _register(client) -> str:
    response = client.post("/api/v1/vehicles", json={"vehicle_id": VEHICLE, "nodes": NODES},
                           headers=ADMIN)
    assert response.status_code == 201, response.text
    return response.json()["device_token"]


def _windows(database: Database) -> dict[tuple, tuple]:
    """(position, start) -> (reason, analysed_at, tyre ratio) of every stored window."""
    with database.read() as session:
        rows = session.scalars(select(AnalysisWindow).where(AnalysisWindow.vehicle_id == VEHICLE))
        return {(w.position, w.started_at): (w.reason, w.analysed_at, w.tyre_stiffness_ratio)
                for w in rows}


def _progress_s(database: Database) -> float:
    """The vehicle's baseline progress as stored: moving seconds counted while learning."""
    with database.read() as session:
        return session.scalar(select(DetectorStateRecord.baseline_progress_s).where(
            DetectorStateRecord.vehicle_id == VEHICLE))


def _judged_corners(database: Database) -> set[str]:
    """The corners with a judged window stored."""
    return {p for (p, _), (reason, *_) in _windows(database).items() if reason not in UNJUDGED}


def _ids(batches) -> set[uuid.UUID]:
    return {uuid.UUID(b["batch_id"]) for b in batches}


def _ledger(database: Database) -> set[uuid.UUID]:
    with database.read() as session:
        return set(session.scalars(select(AnalysedBatch.batch_id)))


def _judged_calls(monkeypatch) -> list[tuple[str, dt.datetime]]:
    """Every (corner, window start) the detectors judge from here on (data not missing)."""
    judged, analyse = [], step.analyse_stream

    def spy(*args, **kwargs):
        analysis = analyse(*args, **kwargs)
        judged.extend((p, from_data_s(r.start_s)) for results in analysis.results
                      for p, r in results.items() if r.reason not in UNJUDGED)
        return analysis

    monkeypatch.setattr(step, "analyse_stream", spy)
    return judged


@pytest.mark.slow
def test_a_late_speed_only_batch_is_context_and_replaces_no_window(client, settings, drive,
                                                                   monkeypatch):
    """Speed at 1 Hz in batches of its own, one second each; the second at a window's start
    arrives after that window was judged at every corner (one sample missing is bridged). It
    analyses nothing by itself: no corner's window is judged again or replaced by a too_short
    row, the detector state is untouched, and the batch is not in the ledger, so retention
    keeps it."""
    token = _register(client)
    speed = drive.channel("speed")
    one_hz = Channel("speed", None, 1.0, speed.unit, speed.samples[::10])
    sensors = _batches(_part(drive, lambda c: c.sensor != "speed"), "gw-nodes", 10.0)
    speeds = _batches(SensorStream(drive.start_s, (one_hz,)), "gw-speed", 1.0)
    late = speeds[int(2 * WINDOW_S)]  # data time 60-61 s
    upload_all(client, token, sensors + [b for b in speeds if b is not late])
    worker = AnalysisWorker(Database.from_url(settings.database_url),
                            WorkerSettings(in_process=False), "w")
    worker.run_until_idle()
    before = _windows(worker.database)
    at_late = [before[p, T0 + dt.timedelta(seconds=2 * WINDOW_S)] for p in CORNERS]
    assert [reason for reason, _, _ in at_late] == ["ok"] * 4
    with worker.database.read() as session:
        state = session.get(DetectorStateRecord, VEHICLE).state

    judged = _judged_calls(monkeypatch)
    upload_all(client, token, [late])
    worker.run_until_idle()
    assert judged == [] and _windows(worker.database) == before
    with worker.database.read() as session:
        assert session.get(DetectorStateRecord, VEHICLE).state == state
    assert uuid.UUID(late["batch_id"]) not in _ledger(worker.database)
    apply_retention(worker.database, 1, now=FAR_FUTURE)
    with worker.database.read() as session:
        assert session.scalar(select(Chunk.id).where(
            Chunk.batch_id == uuid.UUID(late["batch_id"]))) is not None
    worker.database.dispose()


@pytest.mark.slow
def test_a_late_batch_of_two_corners_completes_the_windows_of_all_four_once(
        client, settings, drive, monkeypatch):
    """The front corners and the speed travel in one batch, the rear corners in another; the
    rear batches of minute 1-2 arrive after it was analysed, its windows dropout at every
    corner (data missing). Then every corner's windows of that minute are judged, each once;
    the windows judged before are not judged again, and every batch is in the ledger. The
    baseline counts the drive's 240 s of moving time once: the minute whose data is missing
    counts nothing at first, its seconds count when the late batches complete it, and the
    windows judged before count no second time."""
    token = _register(client)
    front = _batches(_part(drive, lambda c: c.position in (None, "front_left", "front_right")),
                     "gw-front", 10.0)
    rear = _batches(_part(drive, lambda c: c.position in ("rear_left", "rear_right")),
                    "gw-rear", 10.0)
    minute = slice(6, 12)  # data time 60-120 s
    held = rear[minute]
    upload_all(client, token, front + [b for b in rear if b not in held])
    worker = AnalysisWorker(Database.from_url(settings.database_url),
                            WorkerSettings(in_process=False), "w")
    worker.run_until_idle()
    starts = [T0 + dt.timedelta(seconds=k * WINDOW_S) for k in range(int(DRIVE_S / WINDOW_S))]
    gap = starts[2:4]
    before = _windows(worker.database)
    assert {before[p, s][0] for p in CORNERS for s in gap} == {"dropout"}
    assert {before[p, s][0] for p in CORNERS for s in starts if s not in gap} == {"ok"}
    assert not _ids(front[minute]) & _ledger(worker.database)  # used by no judged window yet
    assert _progress_s(worker.database) == DRIVE_S - 2 * WINDOW_S

    judged = _judged_calls(monkeypatch)
    upload_all(client, token, held)
    worker.run_until_idle()
    assert sorted(judged) == sorted((p, s) for p in CORNERS for s in gap)
    after = _windows(worker.database)
    assert {after[p, s][0] for p in CORNERS for s in gap} == {"ok"}
    assert {k: v for k, v in after.items() if k[1] not in gap} == {
        k: v for k, v in before.items() if k[1] not in gap}
    assert _ledger(worker.database) == _ids(front + rear)
    assert _progress_s(worker.database) == DRIVE_S
    worker.database.dispose()


def _span(batch_id: str, start_s: float, end_s: float) -> BatchSpan:
    return BatchSpan(batch_id, T0 + dt.timedelta(seconds=start_s),
                     T0 + dt.timedelta(seconds=end_s))


def test_late_runs_are_planned_at_the_corners_carried_over_data_not_judged():
    """Speed alone plans nothing; a corner's run leaves out its judged windows; corners with
    the same free data share a run."""
    speed, nodes = _span("speed", 0, 90), _span("nodes", 0, 90)
    assert plan_late_runs([speed], {}, [], 10) == ([], [])
    judged = [WindowSpan("front_left", T0, T0 + dt.timedelta(seconds=WINDOW_S))]
    carried = {"nodes": frozenset({"front_left", "front_right", "rear_left"})}
    runs, left = plan_late_runs([nodes, speed], carried, judged, 10)
    assert left == []
    assert [((r.start - T0).total_seconds(), (r.end - T0).total_seconds(), r.n_windows,
             r.positions, {b.batch_id for b in r.batches}) for r in runs] == [
        (30.0, 90.0, 2, ("front_left",), {"nodes", "speed"}),
        (0.0, 90.0, 3, ("front_right", "rear_left"), {"nodes", "speed"})]


@pytest.mark.slow
def test_a_corner_judged_late_adds_no_moving_time_twice(client, settings, drive):
    """The front corners and the speed arrive and are analysed (judged at the front corners:
    240 s of moving time counted); the rear corners' batches of the same 240 s arrive after and
    are judged in late runs of their own, which count no second time (without the late runs'
    counted spans the baseline read 480 s)."""
    token = _register(client)
    front = _batches(_part(drive, lambda c: c.position in (None, "front_left", "front_right")),
                     "gw-front", 10.0)
    rear = _batches(_part(drive, lambda c: c.position in ("rear_left", "rear_right")),
                    "gw-rear", 10.0)
    upload_all(client, token, front)
    worker = AnalysisWorker(Database.from_url(settings.database_url),
                            WorkerSettings(in_process=False), "w")
    worker.run_until_idle()
    assert _judged_corners(worker.database) == {"front_left", "front_right"}
    assert _progress_s(worker.database) == DRIVE_S
    upload_all(client, token, rear)
    worker.run_until_idle()
    assert _judged_corners(worker.database) == set(CORNERS)
    assert _progress_s(worker.database) == DRIVE_S
    worker.database.dispose()
