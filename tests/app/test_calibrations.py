"""Calibrated profile versions end to end, on SQLite and PostgreSQL: a car registered with a
generic profile uploads drives of a car 20-30 % off it (the project simulator), the worker
analyses them, the API and the CLI calibrate it, and the analysis after it is relative to the
calibrated parameters. The second method is the pure pipeline and calibration run in process on
the same samples (detectors.pipeline, detectors.calibration)."""

from __future__ import annotations

import dataclasses
import datetime as dt
import json
import math

import numpy as np
import pytest
from ingest_helpers import ADMIN, replay_settings, sign_in, upload_all
from sqlalchemy import select, update

from app.analysis.config import WorkerSettings
from app.analysis.worker import AnalysisWorker
from app.core.db import Database
from app.models import AnalysisWindow, ReanalysisJob
from app.tools.bench.calibration import off_profile_car
from app.tools.gateway_sim import stream_batches
from app.vehicles import repository
from app.vehicles.service import vehicle_parameters
from detectors.calibration import calibrate, prior_ranges
from detectors.pipeline import analyse_stream
from detectors.wheelbase import (
    LEARN_WINDOWS,
    delay_speeds,
    in_force,
    learning_band_m,
    wheelbase_from_speeds,
)
from model.parameters import Faults, load_profile
from model.sensors import Phase, RoadSegment, SensorStream, simulate_drive

T0 = dt.datetime(2026, 12, 12, 10, 0, tzinfo=dt.UTC)
PROFILE = "generic-compact-mpv"
VEHICLE = "mpv-001"
NODES = [{"node_id": "vib-fl", "sensor": "accelerometer", "position": "front_left"},
         {"node_id": "dtps-fl", "sensor": "tyre_pressure", "position": "front_left"},
         {"node_id": "can", "sensor": "speed"}]
#: Healthy for 13 minutes (the baseline's 10 and the calibration's span), then the front-left
#: tyre 35 % low from minute 16.
HEALTHY_MIN, ONSET_MIN, MINUTES = 13.0, 16.0, 19.0


@pytest.fixture
def settings(database_url):
    return replay_settings(database_url)


@pytest.fixture(scope="module")
def car():
    return off_profile_car(5)


@pytest.fixture(scope="module")
def drive(car) -> SensorStream:
    """19 minutes at 200 Hz and 70 km/h on a class C road, stored as float32 would be."""
    stream = simulate_drive(car, 60.0 * MINUTES, 70.0, rate_hz=200.0, seed=21,
                            roads=(RoadSegment(0.0, "C", 2.0, 21),),
                            phases=(Phase(0.0), Phase(60.0 * ONSET_MIN, Faults(
                                tyre_pressure_drop_pct={"front_left": 35.0}))))
    return dataclasses.replace(stream, channels=tuple(
        dataclasses.replace(c, samples=c.samples.astype(np.float32).astype(float))
        for c in stream.channels))


def _batches(stream: SensorStream, from_min: float, to_min: float) -> list[dict]:
    return [b for b in stream_batches(stream, VEHICLE, T0, nodes=NODES)
            if from_min * 60 <= (dt.datetime.fromisoformat(b["started_at"]) - T0).total_seconds()
            < to_min * 60]


def _analyse(settings) -> None:
    worker = AnalysisWorker(Database.from_url(settings.database_url),
                            WorkerSettings(in_process=False), "w")
    worker.run_until_idle()
    worker.database.dispose()


def _healthy_and_ready(client, settings, drive: SensorStream) -> tuple[str, dict]:
    """(device token, health) of the generic car registered, its healthy minutes uploaded and
    analysed: its baseline ready."""
    token = client.post("/api/v1/vehicles", headers=ADMIN, json={
        "vehicle_id": VEHICLE, "profile": PROFILE, "nodes": NODES}).json()["device_token"]
    upload_all(client, token, _batches(drive, 0.0, HEALTHY_MIN))
    _analyse(settings)
    health = _get(client, "/health")
    assert health["baseline"]["status"] == "ready"
    return token, health


