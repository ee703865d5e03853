"""Batch re-analysis (app.jobs) on SQLite and PostgreSQL: versions, switch-over, resumption.

Simulated drives (model.sensors via app.tools.demo) are stored through the ingest service.
The references: the online worker's results on the same data (same detector version: the same
windows and faults), an uninterrupted job (for a job killed half-way), and the simulated fault
itself (its corner, kind and onset) for the baseline kept or learned again.
"""

from __future__ import annotations

import datetime as dt
import json
import time

import numpy as np
import pytest
from sqlalchemy import func, select, update

from app.analysis import readback as analysis
from app.analysis.config import WorkerSettings
from app.analysis.worker import AnalysisWorker
from app.core.db import Database
from app.jobs import service
from app.jobs.schemas import ReanalysisIn
from app.models import (
    AnalysisWindow,
    AnalysisWindowCount,
    Batch,
    Chunk,
    DetectorStateRecord,
    Fault,
    utcnow,
)
from app.tools.bench.reanalysis import register_vehicle, store_stream
from app.tools.demo import demo_drive
from detectors.version import DETECTOR_VERSION
from detectors.windows import WINDOW_S
from model.sensors import SensorStream

T0 = dt.datetime(2026, 12, 12, 10, 0, tzinfo=dt.UTC)
ONSET_MIN = 11.0
DRIVE_MIN = 19.0
#: Analysis windows of the drive (and per minute).
N = round(DRIVE_MIN * 60.0 / WINDOW_S)
PER_MIN = round(60.0 / WINDOW_S)
SHORT_MIN = 7.0
WINDOW_VALUES = ("tyre_stiffness_ratio", "damper_ratio", "spring_ratio", "wheel_hop_frequency_hz",
                 "body_frequency_hz", "mean_speed_kmh")


@pytest.fixture(scope="module")
def tyre_drive() -> SensorStream:
    """19 min at 200 Hz: healthy, then the front-left tyre 35 % under-inflated from minute 11."""
    return demo_drive(DRIVE_MIN, "tyre", 35.0, ONSET_MIN, rate_hz=200.0, seed=3)


@pytest.fixture(scope="module")
def short_drive() -> SensorStream:
    """7 min at 200 Hz, healthy."""
    return demo_drive(SHORT_MIN, "none", 0.0, 0.0, rate_hz=200.0, seed=4)


@pytest.fixture
def database(database_url):
    db = Database.from_url(database_url)
    yield db
    db.dispose()


def _store(database: Database, stream: SensorStream, *vehicle_ids: str) -> None:
    for vehicle_id in vehicle_ids:
        register_vehicle(database, vehicle_id)
        store_stream(database, vehicle_id, stream, T0)


def _analyse_online(database: Database) -> None:
    AnalysisWorker(database, WorkerSettings(in_process=False), "online").run_until_idle()


def _job(database: Database, **request) -> int:
    with database.write() as session:
        return service.create_job(session, ReanalysisIn(**request)).job_id


def _windows(database: Database, vehicle_id: str, version: str) -> list[tuple]:
    with database.read() as session:
        rows = session.scalars(select(AnalysisWindow).where(
            AnalysisWindow.vehicle_id == vehicle_id, AnalysisWindow.detector_version == version)
            .order_by(AnalysisWindow.position, AnalysisWindow.started_at)).all()
    return [(w.position, w.started_at, w.ended_at, w.usable, w.reason,
             *(np.nan if getattr(w, k) is None else getattr(w, k) for k in WINDOW_VALUES))
            for w in rows]


def _faults(database: Database, vehicle_id: str, version: str) -> list[tuple]:
    with database.read() as session:
        rows = session.scalars(select(Fault).where(
            Fault.vehicle_id == vehicle_id, Fault.detector_version == version)
            .order_by(Fault.fault_key)).all()
    return [(f.fault_key, f.kind, f.position, f.status, f.detected_at, f.evidence_from,
             f.estimate) for f in rows]


