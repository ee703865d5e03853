"""The analysis worker and the read-back API end to end, on SQLite and PostgreSQL.

Simulated drives (model.sensors) are uploaded as contract batches through the HTTP app; the
worker analyses them from the database; the answers are checked against what was simulated
(the fault's kind, corner, size and onset) and against the pure pipeline run in one go
(detectors.pipeline.analyse_stream) as the second method.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import threading
import time
import uuid

import httpx
import numpy as np
import pytest
from ingest_helpers import ADMIN, ZAFIRA, replay_settings, upload_all
from prometheus_client.parser import text_string_to_metric_families
from sqlalchemy import select, text
from test_server import serving

from app.analysis import repository, step
from app.analysis.config import WorkerSettings
from app.analysis.repository import window_starts
from app.analysis.rows import FaultRow, fault_id
from app.analysis.worker import AnalysisWorker
from app.auth.service import issue_token
from app.core.config import Settings
from app.core.db import Database
from app.models import Chunk
from app.ops.retention import apply_retention
from app.tools.demo import demo_drive
from app.tools.gateway_sim import stream_batches
from detectors.pipeline import analyse_stream
from detectors.windows import WINDOW_S
from model.parameters import Faults, load_profile
from model.sensors import Phase, SensorStream, simulate_drive

T0 = dt.datetime(2026, 12, 12, 10, 0, tzinfo=dt.UTC)
VEHICLE = ZAFIRA["vehicle_id"]
ONSET_MIN = 11.0
TYRE_DROP_PCT = 35.0


def _float32(stream: SensorStream) -> SensorStream:
    """The stream as stored (float32 samples)."""
    return dataclasses.replace(stream, channels=tuple(
        dataclasses.replace(c, samples=c.samples.astype(np.float32).astype(float))
        for c in stream.channels))


@pytest.fixture
def settings(database_url) -> Settings:
    return replay_settings(database_url)


@pytest.fixture(scope="module")
def tyre_drive() -> list[dict]:
    """19 min at 200 Hz: healthy, then front-left tyre 35 % under-inflated from minute 11."""
    stream = demo_drive(19.0, "tyre", TYRE_DROP_PCT, ONSET_MIN, rate_hz=200.0, seed=3)
    return list(stream_batches(stream, VEHICLE, T0))


@pytest.fixture(scope="module")
def short_stream() -> SensorStream:
    """7 min at 200 Hz, 60 km/h, healthy."""
    return _float32(simulate_drive(load_profile(), 420.0, 60.0, rate_hz=200.0, seed=4))


def _worker(database_url: str, worker_id: str, **settings) -> AnalysisWorker:
    return AnalysisWorker(Database.from_url(database_url),
                          WorkerSettings(in_process=False, **settings), worker_id)


def _health(client) -> dict:
    response = client.get(f"/api/v1/vehicles/{VEHICLE}/health", headers=ADMIN)
    assert response.status_code == 200, response.text
    return response.json()


def _faults(client, **params) -> list[dict]:
    response = client.get(f"/api/v1/vehicles/{VEHICLE}/faults", headers=ADMIN, params=params)
    assert response.status_code == 200, response.text
    return response.json()["items"]


def _at(text: str) -> dt.datetime:
    return dt.datetime.fromisoformat(text)


@pytest.mark.slow
def test_baseline_learns_then_the_tyre_fault_is_reported_and_reset_relearns(
        client, device_token, settings, tyre_drive):
    worker = _worker(settings.database_url, "w1")
    upload_all(client, device_token, tyre_drive[:30])  # 5 min
    worker.run_until_idle()
    h = _health(client)
    assert _at(h["analyzed_through"]) == T0 + dt.timedelta(minutes=5)
    assert h["baseline"]["status"] == "learning" and h["baseline"]["progress_s"] == 300.0
    assert (h["baseline"]["windows"], h["baseline"]["required_windows"]) == (10, 10)
    assert h["corners"]["front_left"]["status"] == "ok" and h["open_faults"] == 0
    assert h["corners"]["front_left"]["prognosis"] is None  # no baseline to trend against yet
    assert _faults(client) == []

    upload_all(client, device_token, tyre_drive[30:96])  # to 16 min
    worker.run_until_idle()
    h = _health(client)
    assert _at(h["analyzed_through"]) == T0 + dt.timedelta(minutes=16)
    assert h["baseline"]["status"] == "ready"
    assert h["baseline"]["warnings"] == []  # healthy when learned: no cold-start warning
    assert _at(h["baseline"]["ready_at"]) == T0 + dt.timedelta(minutes=10)
    fl = h["corners"]["front_left"]
    assert fl["status"] == "fault" and fl["open_faults"] == ["tyre_under_inflation"]
    assert h["open_faults"] == 1
    # the current wheel hop sits below the baseline's (tyre stiffness falls with pressure)
    assert (fl["peaks"]["wheel_hop"]["frequency_hz"]["value"]
            < 0.97 * fl["baseline"]["wheel_hop_frequency_hz"])
    assert fl["current"]["tyre_stiffness_ratio"]["ci_high"] < fl["baseline"]["tyre_stiffness_ratio"]
    # the latest window carries its ride metrics from the Kalman filter (stored with the window)
    ride = fl["latest_window"]["ride"]
    assert 0.05 < ride["comfort_wk_rms_ms2"] < 5.0 and 0.0 <= ride["near_lift_off_s"] <= WINDOW_S
    assert 1e-4 < ride["tyre_deflection_peak_m"] < 0.05 < ride["suspension_travel_peak_m"] + 0.05
    # prognosis over the 9 windows after the fault's first (which straddles the onset) is none
    # yet (10 needed); the damper's and spring's lines, since the baseline, span minutes
    assert set(fl["prognosis"]) == {"damper_wear", "spring_weakening"}
    damper = fl["prognosis"]["damper_wear"]
    assert (damper["quantity"], damper["limit"], damper["windows"]) == (
        "damping_change_pct", -30.0, 12)
    assert damper["status"] == "too_short" and damper["days_to_limit"] is None

    (fault,) = _faults(client)
    assert (fault["kind"], fault["position"], fault["status"]) == (
        "tyre_under_inflation", "front_left", "open")
    assert abs(fault["estimate"]["pressure_drop_pct"] - TYRE_DROP_PCT) < 5.0
    onset = T0 + dt.timedelta(minutes=ONSET_MIN)
    evidence_from, detected_at = _at(fault["evidence_from"]), _at(fault["detected_at"])
    # data times on the window grid: evidence starts with the fault, confirmed within a minute
    assert onset <= evidence_from < detected_at <= onset + dt.timedelta(minutes=1)
    assert (detected_at - T0).total_seconds() % WINDOW_S == 0.0
    assert _faults(client, status="open") == [fault]
    assert _faults(client, status="resolved") == []

    reset = client.post(f"/api/v1/vehicles/{VEHICLE}/baseline/reset", headers=ADMIN)
    assert reset.status_code == 200, reset.text
    assert reset.json()["baseline"] == {"status": "learning", "progress_s": 0.0,
                                        "required_s": 600.0, "windows": 0,
                                        "required_windows": 10, "started_at": None,
                                        "ready_at": None, "warnings": [],
                                        # the study's table claims its wheelbase: not learned
                                        "wheelbase": {
                                            "status": "registered", "value_m": None,
                                            "ci_low_m": None, "ci_high_m": None,
                                            "profile_m": pytest.approx(4.13), "windows": 0,
                                            "required_windows": 3, "learned_at": None}}
    assert reset.json()["open_faults"] == 0
    (resolved,) = _faults(client, status="resolved")
    assert resolved["fault_id"] == fault["fault_id"] and resolved["resolution"] == "baseline_reset"
    assert _at(resolved["resolved_at"]) == T0 + dt.timedelta(minutes=16)

    upload_all(client, device_token, tyre_drive[96:])  # 3 more minutes, tyre still low
    worker.run_until_idle()
    h = _health(client)
    assert h["baseline"] == {**h["baseline"], "status": "learning", "progress_s": 180.0,
                             "windows": 6}
    assert _at(h["baseline"]["started_at"]) == T0 + dt.timedelta(minutes=16)
    assert h["open_faults"] == 0 and len(_faults(client)) == 1  # nothing raised while learning
    worker.database.dispose()


def test_read_back_needs_a_reader_key_and_a_known_vehicle(client, device_token, database):
    with database.write() as session:
        reader = {"Authorization": f"Bearer {issue_token(session, 'reader')}"}
    device = {"Authorization": f"Bearer {device_token}"}
    base = f"/api/v1/vehicles/{VEHICLE}"
    h = client.get(f"{base}/health", headers=reader)
    assert h.status_code == 200
    assert (h.json()["analyzed_through"], h.json()["baseline"]["status"]) == (None, "learning")
    assert h.json()["corners"]["front_left"]["latest_window"] is None
    assert client.get(f"{base}/faults", headers=reader).json() == {"items": [], "next_cursor": None}
    for path in ("/health", "/faults"):
        assert client.get(base + path).status_code == 401
        assert client.get(base + path, headers={"Authorization": "Bearer nope"}).status_code == 401
        assert client.get(base + path, headers=device).status_code == 403
        assert client.get(f"/api/v1/vehicles/nope{path}", headers=reader).status_code == 404
    assert client.post(f"{base}/baseline/reset", headers=reader).status_code == 403
    assert client.post(f"{base}/baseline/reset", headers=device).status_code == 403
    assert client.post(f"{base}/baseline/reset").status_code == 401
    assert client.post("/api/v1/vehicles/nope/baseline/reset", headers=ADMIN).status_code == 404
    bad = client.get(f"{base}/faults", headers=reader, params={"cursor": "x"})
    assert bad.status_code == 422 and bad.json()["error"]["field"] == "cursor"
    assert client.get(f"{base}/faults", headers=reader,
                      params={"status": "gone"}).status_code == 422


@pytest.mark.slow
def test_a_restarted_worker_resumes_and_matches_the_pipeline_in_one_go(
        client, device_token, settings, short_stream):
    batches = list(stream_batches(short_stream, VEHICLE, T0))
    upload_all(client, device_token, batches[:18])  # 3 min
    first = _worker(settings.database_url, "before-restart")
    assert sum(o.windows for o in first.run_until_idle()) == 180 / WINDOW_S
    first.database.dispose()
    upload_all(client, device_token, batches[18:])
    second = _worker(settings.database_url, "after-restart")
    assert sum(o.windows for o in second.run_until_idle()) == 240 / WINDOW_S
    with second.database.read() as session:
        stored = window_starts(session, VEHICLE)
        rows = session.execute(
            text("SELECT tyre_stiffness_ratio, damper_ratio, spring_ratio FROM analysis_windows "
                 "ORDER BY started_at")).all()
    second.database.dispose()
    n = int(420 / WINDOW_S)
    assert [(s - T0).total_seconds() for _, s, _ in stored] == [WINDOW_S * k for k in range(n)]
    assert [w for _, _, w in stored] == (["before-restart"] * int(180 / WINDOW_S)
                                         + ["after-restart"] * int(240 / WINDOW_S))
    whole = analyse_stream(short_stream, load_profile())
    expected = [(r["front_left"].tyre_stiffness_ratio.value, r["front_left"].damper_ratio.value,
                 r["front_left"].spring_ratio.value) for r in whole.results]
    np.testing.assert_allclose(np.array(rows, float), np.array(expected), rtol=1e-6)
    h = _health(client)
    assert _at(h["analyzed_through"]) == T0 + dt.timedelta(minutes=7)
    assert h["baseline"]["progress_s"] == 420.0


@pytest.mark.slow
def test_two_workers_never_analyse_a_window_twice(client, device_token, settings, short_stream):
    upload_all(client, device_token, stream_batches(short_stream, VEHICLE, T0))
    workers = [_worker(settings.database_url, f"w{i}", max_windows_per_claim=1) for i in (1, 2)]
    outcomes: dict[str, list] = {}
    threads = [threading.Thread(
        target=lambda w=w: outcomes.setdefault(w.worker_id, w.run_until_idle()))
               for w in workers]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    done = [o for out in outcomes.values() for o in out if o.stored]
    assert sum(o.windows for o in done) == 420 / WINDOW_S
    with workers[0].database.read() as session:
        starts = [s for _, s, _ in window_starts(session, VEHICLE)]
    assert len(starts) == len(set(starts)) == 420 / WINDOW_S
    for w in workers:
        w.database.dispose()


@pytest.mark.slow
def test_a_result_from_a_claim_taken_over_is_dropped(client, device_token, settings,
                                                     short_stream, monkeypatch):
    """Worker A stalls after analysing; its claim goes stale and B analyses and stores the same
    windows; A's result is then refused by the state's revision, nothing is stored twice."""
    upload_all(client, device_token, stream_batches(short_stream, VEHICLE, T0))
    a = _worker(settings.database_url, "stalled")
    b = _worker(settings.database_url, "taker", stale_after_s=1e-6)
    analysed, release = threading.Event(), threading.Event()
    original = step.analyse_runs

    def stalling(*args, **kwargs):
        result = original(*args, **kwargs)
        if args[-1] == "stalled":
            analysed.set()
            release.wait(30)
        return result

    monkeypatch.setattr(step, "analyse_runs", stalling)
    outcome_a = []
    thread = threading.Thread(target=lambda: outcome_a.append(a.run_once()))
    thread.start()
    assert analysed.wait(30)
    outcome_b = b.run_once()
    release.set()
    thread.join(30)
    assert outcome_b.stored and outcome_b.windows == 420 / WINDOW_S
    assert outcome_a[0].stored is False
    with b.database.read() as session:
        assert {w for _, _, w in window_starts(session, VEHICLE)} == {"taker"}
    assert sum(o.windows for o in b.run_until_idle()) == 0  # A's data was re-queued: nothing new
    for w in (a, b):
        w.database.dispose()


def _windows_by_reason(client) -> dict[str, float]:
    """``ridewatch_analysis_windows_total`` from ``/metrics``: {reason: windows}."""
    families = text_string_to_metric_families(client.get("/metrics", headers=ADMIN).text)
    return {s.labels["reason"]: s.value for f in families for s in f.samples
            if s.name == "ridewatch_analysis_windows_total"}


@pytest.mark.slow
def test_gaps_split_the_stream_and_late_batches_are_recorded(client, device_token, settings,
                                                             short_stream):
    batches = list(stream_batches(short_stream, VEHICLE, T0))
    worker = _worker(settings.database_url, "w")
    lost = batches[1]  # data 10-20 s
    upload_all(client, device_token, batches[:1] + batches[2:12])  # to 2 min, gap at 10 s
    worker.run_until_idle()
    assert _health(client)["analyzed_through"] is None  # waits: the gap may still be filled
    upload_all(client, device_token, batches[12:])  # data reaches 7 min: the gap is final
    worker.run_until_idle()
    with worker.database.read() as session:
        stored = window_starts(session, VEHICLE)
    starts = [(s - T0).total_seconds() for _, s, _ in stored]
    n = int((420 - 20) / WINDOW_S)  # whole windows from the end of the gap
    assert starts == [0.0] + [20.0 + WINDOW_S * k for k in range(n)]  # 0: the 10 s too short
    with worker.database.read() as session:  # the metric's reference: the windows table
        by_reason = dict(session.execute(text(
            "SELECT reason, count(*) FROM analysis_windows GROUP BY reason")).all())
    assert by_reason["too_short"] == 1 and sum(by_reason.values()) == n + 1
    assert _windows_by_reason(client) == by_reason
    h = _health(client)
    assert _at(h["analyzed_through"]) == T0 + dt.timedelta(seconds=20 + n * WINDOW_S)
    assert h["corners"]["front_left"]["latest_window"]["usable"] is True
    upload_all(client, device_token, [lost])  # arrives after its data time was judged
    worker.run_until_idle()
    h = _health(client)
    assert _at(h["analyzed_through"]) == T0 + dt.timedelta(seconds=20 + n * WINDOW_S)
    # 0-20 s, with the first batch, is still too short for a window: nothing judged, so
    # neither batch counts as used and retention keeps their samples for a later window
    assert h["late_batches"] == 0
    with worker.database.read() as session:
        assert window_starts(session, VEHICLE) == stored
    # the metric counts analyses: the late batch's 0-20 s was analysed again, still too short
    assert _windows_by_reason(client) == {**by_reason, "too_short": 2}
    far_future = dt.datetime.now(dt.UTC) + dt.timedelta(days=10_000)
    apply_retention(worker.database, 1, now=far_future)
    with worker.database.read() as session:
        kept = set(session.scalars(select(Chunk.batch_id).distinct()))
    assert 20 + n * WINDOW_S < 420  # the last batch ends past the cursor: not used yet
    assert kept == {uuid.UUID(b["batch_id"]) for b in (batches[0], lost, batches[-1])}
    worker.database.dispose()


@pytest.mark.slow
def test_late_batches_are_analysed_when_they_arrive_and_kept_until_then(
        client, device_token, settings, short_stream):
    """Minute 1-2 of the drive arrives after the rest was analysed: the worker analyses it as a
    run of its own (two usable windows, the cursor stays at the drive's end); until then
    retention keeps its samples, afterwards it may delete every chunk."""
    batches = list(stream_batches(short_stream, VEHICLE, T0))
    worker = _worker(settings.database_url, "w")
    upload_all(client, device_token, batches[:6] + batches[12:])
    worker.run_until_idle()
    grid = [T0 + dt.timedelta(seconds=k * WINDOW_S) for k in range(int(420 / WINDOW_S))]
    with worker.database.read() as session:
        before = {s for _, s, _ in window_starts(session, VEHICLE)}
    assert before == set(grid[:2] + grid[4:])
    upload_all(client, device_token, batches[6:12])
    far_future = dt.datetime.now(dt.UTC) + dt.timedelta(days=10_000)
    assert apply_retention(worker.database, 1, now=far_future).chunks == 3 * (len(batches) - 6)
    outcomes = worker.run_until_idle()
    assert sum(o.late_batches for o in outcomes) == 6
    h = _health(client)
    assert _at(h["analyzed_through"]) == T0 + dt.timedelta(minutes=7)
    assert h["late_batches"] == 6
    with worker.database.read() as session:
        rows = session.execute(text(
            "SELECT started_at, usable FROM analysis_windows ORDER BY started_at")).all()
        ledger = session.scalar(text("SELECT count(*) FROM analysed_batches"))
    assert [_as_utc(t) for t, _ in rows] == grid
    assert [usable for t, usable in rows if _as_utc(t) in grid[2:4]] == [True, True]
    assert ledger == len(batches)
    assert apply_retention(worker.database, 1, now=far_future).chunks == 3 * 6
    worker.database.dispose()


def _as_utc(t) -> dt.datetime:
    """A timestamp read by raw SQL (a string on SQLite, naive or aware) as aware UTC."""
    t = dt.datetime.fromisoformat(t) if isinstance(t, str) else t
    return t.replace(tzinfo=dt.UTC) if t.tzinfo is None else t


def test_faults_page_newest_first_with_a_cursor(client, device_token, database):
    with database.write() as session:
        repository.upsert_faults(session, [
            FaultRow(fault_id=fault_id(VEHICLE, f"k{i}"), vehicle_id=VEHICLE,
                     fault_key=f"k{i}", kind="damper_wear", position="front_left",
                     status="open" if i % 2 else "resolved",
                     detected_at=T0 + dt.timedelta(minutes=i), evidence_from=T0,
                     resolved_at=None, resolution=None, estimate={"damping_change_pct": -30.0},
                     evidence={}, detector_version="test", updated_at=T0) for i in range(5)])
    seen, cursor = [], None
    while True:
        page = client.get(f"/api/v1/vehicles/{VEHICLE}/faults", headers=ADMIN,
                          params={"limit": 2, **({"cursor": cursor} if cursor else {})}).json()
        seen += [_at(f["detected_at"]) for f in page["items"]]
        if (cursor := page["next_cursor"]) is None:
            break
    assert seen == [T0 + dt.timedelta(minutes=i) for i in (4, 3, 2, 1, 0)]
    assert [f["status"] for f in _faults(client, status="open")] == ["open", "open"]


@pytest.mark.slow
def test_serve_runs_a_worker_in_process(database_url, short_stream):
    """`ridewatch serve` analyses uploads by itself (RIDEWATCH_WORKER_IN_PROCESS defaults on)."""
    with serving(database_url, extra_env={"RIDEWATCH_WORKER_IN_PROCESS": "true",
                                          "RIDEWATCH_WORKER_POLL_INTERVAL_S": "0.1"}) as base:
        token = httpx.post(f"{base}/api/v1/vehicles", json=ZAFIRA, headers=ADMIN
                           ).json()["device_token"]
        for batch in list(stream_batches(short_stream, VEHICLE, T0))[:6]:
            assert httpx.post(f"{base}/api/v1/ingest/batches", json=batch,
                              headers={"Authorization": f"Bearer {token}"}).status_code == 201
        while (h := httpx.get(f"{base}/api/v1/vehicles/{VEHICLE}/health", headers=ADMIN
                              ).json())["analyzed_through"] != "2026-12-12T10:01:00Z":
            time.sleep(0.1)  # pytest-timeout bounds a worker that analyses nothing
    assert _at(h["analyzed_through"]) == T0 + dt.timedelta(minutes=1)


def test_a_corner_with_only_an_accelerometer_is_analysed_and_says_so(client, settings,
                                                                      short_stream):
    """A car registered with a strut-top accelerometer and a speed channel (no DTPS): its
    windows are analysed from the accelerometer alone (none stored as dropout) and /health
    lists the corner's one node with reduced sensitivity."""
    vehicle = dict(ZAFIRA, vehicle_id="accel-only",
                   nodes=[n for n in ZAFIRA["nodes"] if n["sensor"] != "tyre_pressure"])
    token = client.post("/api/v1/vehicles", json=vehicle, headers=ADMIN).json()["device_token"]
    stream = SensorStream(short_stream.start_s, tuple(c for c in short_stream.channels
                                                      if c.sensor != "tyre_pressure"))
    upload_all(client, token, list(stream_batches(stream, "accel-only", T0,
                                               nodes=vehicle["nodes"]))[:12])  # 2 min
    worker = _worker(settings.database_url, "w")
    assert sum(o.windows for o in worker.run_until_idle()) == 120 / WINDOW_S
    worker.database.dispose()
    response = client.get("/api/v1/vehicles/accel-only/health", headers=ADMIN)
    corner = response.json()["corners"]["front_left"]
    assert corner["sensors"] == ["accelerometer"] and corner["reduced_sensitivity"]
    assert corner["latest_window"]["usable"], corner["latest_window"]
    assert 0.3 < corner["current"]["tyre_stiffness_ratio"]["value"] < 3.0


@pytest.mark.slow
def test_a_tyre_already_low_at_registration_is_warned_of_once_the_baseline_is_ready(
        client, device_token, settings):
    """Cold start: the front-left tyre is 30 % low from the first second. The baseline learns
    it as healthy (no fault can open against it), and /health says so: the baseline's warning
    names the corner, the tyre and a pressure drop from the profile near 30 % (+-5 points, a
    window's size error)."""
    stream = _float32(simulate_drive(load_profile(), 660.0, 60.0, rate_hz=200.0, seed=6,
                                     phases=[Phase(0.0, Faults(tyre_pressure_drop_pct={
                                         "front_left": 30.0}))]))
    upload_all(client, device_token, stream_batches(stream, VEHICLE, T0))
    worker = _worker(settings.database_url, "w")
    worker.run_until_idle()
    worker.database.dispose()
    h = _health(client)
    assert h["baseline"]["status"] == "ready" and h["open_faults"] == 0
    (warning,) = h["baseline"]["warnings"]
    assert (warning["position"], warning["parameter"], warning["reference"]) == (
        "front_left", "tyre_stiffness", "profile")
    assert warning["quantity"] == "pressure_drop_pct" and abs(warning["size"] - 30.0) < 5.0