def _get(client, path: str, status: int = 200) -> dict:
    response = client.get(f"/api/v1/vehicles/{VEHICLE}{path}", headers=ADMIN)
    assert response.status_code == status, response.text
    return response.json()


@pytest.mark.slow
def test_a_generic_car_is_calibrated_and_its_analysis_moves_onto_it(client, settings, cli,
                                                                    database, car, drive):
    token, before = _healthy_and_ready(client, settings, drive)
    # too few windows in the span: refused naming it, nothing stored
    url = f"/api/v1/vehicles/{VEHICLE}/calibrations"
    short = client.post(url, headers=ADMIN, json={"since": (T0 + dt.timedelta(minutes=8))
                                                  .isoformat()})
    assert short.status_code == 422, short.text
    assert short.json()["error"]["field"] == "since" and "20 usable windows" in short.text
    assert client.post(url, headers={"Authorization": "Bearer nope"}).status_code == 401
    assert _get(client, "/calibrations") == {"items": []}

    status, out, err = cli("vehicles", "calibrate", VEHICLE, "--json")
    assert status == 0, err
    stored = json.loads(out)
    assert (stored["version"], stored["positions"], stored["created_by"]) == (
        1, ["front_left"], "ridewatch CLI")
    assert _get(client, "/calibrations/1") == stored
    assert set(stored["parameters"]) == {"k_t1", "c_1", "k_1", "m_s"}
    assert stored["result"]["I_p"]["source"] == "prior"
    # the car learned its wheelbase before its baseline, and the calibration pools the windows
    # analysed against it
    learned, truth = before["baseline"]["wheelbase"], car.l1 + car.l2
    assert learned["status"] == "learned" and learned["windows"] >= LEARN_WINDOWS
    assert learned["ci_low_m"] <= truth <= learned["ci_high_m"]
    assert abs(learned["value_m"] / truth - 1) < 0.03
    assert stored["data_from"] == learned["learned_at"] < (T0 + dt.timedelta(minutes=5)).isoformat()
    sign_in(client)  # and the vehicle's page says so
    page = client.get(f"/dashboard/vehicles/{VEHICLE}")
    assert (f"wheelbase {learned['value_m']:.2f} m learned from the data (profile "
            f"{learned['profile_m']:.2f} m)") in page.text
    # the second method: the pipeline and the calibration in process on the same samples
    profile = load_profile(PROFILE)
    band = learning_band_m(PROFILE, profile, ())
    pipeline = analyse_stream(drive.part(0.0, 60 * HEALTHY_MIN), profile, ride=False,
                              wheelbase_band_m=band)
    learned_s = pipeline.state.wheelbase.learned_s
    assert learned["value_m"] == pytest.approx(pipeline.state.wheelbase.estimate.value_m, rel=1e-3)
    reference = in_force(profile, pipeline.state.wheelbase, band)
    pure = calibrate([r["front_left"] for w, r in zip(pipeline.windows, pipeline.results)
                      if w.start_s >= learned_s], reference, prior_ranges(PROFILE))
    assert stored["windows"] == pure.windows >= 20
    # the wheelbase the rear wheels' delay shows, against the same fits in process
    wheelbase = stored["wheelbase"]
    assert wheelbase["ci_low_m"] <= truth <= wheelbase["ci_high_m"]
    assert wheelbase["reference_m"] == pytest.approx(reference.l1 + reference.l2)
    in_process = wheelbase_from_speeds(delay_speeds(drive.part(learned_s, 60 * HEALTHY_MIN),
                                                    reference), reference, prior_ranges(PROFILE))
    # the service reads each window alone: its decimation's edges are not the whole drive's
    assert wheelbase["value_m"] == pytest.approx(in_process.value_m, rel=1e-3)
    warned = any(w["parameter"] == "wheelbase" for w in stored["warnings"])
    assert warned == (not wheelbase["ci_low_m"] <= wheelbase["reference_m"]
                      <= wheelbase["ci_high_m"])
    for name, value in pure.overrides().items():
        assert stored["parameters"][name] == pytest.approx(value, rel=1e-3), name
    # the damper, which what stays at the prior moves least, is found near the truth (how often
    # the stated intervals cover it is tests/detectors/test_calibration.py's)
    damper = stored["result"]["c_1"]
    assert damper["ci_low"] <= car.c[0] <= damper["ci_high"]
    assert abs(math.log(damper["value"] / car.c[0])) < 0.5 * abs(math.log(damper["reference"]
                                                                          / car.c[0]))
    # the baseline moved onto the calibration: its levels are the old ones over the shift
    shift = stored["parameters"]["k_t1"] / reference.k_t[0]
    after = _get(client, "/health")
    level = after["corners"]["front_left"]["baseline"]["tyre_stiffness_ratio"]
    assert level == pytest.approx(before["corners"]["front_left"]["baseline"][
        "tyre_stiffness_ratio"] / shift, rel=1e-9)
    assert abs(math.log(level)) < 0.05  # the calibration pooled the baseline's own windows
    # cold-start warnings compare with the calibration now: the profile's spring, 27 % stiffer
    # than this healthy car's, read as a weakened spring; the calibrated one does not
    assert [(w["position"], w["parameter"], w["reference"])
            for w in before["baseline"]["warnings"]] == [("front_left", "spring", "profile")]
    assert after["baseline"]["warnings"] == []
    # a recalibration needs windows analysed since: refused, naming the vehicle
    again = client.post(url, headers=ADMIN)
    assert again.status_code == 422 and again.json()["error"]["field"] == "vehicle_id"
    assert "since calibration 1" in again.text

    # the analysis after it uses it: the healthy windows read near 1, the fault is found
    upload_all(client, token, _batches(drive, HEALTHY_MIN, MINUTES))
    _analyse(settings)
    h = _get(client, "/health")
    fl = h["corners"]["front_left"]
    assert fl["open_faults"] == ["tyre_under_inflation"]
    faults = client.get(f"/api/v1/vehicles/{VEHICLE}/faults", headers=ADMIN).json()["items"]
    (fault,) = faults
    assert abs(fault["estimate"]["pressure_drop_pct"] - 35.0) < 8.0
    onset = T0 + dt.timedelta(minutes=ONSET_MIN)
    assert onset <= dt.datetime.fromisoformat(fault["detected_at"]) <= onset + dt.timedelta(
        minutes=2)
    with database.read() as session:  # a calibration reads the latest windows, at most a limit
        latest = repository.calibration_windows(session, VEHICLE, h["detector_version"], None,
                                                None, None, limit=5)
        assert [w.ended_at for w in latest] == [T0 + dt.timedelta(seconds=30 * k)
                                                for k in range(34, 39)]
    with database.read() as session:  # the windows as stored: each relative to its reference
        windows = session.scalars(select(AnalysisWindow).where(
            AnalysisWindow.vehicle_id == VEHICLE, AnalysisWindow.usable)).all()
    healthy = {k: [w.tyre_stiffness_ratio for w in windows if T0 + dt.timedelta(minutes=a)
                   <= w.started_at < T0 + dt.timedelta(minutes=b)]
               for k, (a, b) in {"before": (0.0, HEALTHY_MIN),
                                 "after": (HEALTHY_MIN, ONSET_MIN)}.items()}
    assert len(healthy["after"]) == 6
    assert np.median(healthy["before"]) == pytest.approx(
        before["corners"]["front_left"]["baseline"]["tyre_stiffness_ratio"], abs=0.05)
    assert abs(math.log(np.median(healthy["after"]))) < 0.05  # now relative to the calibration

    status, out, _ = cli("vehicles", "calibrations", VEHICLE, "--json")
    assert status == 0 and [json.loads(line)["version"] for line in out.splitlines()] == [1]
    status, out, _ = cli("vehicles", "calibrations", VEHICLE)
    assert status == 0 and "front_left" in out
    status, out, _ = cli("vehicles", "calibrations", VEHICLE, "--version", "1")
    assert status == 0 and out.startswith(f"{VEHICLE} calibration 1: {stored['windows']} windows")
    assert all(name in out for name in stored["parameters"])
    status, _, err = cli("vehicles", "calibrations", VEHICLE, "--version", "2")
    assert status == 2 and "no calibration 2" in err

    # retiring it: the profile again, the baseline moved back onto it (its levels exactly the
    # ones learned before the calibration), the open fault kept, the cold-start warning back;
    # the fault's transfer functions stay those it was found with (drawn on the profile now)
    detail = lambda: client.get(f"/api/v1/faults/{fault['fault_id']}",  # noqa: E731
                                headers=ADMIN).json()
    found_with = detail()
    retired = client.post(f"{url}/1/retire", headers=ADMIN)
    assert retired.status_code == 201, retired.text
    retirement = retired.json()
    assert (retirement["version"], retirement["retires"], retirement["parameters"],
            retirement["data_from"], retirement["windows"]) == (2, 1, {}, None, 0)
    assert retirement["created_by"] == "admin:None"  # the caller, as a calibration names it
    back = _get(client, "/health")
    assert back["corners"]["front_left"]["baseline"]["tyre_stiffness_ratio"] == pytest.approx(
        before["corners"]["front_left"]["baseline"]["tyre_stiffness_ratio"], rel=1e-9)
    assert back["corners"]["front_left"]["open_faults"] == ["tyre_under_inflation"]
    assert [(w["position"], w["parameter"]) for w in back["baseline"]["warnings"]] == [
        ("front_left", "spring")]
    drawn_now = detail()
    assert drawn_now["comparison"] == found_with["comparison"]  # the evidence as found
    for then, now in zip(found_with["transfer_functions"]["curves"],
                         drawn_now["transfer_functions"]["curves"], strict=True):
        for key in ("baseline", "current"):  # the same physics on another reference: 1e-9
            np.testing.assert_allclose(now[key], then[key], rtol=1e-9, err_msg=then["output"])
    for version, status in ((1, 409), (7, 404)):  # only the version in force
        response = client.post(f"{url}/{version}/retire", headers=ADMIN)
        assert response.status_code == status and response.json()["error"]["field"] == "version"
    again = client.post(url, headers=ADMIN)  # windows analysed since the retirement only
    assert again.status_code == 422 and "since calibration 2" in again.text
    # retiring the retirement restores version 1's values (and the baseline with them)
    status, out, err = cli("vehicles", "retire-calibration", VEHICLE, "2", "--json")
    assert status == 0, err
    restored = json.loads(out)
    assert (restored["version"], restored["retires"]) == (3, 2)
    assert restored["parameters"] == stored["parameters"]
    assert _get(client, "/health")["corners"]["front_left"]["baseline"][
        "tyre_stiffness_ratio"] == pytest.approx(level, rel=1e-9)
    status, out, _ = cli("vehicles", "calibrations", VEHICLE, "--version", "2")
    assert status == 0 and out.startswith(f"{VEHICLE} calibration 2 retires calibration 1: "
                                          "in force again the profile")
    assert [c["version"] for c in _get(client, "/calibrations")["items"]] == [3, 2, 1]

    # a wheelbase registered is the registration's: the baseline is learned again and nothing
    # of the wheelbase (status `registered`); dropping the registration brings back the learned
    # one, which a reset keeps (the car's own)
    vehicle_url = f"/api/v1/vehicles/{VEHICLE}"
    for parameters, status in (({"l1": 1.3}, "registered"), ({}, "learned")):
        patched = client.patch(vehicle_url, headers=ADMIN, json={"parameters": parameters})
        assert patched.status_code == 200, patched.text
        h = _get(client, "/health")
        assert (h["baseline"]["status"], h["baseline"]["wheelbase"]["status"]) == (
            "learning", status)
        with database.read() as session:
            in_use = vehicle_parameters(session, VEHICLE)
        expected = profile.l2 + 1.3 if parameters else learned["value_m"]
        assert in_use.l1 + in_use.l2 == pytest.approx(expected, rel=1e-12)
    assert h["baseline"]["wheelbase"]["value_m"] == learned["value_m"]