def _assert_same_windows(a: list[tuple], b: list[tuple]) -> None:
    assert [w[:5] for w in a] == [w[:5] for w in b]
    np.testing.assert_allclose(np.array([w[5:] for w in a], float),
                               np.array([w[5:] for w in b], float), rtol=1e-9)


def _assert_same_faults(a: list[tuple], b: list[tuple]) -> None:
    assert [f[:6] for f in a] == [f[:6] for f in b]
    for fa, fb in zip(a, b):
        assert fa[6].keys() == fb[6].keys()
        np.testing.assert_allclose([fa[6][k] for k in fa[6]], [fb[6][k] for k in fa[6]], rtol=1e-9)


def _grid(start: dt.datetime, n: int) -> list[dt.datetime]:
    """The start times of n whole windows from ``start``."""
    return [start + dt.timedelta(seconds=k * WINDOW_S) for k in range(n)]


def _health(database: Database, vehicle_id: str):
    with database.read() as session:
        return analysis.health(session, vehicle_id)


@pytest.mark.slow
def test_a_reanalysis_reproduces_the_online_results_and_switches_over_when_done(
        database, database_url, tyre_drive, short_drive, monkeypatch):
    _store(database, tyre_drive, "car-a")
    _analyse_online(database)
    online_windows = _windows(database, "car-a", DETECTOR_VERSION)
    online_faults = _faults(database, "car-a", DETECTOR_VERSION)
    assert len(online_windows) == N and [f[1] for f in online_faults] == ["tyre_under_inflation"]
    job_id = _job(database)
    version = service.job_version(job_id)
    seen_during = []

    def while_running(progress) -> None:  # what the queries answer while the job runs
        if 0 < progress.windows_done < progress.windows_total:
            h = _health(database, "car-a")
            with database.read() as session:
                page = analysis.faults(session, "car-a", None, 50, None)
            seen_during.append((h.detector_version, {f.detector_version for f in page.items},
                                len(_windows(database, "car-a", version))))

    monkeypatch.setattr(service, "CHUNK_WINDOWS", 5)
    out = service.run_job(database_url, job_id, workers=0, on_progress=while_running)
    assert seen_during, "no progress seen while the job ran"
    for health_version, fault_versions, new_windows in seen_during:
        assert (health_version, fault_versions) == (DETECTOR_VERSION, {DETECTOR_VERSION})
        assert new_windows > 0  # written alongside, not yet in use
    assert out.status == "done" and out.version == version
    s = out.summary
    assert (s.vehicles, s.switched, s.windows, s.faults_opened) == (1, 1, N, 1)

    _assert_same_windows(_windows(database, "car-a", version), online_windows)
    _assert_same_faults(_faults(database, "car-a", version), online_faults)
    h = _health(database, "car-a")
    assert h.detector_version == version and h.open_faults == 1
    assert h.analyzed_through == T0 + dt.timedelta(minutes=DRIVE_MIN)
    with database.read() as session:
        (fault,) = analysis.faults(session, "car-a", None, 50, None).items
    assert fault.detector_version == version and fault.kind == "tyre_under_inflation"
    assert len(_windows(database, "car-a", DETECTOR_VERSION)) == N  # the old one stays
    with database.read() as session:  # the windows metric counts the online analysis only
        counted = session.scalar(select(func.sum(AnalysisWindowCount.windows)))
    assert counted == N

    with database.write() as session:
        assert service.prune(session) == (N, 1)
    assert _windows(database, "car-a", DETECTOR_VERSION) == []
    assert len(_windows(database, "car-a", version)) == N
    # the online worker carries on under the new version
    store_stream(database, "car-a", short_drive, T0 + dt.timedelta(minutes=DRIVE_MIN),
                 first_sequence=200)
    _analyse_online(database)
    assert len(_windows(database, "car-a", version)) == N + round(SHORT_MIN * PER_MIN)
    assert _windows(database, "car-a", DETECTOR_VERSION) == []