def test_calibration_refusals_name_their_cause(client, monkeypatch):
    """No analysed windows yet: 422 naming the vehicle; a span out of order or without a time
    zone: 422 naming it; an unknown vehicle or version: 404; an unfinished re-analysis of the
    vehicle, or a decommissioned one: 409 naming the vehicle; reading them is a reader's."""
    monkeypatch.setenv("RIDEWATCH_REANALYSIS_IN_PROCESS", "false")  # the job stays queued
    client.post("/api/v1/vehicles", headers=ADMIN, json={
        "vehicle_id": VEHICLE, "profile": PROFILE, "nodes": NODES})
    url = f"/api/v1/vehicles/{VEHICLE}/calibrations"

    def refused(status: int, field: str, **kwargs) -> str:
        response = client.post(url, headers=ADMIN, **kwargs)
        assert response.status_code == status, response.text
        assert response.json()["error"]["field"] == field
        return response.json()["error"]["message"]

    assert "needs 20 usable windows" in refused(422, "vehicle_id")
    refused(422, "until", json={"until": "2026-12-12T10:00:00"})
    refused(422, "until", json={"since": "2026-12-12T11:00:00Z",
                                "until": "2026-12-12T10:00:00Z"})
    refused(422, "window", json={"window": 3})
    # times that UTC cannot hold: refused naming the field, not a database driver's 500
    refused(422, "since", json={"since": "0001-01-01T00:00:00+01:00"})
    refused(422, "until", json={"until": "9999-12-31T23:59:59-01:00"})
    assert client.post("/api/v1/vehicles/nope/calibrations", headers=ADMIN).status_code == 404
    assert _get(client, "/calibrations/7", 404)["error"]["field"] == "version"
    assert _get(client, "/calibrations/0", 422)["error"]["field"] == "path.version"
    retire = client.post(f"{url}/1/retire", headers=ADMIN)  # nothing to retire
    assert retire.status_code == 404 and retire.json()["error"]["field"] == "version"
    assert client.post(f"{url}/0/retire", headers=ADMIN).status_code == 422
    job = client.post("/api/v1/reanalysis", headers=ADMIN, json={"vehicles": [VEHICLE]})
    assert job.status_code == 202, job.text
    assert f"job {job.json()['job_id']}" in refused(409, "vehicle_id")
    moved = client.patch(f"/api/v1/vehicles/{VEHICLE}", headers=ADMIN,  # its chunks would
                         json={"parameters": {"k_t1": 2.5e5}})  # straddle two references
    assert moved.status_code == 409 and "change its parameters once" in moved.text
    assert client.patch(f"/api/v1/vehicles/{VEHICLE}", headers=ADMIN,  # no move: no matter
                        json={"parameters": {}}).status_code == 200
    with Database.from_url(client.app.state.settings.database_url).write() as session:
        session.execute(update(ReanalysisJob).values(status="failed"))
    client.post(f"/api/v1/vehicles/{VEHICLE}/decommission", headers=ADMIN)
    assert "decommissioned" in refused(409, "vehicle_id")
    reader = client.post("/api/v1/credentials", headers=ADMIN, json={"role": "reader"})
    assert reader.status_code == 201, reader.text
    read = {"Authorization": f"Bearer {reader.json()['token']}"}
    assert client.get(url, headers=read).json() == {"items": []}
    assert client.post(url, headers=read).status_code == 403
    assert client.post(f"{url}/1/retire", headers=read).status_code == 403


@pytest.mark.slow
def test_the_fit_runs_outside_the_write_transaction(client, settings, database, drive,
                                                    monkeypatch):
    """While the calibration fits (seconds on a long-driven car), writes go on: a calibration
    stored by a concurrent request during the fit makes this one a 409 (nothing of it stored);
    a worker step that stores the state during the fit is not blocked (SQLite serialises
    writers: a fit held in the write transaction would wait on itself here) and the calibration
    re-references the state as that step left it."""
    from sqlalchemy import delete

    from app.analysis import repository as analysis
    from app.models import VehicleCalibration
    from app.vehicles import calibrations, reference
    from app.vehicles.schemas import VehicleUpdate

    _healthy_and_ready(client, settings, drive)
    fit = calibrations.fit
    url = f"/api/v1/vehicles/{VEHICLE}/calibrations"

    def with_a_concurrent_calibration(*args, **kwargs):
        result = fit(*args, **kwargs)
        with database.write() as session:
            assert repository.insert_calibration(session, {
                "vehicle_id": VEHICLE, "version": 1, "data_from": T0, "data_until": T0,
                "windows": 0, "positions": [], "applies_from": None, "parameters": {},
                "stds": {}, "report": {"result": {}, "warnings": []}, "created_by": "other",
                "created_at": dt.datetime.now(dt.UTC)})
        return result

    monkeypatch.setattr(calibrations, "fit", with_a_concurrent_calibration)
    refused = client.post(url, headers=ADMIN)
    assert refused.status_code == 409 and refused.json()["error"]["field"] == "vehicle_id"
    assert [c["created_by"] for c in _get(client, "/calibrations")["items"]] == ["other"]
    with database.write() as session:
        session.execute(delete(VehicleCalibration))

    def with_a_worker_step(*args, **kwargs):
        with database.write() as session:
            record = analysis.get_state(session, VEHICLE, lock=True)
            assert analysis.save_state(session, VEHICLE, record.revision, {"state": record.state})
        return fit(*args, **kwargs)

    def with_a_registration_change(*args, **kwargs):
        result = fit(*args, **kwargs)
        with database.write() as session:
            reference.update(session, VEHICLE, VehicleUpdate(parameters={"k_t1": 2.5e5}))
        return result

    monkeypatch.setattr(calibrations, "fit", with_a_registration_change)
    changed = client.post(url, headers=ADMIN)  # its shift would be from the old reference
    assert changed.status_code == 409 and "parameters" in changed.text
    assert _get(client, "/calibrations") == {"items": []}
    with database.write() as session:  # back, and windows analysed since to calibrate from
        reference.update(session, VEHICLE, VehicleUpdate(parameters={}))
        session.execute(update(AnalysisWindow).values(analysed_at=dt.datetime.now(dt.UTC)))

    with database.read() as session:
        revision = analysis.get_state(session, VEHICLE).revision
    monkeypatch.setattr(calibrations, "fit", with_a_worker_step)
    assert client.post(url, headers=ADMIN).status_code == 201
    with database.read() as session:  # the step's revision, then the calibration's
        assert analysis.get_state(session, VEHICLE).revision == revision + 2