@pytest.mark.slow
def test_a_job_killed_half_way_resumes_without_duplicates_or_gaps(
        database, database_url, tyre_drive, short_drive, monkeypatch):
    _store(database, tyre_drive, "car-a")
    _store(database, short_drive, "car-b")
    n_b = round(SHORT_MIN * PER_MIN)
    reference = _job(database)
    service.run_job(database_url, reference, workers=0)

    monkeypatch.setattr(service, "CHUNK_WINDOWS", 5)
    chunks_a, chunks_b = -(-N // 5), -(-n_b // 5)
    calls = []
    original = service.analyse_runs

    def crashing(*args, **kwargs):
        calls.append(args[0])
        if len(calls) == chunks_a + 2:  # car-a done, car-b in its second chunk
            raise RuntimeError("simulated crash")
        return original(*args, **kwargs)

    monkeypatch.setattr(service, "analyse_runs", crashing)
    request = {"vehicles": ["car-b", "car-a"]}
    killed = _job(database, **request)
    with pytest.raises(RuntimeError, match="simulated crash"):
        service.run_job(database_url, killed, workers=0)
    with database.read() as session:
        status = service.job_status(session, killed)
    assert status.status == "failed" and status.error == "RuntimeError: simulated crash"
    for vehicle_id in ("car-a", "car-b"):  # nothing switched: the reference is still in use
        assert _health(database, vehicle_id).detector_version == service.job_version(reference)

    with database.write() as session:  # started again with the same request: the same job
        again = service.create_job(session, ReanalysisIn(**request), resume=True)
    assert again.job_id == killed
    calls.clear()
    out = service.run_job(database_url, killed, workers=0)
    assert len(calls) == chunks_b - 1  # car-b's remaining chunks only
    assert out.status == "done" and out.summary.windows == N + n_b and out.summary.switched == 2
    for vehicle_id, n in (("car-a", N), ("car-b", n_b)):
        resumed = _windows(database, vehicle_id, out.version)
        starts = [w[1] for w in resumed]
        assert starts == _grid(T0, n)  # no gap, nothing twice
        _assert_same_windows(resumed,
                             _windows(database, vehicle_id, service.job_version(reference)))
        _assert_same_faults(_faults(database, vehicle_id, out.version),
                            _faults(database, vehicle_id, service.job_version(reference)))
        assert _health(database, vehicle_id).detector_version == out.version


@pytest.mark.slow
def test_rebaseline_learns_the_baseline_again_from_since(database, database_url, tyre_drive):
    """From the onset on, the baseline in use (healthy) finds the tyre again within minutes;
    learned again from the onset, the low tyre is the new baseline: no fault, still learning
    (8 of the 10 minutes)."""
    _store(database, tyre_drive, "car-a")
    _analyse_online(database)
    onset = T0 + dt.timedelta(minutes=ONSET_MIN)
    kept = service.run_job(database_url, _job(database, since=onset), workers=0)
    (fault,) = _faults(database, "car-a", kept.version)
    assert fault[1:4] == ("tyre_under_inflation", "front_left", "open")
    assert onset <= fault[5] < fault[4] <= onset + dt.timedelta(minutes=5)
    assert _health(database, "car-a").baseline.status == "ready"

    relearned = service.run_job(database_url, _job(database, since=onset, rebaseline=True),
                                workers=0)
    assert relearned.summary.faults_opened == 0
    assert _faults(database, "car-a", relearned.version) == []
    h = _health(database, "car-a")
    assert h.detector_version == relearned.version and h.open_faults == 0
    assert (h.baseline.status, h.baseline.progress_s) == ("learning", 480.0)
    assert h.baseline.started_at == onset
    assert [w[1] for w in _windows(database, "car-a", relearned.version)] == _grid(
        onset, round((DRIVE_MIN - ONSET_MIN) * PER_MIN))


@pytest.mark.slow
def test_until_stops_the_job_and_the_online_worker_carries_on_under_the_new_version(
        database, database_url, tyre_drive):
    _store(database, tyre_drive, "car-a")
    _analyse_online(database)
    with database.write() as session:  # an operator acknowledged the online fault
        session.execute(update(Fault).values(status="acknowledged", acknowledged_by="admin:1",
                                             acknowledged_at=T0 + dt.timedelta(hours=2)))
    out = service.run_job(database_url, _job(database, until=T0 + dt.timedelta(minutes=16)),
                          workers=0)
    assert out.summary.windows == 16 * PER_MIN
    h = _health(database, "car-a")
    assert (h.detector_version, h.analyzed_through) == (out.version, T0 + dt.timedelta(minutes=16))
    (fault,) = _faults(database, "car-a", out.version)
    with database.read() as session:
        (carried,) = analysis.faults(session, "car-a", None, 50, None).items
    assert (carried.status, carried.acknowledged_by) == ("acknowledged", "admin:1")
    _analyse_online(database)  # the rest was queued for the online worker at the switch
    _assert_same_windows(_windows(database, "car-a", out.version),
                         _windows(database, "car-a", DETECTOR_VERSION))
    assert _health(database, "car-a").late_batches == 0


@pytest.mark.slow
def test_dask_local_cluster_gives_the_same_results_as_the_process_pool(
        database, database_url, tyre_drive, short_drive):
    from dask.distributed import LocalCluster

    _store(database, tyre_drive, "car-a")
    _store(database, short_drive, "car-b")
    n_b = round(SHORT_MIN * PER_MIN)
    pool = service.run_job(database_url, _job(database), workers=2)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        on_dask = service.run_job(database_url, _job(database),
                                  dask_address=cluster.scheduler_address)
    assert pool.summary.windows == on_dask.summary.windows == N + n_b
    for vehicle_id in ("car-a", "car-b"):
        _assert_same_windows(_windows(database, vehicle_id, on_dask.version),
                             _windows(database, vehicle_id, pool.version))
        _assert_same_faults(_faults(database, vehicle_id, on_dask.version),
                            _faults(database, vehicle_id, pool.version))
    with database.read() as session:
        stored = session.execute(select(func.count()).select_from(AnalysisWindow)).scalar_one()
        assert stored == 2 * (N + n_b)


@pytest.mark.slow
def test_the_api_starts_a_job_and_reports_queued_running_failed_and_done(
        client, database, database_url, tyre_drive, monkeypatch):
    from ingest_helpers import ADMIN

    from app.auth.service import issue_token

    monkeypatch.setenv("RIDEWATCH_REANALYSIS_IN_PROCESS", "false")  # queued until run below
    _store(database, tyre_drive, "car-a")
    with database.write() as session:
        reader = {"Authorization": f"Bearer {issue_token(session, 'reader')}"}
    assert client.post("/api/v1/reanalysis", json={}).status_code == 401
    assert client.post("/api/v1/reanalysis", json={}, headers=reader).status_code == 403
    for body, field in (({"vehicles": ["nope"]}, "vehicles[0]"),
                        ({"since": "2026-12-12T10:00:00"}, "since"),
                        ({"since": "0001-01-01T00:00:00+01:00"}, "since"),
                        ({"until": "9999-12-31T23:59:59-01:00"}, "until"),
                        ({"since": "2026-12-12T11:00:00Z", "until": "2026-12-12T10:00:00Z"}, None),
                        ({"vehicles": []}, "vehicles")):
        bad = client.post("/api/v1/reanalysis", json=body, headers=ADMIN)
        assert bad.status_code == 422, (body, bad.text)
        assert bad.json()["error"].get("field") == field, bad.json()

    started = client.post("/api/v1/reanalysis", json={"vehicles": ["car-a"]}, headers=ADMIN)
    assert started.status_code == 202, started.text
    job_id = started.json()["job_id"]
    assert started.json() == {"job_id": job_id, "status": "queued",
                              "location": f"/api/v1/reanalysis/{job_id}"}
    url = f"/api/v1/reanalysis/{job_id}"
    assert client.get(url).status_code == 401
    assert client.get(url, headers=reader).status_code == 403
    assert client.get("/api/v1/reanalysis/9999", headers=ADMIN).status_code == 404
    queued = client.get(url, headers=ADMIN).json()
    assert (queued["status"], queued["version"], queued["vehicles"]) == (
        "queued", service.job_version(job_id), ["car-a"])
    assert queued["progress"] is None and queued["summary"] is None

    def broken(*args, **kwargs):
        raise RuntimeError("detectors unavailable")

    with monkeypatch.context() as patch:
        patch.setattr(service, "analyse_runs", broken)
        with pytest.raises(RuntimeError):
            service.run_job(database_url, job_id, workers=0)
    failed = client.get(url, headers=ADMIN).json()
    assert (failed["status"], failed["error"]) == ("failed", "RuntimeError: detectors unavailable")

    seen = []
    service.run_job(database_url, job_id, workers=0,
                    on_progress=lambda _: seen.append(client.get(url, headers=ADMIN).json()))
    assert {s["status"] for s in seen} == {"running"}
    assert {(s["progress"]["vehicles_total"], s["progress"]["windows_total"]) for s in seen} == {
        (1, N)}
    assert seen[-1]["progress"] == {"vehicles_done": 1, "vehicles_total": 1,
                                    "windows_done": N, "windows_total": N}
    done = client.get(url, headers=ADMIN).json()
    assert done["status"] == "done" and done["error"] is None and done["progress"] is None
    assert {k: done["summary"][k] for k in ("version", "vehicles", "switched", "windows",
                                            "faults_opened")} == {
        "version": service.job_version(job_id), "vehicles": 1, "switched": 1, "windows": N,
        "faults_opened": 1}

    # run by the service itself (a thread, tasks in-process here)
    monkeypatch.setenv("RIDEWATCH_REANALYSIS_IN_PROCESS", "true")
    monkeypatch.setenv("RIDEWATCH_REANALYSIS_WORKERS", "0")
    second = client.post("/api/v1/reanalysis", json={}, headers=ADMIN).json()["job_id"]
    while (status := client.get(f"/api/v1/reanalysis/{second}", headers=ADMIN).json())[
            "status"] in ("queued", "running"):  # pytest-timeout bounds a job that never ends
        time.sleep(0.1)
    assert status["status"] == "done" and status["summary"]["windows"] == N
    health = client.get("/api/v1/vehicles/car-a/health", headers=ADMIN).json()
    assert health["detector_version"] == service.job_version(second)


@pytest.mark.slow
def test_the_command_line_runs_lists_and_prunes(database, database_url, short_drive,
                                                        capsys):
    from app.cli import main

    _store(database, short_drive, "car-a")
    _analyse_online(database)
    n = round(SHORT_MIN * PER_MIN)
    base = ["reanalyze", "--database", database_url, "--workers", "0"]
    assert main(base + ["--since", "2026-12-12T10:00:00"]) == 2
    assert "has no time zone" in capsys.readouterr().err
    assert main(base + ["--vehicle", "nope"]) == 2
    assert "no vehicle 'nope'" in capsys.readouterr().err
    assert main(base + ["--vehicle", "car-a"]) == 0
    out, err = capsys.readouterr()
    version = service.job_version(int(out.split()[1]))
    assert f"1 vehicles (1 switched to {version}), {n} windows" in out
    assert "100.0 %" in err and f"windows {n}/{n}" in err  # the progress (a line per 10 %)
    assert main(base[:3] + ["--versions"]) == 0
    listed = [line.split() for line in capsys.readouterr().out.splitlines()[1:]]
    assert listed == [["car-a", DETECTOR_VERSION, str(n), "0"],
                      ["car-a", version, str(n), "0", "*"]]
    assert main(base[:3] + ["--prune"]) == 0
    assert f"pruned {n} windows and 0 faults" in capsys.readouterr().out
    assert _windows(database, "car-a", DETECTOR_VERSION) == []

    # --json: the finished job as the service reports it, the versions and the prune counts
    assert main(base + ["--vehicle", "car-a", "--new", "--json"]) == 0
    out, err = capsys.readouterr()
    job = json.loads(out)
    with database.read() as session:
        assert job == json.loads(service.job_status(session, job["job_id"]).model_dump_json())
    assert job["status"] == "done" and job["summary"]["windows"] == n and "100.0 %" in err
    assert main(base[:3] + ["--versions", "--json"]) == 0
    listed = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [(v["version"], v["windows"], v["active"]) for v in listed] == [
        (version, n, False), (job["version"], n, True)]
    assert main(base[:3] + ["--prune", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == {"windows": n, "faults": 0}
    assert _windows(database, "car-a", version) == []


@pytest.mark.slow
def test_the_online_worker_moves_on_to_new_detectors_and_keeps_a_reanalysis_of_the_current(
        database, database_url, short_drive):
    """Results are stored under the vehicle's active version while it is the current detectors'
    (a re-analysis's); under an older detectors' version, new results carry DETECTOR_VERSION."""
    _store(database, short_drive, "car-a")
    _analyse_online(database)
    with database.write() as session:  # as if analysed so far by older detectors
        session.execute(update(DetectorStateRecord).values(detector_version="older-detectors-1"))
    assert _health(database, "car-a").detector_version == "older-detectors-1"
    later = T0 + dt.timedelta(minutes=SHORT_MIN)
    store_stream(database, "car-a", short_drive, later, first_sequence=100)
    _analyse_online(database)
    assert _health(database, "car-a").detector_version == DETECTOR_VERSION
    assert _windows(database, "car-a", DETECTOR_VERSION)[-1][1] == later + dt.timedelta(
        minutes=SHORT_MIN) - dt.timedelta(seconds=WINDOW_S)


@pytest.mark.slow
def test_a_period_retention_deleted_is_refused_and_its_results_kept(
        client, database, database_url, short_drive):
    """Retention deletes the drive's first 3 minutes (analysed): a job over them is 422 naming
    since, over the API and the service, and a job queued before retention ran fails when it
    starts; the windows in use are untouched. From the end of the expired data on, a job runs."""
    from ingest_helpers import ADMIN

    from app.core.errors import InvalidInput
    from app.ops.retention import apply_retention

    _store(database, short_drive, "car-a")
    _analyse_online(database)
    before = _windows(database, "car-a", DETECTOR_VERSION)
    queued = _job(database)
    expired_end = T0 + dt.timedelta(minutes=3)
    now = expired_end + dt.timedelta(days=1)
    assert apply_retention(database, 1, now=now).chunks > 0
    response = client.post("/api/v1/reanalysis", json={"vehicles": ["car-a"]}, headers=ADMIN)
    assert response.status_code == 422 and response.json()["error"]["field"] == "since"
    assert expired_end.isoformat() in response.json()["error"]["message"]
    with pytest.raises(InvalidInput) as refused:
        _job(database, since=(T0 + dt.timedelta(minutes=1)).isoformat())
    assert refused.value.field == "since"
    with pytest.raises(InvalidInput):
        service.run_job(database_url, queued, workers=0)
    with database.read() as session:
        failed = service.job_status(session, queued)
    assert failed.status == "failed" and "since=" in failed.error
    _assert_same_windows(_windows(database, "car-a", DETECTOR_VERSION), before)
    job = service.run_job(database_url, _job(database, since=expired_end.isoformat()), workers=0)
    assert job.status == "done" and job.summary.windows == (SHORT_MIN - 3) * PER_MIN


@pytest.mark.slow
def test_a_job_of_a_killed_serve_is_reported_failed_then_taken_over(database, database_url,
                                                                    tyre_drive):
    """`ridewatch serve` runs a job started over the API and is SIGKILLed while the job runs:
    the job, left `running`, is reported failed once its lease expires, and the next `serve`
    (its analysis worker) takes it over and finishes it, every window once."""
    import httpx
    from ingest_helpers import ADMIN
    from test_server import serving

    stale_after_s = "2"  # the lease: renewed every 0.5 s while the job runs
    jobs_env = {"RIDEWATCH_REANALYSIS_WORKERS": "0",
                "RIDEWATCH_REANALYSIS_STALE_AFTER_S": stale_after_s}
    _store(database, tyre_drive, "car-a")
    with serving(database_url, extra_env=jobs_env) as base:
        started = httpx.post(f"{base}/api/v1/reanalysis", json={"vehicles": ["car-a"]},
                             headers=ADMIN)
        assert started.status_code == 202, started.text
        job_id = started.json()["job_id"]
        while (job := _job_row(database, job_id)).heartbeat_at is None:
            time.sleep(0.05)  # until the job runs; pytest-timeout bounds a job that never starts
    # serving() SIGKILLed the server's process group on leaving the block
    assert job.status == "running"
    while (job := _job_row(database, job_id)).heartbeat_at > utcnow() - dt.timedelta(
            seconds=float(stale_after_s)):
        time.sleep(0.1)  # the dead runner's lease runs out
    with database.read() as session:
        reported = service.job_status(session, job_id, float(stale_after_s))
    assert job.status == "running" and reported.status == "failed"
    assert "interrupted" in reported.error and f"--job {job_id}" in reported.error
    with serving(database_url, extra_env={**jobs_env, "RIDEWATCH_WORKER_IN_PROCESS": "true",
                                          "RIDEWATCH_WORKER_POLL_INTERVAL_S": "0.1"}) as base:
        while (status := httpx.get(f"{base}/api/v1/reanalysis/{job_id}", headers=ADMIN
                                   ).json())["status"] != "done":
            time.sleep(0.2)  # taken over by the new serve; pytest-timeout bounds a hang
    assert status["summary"]["windows"] == N and status["summary"]["switched"] == 1
    assert _job_row(database, job_id).runner != job.runner
    windows = _windows(database, "car-a", service.job_version(job_id))
    assert [w[1] for w in windows] == _grid(T0, N)


def _job_row(database: Database, job_id: int):
    from app.models import ReanalysisJob

    with database.read() as session:
        job = session.get(ReanalysisJob, job_id)
        session.expunge(job)
        return job


@pytest.mark.slow
@pytest.mark.parametrize("taken_over", ["while_tasks_run", "before_the_switch_over"])
def test_a_runner_whose_job_was_taken_over_stops_and_does_not_switch_over(
        database, database_url, short_drive, monkeypatch, taken_over):
    """Runner A stalls past its lease and runner B takes the job over (its claim): A's next
    renewal matches no row, or its switch-over finds the job held by B, and A stops with
    Conflict; the job stays B's (running, not failed, not done) and nothing was switched."""
    from app.core.errors import Conflict
    from app.jobs import executors, repository

    _store(database, short_drive, "car-a")
    _analyse_online(database)
    job_id = _job(database)

    def take_over() -> None:
        with database.write() as session:  # B judges A's lease stale and claims the job
            assert repository.claim_job(session, job_id, "runner-b", utcnow())

    def at_first_tick(_) -> None:
        if _job_row(database, job_id).runner != "runner-b":
            take_over()

    def then_taken_over(*args, **kwargs):
        results = run_all(*args, **kwargs)
        take_over()
        return results

    on_progress, run_all = None, executors.run_all
    if taken_over == "while_tasks_run":
        on_progress = at_first_tick
    else:
        monkeypatch.setattr(executors, "run_all", then_taken_over)
    with pytest.raises(Conflict, match="taken over"):
        service.run_job(database_url, job_id, workers=0, on_progress=on_progress,
                        stale_after_s=1e-3)  # renewed at every tick
    job = _job_row(database, job_id)
    assert (job.status, job.runner, job.summary, job.error) == ("running", "runner-b", None, None)
    assert _health(database, "car-a").detector_version == DETECTOR_VERSION


@pytest.mark.slow
def test_a_batch_retention_deleted_in_part_expires_its_period(database, short_drive,
                                                              monkeypatch):
    """A retention run interrupted after its first transaction (one chunk a transaction)
    leaves a batch with two of its three channels: a job over that period is refused, naming
    since and the end of the deleted data."""
    from app.core.errors import InvalidInput
    from app.ops import retention

    _store(database, short_drive, "car-a")
    _analyse_online(database)
    calls, delete = [], retention.delete

    def interrupted(*args):
        calls.append(args)
        if len(calls) > 1:
            raise KeyboardInterrupt  # Ctrl-C in the second transaction: rolled back
        return delete(*args)

    monkeypatch.setattr(retention, "delete", interrupted)
    with pytest.raises(KeyboardInterrupt):
        retention.apply_retention(database, 1, now=T0 + dt.timedelta(days=2), chunk_limit=1)
    with database.read() as session:
        first = session.scalars(select(Batch).order_by(Batch.started_at)).first()
        left = session.scalar(select(func.count()).select_from(Chunk).where(
            Chunk.batch_id == first.batch_id))
    assert left == 2
    with pytest.raises(InvalidInput) as refused:
        _job(database, vehicles=["car-a"])
    assert refused.value.field == "since" and first.ended_at.isoformat() in str(refused.value)
    assert _job(database, since=first.ended_at.isoformat()) > 0


@pytest.mark.slow
def test_retention_while_a_job_runs_fails_the_job_and_keeps_the_results_in_use(
        database, database_url, short_drive, monkeypatch):
    """Retention deletes the drive's first 3 minutes after the job started and before its
    tasks read them: they read as missing, so the switch-over refuses (since named), the job
    fails, and the vehicle keeps its version and windows."""
    from app.core.errors import InvalidInput
    from app.jobs import executors
    from app.ops.retention import apply_retention

    _store(database, short_drive, "car-a")
    _analyse_online(database)
    before = _windows(database, "car-a", DETECTOR_VERSION)
    job_id = _job(database)
    run_all = executors.run_all

    def after_retention(*args, **kwargs):
        assert apply_retention(database, 1, now=T0 + dt.timedelta(minutes=3, days=1)).chunks
        return run_all(*args, **kwargs)

    monkeypatch.setattr(executors, "run_all", after_retention)
    with pytest.raises(InvalidInput, match="since="):
        service.run_job(database_url, job_id, workers=0)
    with database.read() as session:
        failed = service.job_status(session, job_id)
    assert failed.status == "failed" and "deleted by retention" in failed.error
    assert _health(database, "car-a").detector_version == DETECTOR_VERSION
    _assert_same_windows(_windows(database, "car-a", DETECTOR_VERSION), before)


def test_every_version_label_fits_the_columns_that_store_it():
    """The detector version, and a job's ``<version>+r<job_id>`` up to a billion jobs, fit
    every ``detector_version`` and ``version`` column (PostgreSQL refuses a longer one; SQLite
    would store it and the two would disagree)."""
    from app.models import Base
    columns = [c for table in Base.metadata.tables.values() for c in table.columns
               if c.name in ("detector_version", "version") and hasattr(c.type, "length")
               and c.type.length is not None]
    assert len(columns) >= 4
    for column in columns:
        assert len(service.job_version(10**9)) <= column.type.length, column
        assert len(DETECTOR_VERSION) <= column.type.length, column