@pytest.mark.slow
def test_a_reanalysis_job_created_while_a_calibration_commits_is_serialised_with_it(
        client, database, database_url):
    """A re-analysis job of the vehicle created in one transaction while another retires its
    calibration: the retirement waits for the job's commit and then refuses (409 naming the
    job), rather than committing a new reference under a job it did not see. On PostgreSQL the
    state row's lock, which both take, decides; SQLite serialises writers outright."""
    import threading
    import time

    from sqlalchemy import text

    from app.analysis.service import reset_baseline
    from app.core.errors import Conflict
    from app.jobs.schemas import ReanalysisIn
    from app.jobs.service import create_job
    from app.vehicles import calibrations

    client.post("/api/v1/vehicles", headers=ADMIN, json={
        "vehicle_id": VEHICLE, "profile": PROFILE, "nodes": NODES})
    with database.write() as session:
        reset_baseline(session, VEHICLE)  # the vehicle's state row
        assert repository.insert_calibration(session, {
            "vehicle_id": VEHICLE, "version": 1, "data_from": T0, "data_until": T0,
            "windows": 20, "positions": ["front_left"], "applies_from": None,
            "parameters": {"k_t1": 2.0e5}, "stds": {"k_t1": 1.0e4},
            "report": {"result": {}, "warnings": []}, "created_by": "test",
            "created_at": dt.datetime.now(dt.UTC)})
    job_open, commit_job, retired = threading.Event(), threading.Event(), []

    def create_a_job() -> None:
        with database.write() as session:
            create_job(session, ReanalysisIn(vehicles=[VEHICLE]))
            job_open.set()
            commit_job.wait()

    def retire() -> None:
        try:
            retired.append(calibrations.retire(database, VEHICLE, 1, "test"))
        except Exception as exc:  # noqa: BLE001 - the outcome, asserted below
            retired.append(exc)

    creator = threading.Thread(target=create_a_job)
    creator.start()
    assert job_open.wait(60)
    retirer = threading.Thread(target=retire)
    retirer.start()
    try:
        if database_url.startswith("postgresql"):  # the retirement waits on a row lock
            with database.engine.connect() as connection:
                waiting = 0
                while retirer.is_alive() and not waiting:
                    waiting = connection.execute(text(
                        "SELECT count(*) FROM pg_stat_activity WHERE wait_event_type = 'Lock' "
                        "AND datname = current_database()")).scalar()
                    connection.rollback()  # the activity view is a snapshot per transaction
                    time.sleep(0.01)
            assert waiting and not retired, f"committed beside the job's creation: {retired}"
    finally:
        commit_job.set()  # the job's transaction ends whatever the assertion found
    creator.join(60)
    retirer.join(60)
    (outcome,) = retired
    assert isinstance(outcome, Conflict) and "re-analysis job" in str(outcome), outcome
    assert [c["version"] for c in _get(client, "/calibrations")["items"]] == [1]


@pytest.mark.slow
def test_a_changed_registration_moves_the_baseline_with_the_reference(client, settings, drive,
                                                                       database):
    """A healthy car's front-left tyre stiffness registered 25 % higher once its baseline is
    ready: the baseline moves by exactly -log(1.25) with it (every later window is relative
    to the new value) and the healthy windows after the change raise nothing, where comparing
    them with the old levels would read a tyre 20 % soft at once. A change of the geometry
    (the wheelbase split), which no shift maps, learns the baseline again; one that leaves the
    parameters in force as they were touches nothing."""
    from app.analysis import repository as analysis

    token, before = _healthy_and_ready(client, settings, drive)
    stiffer = 1.25 * load_profile(PROFILE).k_t[0]
    patch = lambda body: client.patch(f"/api/v1/vehicles/{VEHICLE}", headers=ADMIN,  # noqa: E731
                                      json=body)
    assert patch({"parameters": {"k_t1": stiffer}}).status_code == 200
    after = _get(client, "/health")
    level = lambda h: h["corners"]["front_left"]["baseline"]["tyre_stiffness_ratio"]  # noqa: E731
    assert level(after) == pytest.approx(level(before) / 1.25, rel=1e-9)
    upload_all(client, token, _batches(drive, HEALTHY_MIN, ONSET_MIN))  # still healthy
    _analyse(settings)
    healthy = _get(client, "/health")
    assert healthy["corners"]["front_left"]["open_faults"] == []
    # a calibration pools only the windows analysed since the change: 6, too few
    short = client.post(f"/api/v1/vehicles/{VEHICLE}/calibrations", headers=ADMIN)
    assert short.status_code == 422 and "front_left 6" in short.text, short.text
    # the sprung mass, which the fit scales too, is re-referenced (nothing the state keeps
    # moves), not learned again
    heavier = 1.1 * load_profile(PROFILE).m_s
    assert patch({"parameters": {"k_t1": stiffer, "m_s": heavier}}).status_code == 200
    assert level(_get(client, "/health")) == level(healthy)
    assert _get(client, "/health")["baseline"]["status"] == "ready"
    with database.read() as session:
        revision = analysis.get_state(session, VEHICLE).revision
    assert patch({"parameters": {"k_t1": stiffer, "m_s": heavier}}).status_code == 200
    with database.read() as session:  # as it was: nothing moved
        assert analysis.get_state(session, VEHICLE).revision == revision
    split = load_profile(PROFILE)
    assert patch({"parameters": {"k_t1": stiffer, "m_s": heavier, "l1": 1.1 * split.l1,
                                 "l2": split.l1 + split.l2 - 1.1 * split.l1}}).status_code == 200
    assert _get(client, "/health")["baseline"]["status"] == "learning"
