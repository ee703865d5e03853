"""Maintenance events on SQLite and PostgreSQL: the faults they resolve, the corner baselines
they reset, the annotations view, and (slow) a simulated drive whose tyre is replaced by a
softer one: the fault resolves, the corner learns the new tyre, no fault opens again, and a
real receiver on loopback is told of it all."""

from __future__ import annotations

import datetime as dt
import re

import pytest
from ingest_helpers import ADMIN, ADMIN_TOKEN, ZAFIRA, error_of, register, sign_in, upload_all
from sqlalchemy import text
from test_analysis import T0, _worker
from webhook_receiver import receiving

from app.analysis import repository as analysis_repository
from app.auth.service import issue_token
from app.core.config import Settings
from app.tools.bench.dashboard import seed_example
from app.tools.demo import demo_drive
from app.tools.gateway_sim import stream_batches
from app.webhooks.deliverer import Deliverer
from detectors.baseline import Baseline, ParameterBaseline
from detectors.decision import DetectorState, relearn_corner
from detectors.vocabulary import PARAMETER_NAMES

SECRET = "a-receiver-secret-0123456789"


@pytest.fixture
def settings(database_url) -> Settings:
    """Uploads at a replayed drive's pace; webhooks to loopback."""
    return Settings(database_url=database_url, admin_token=ADMIN_TOKEN, db_lock_timeout_s=1.0,
                    rate_limit_per_s=1e4, rate_limit_burst=10_000, webhook_allow_private=True)


@pytest.fixture
def fleet(database):
    return seed_example(database)


def _post(client, vehicle_id: str, **body):
    return client.post(f"/api/v1/vehicles/{vehicle_id}/events", headers=ADMIN, json=body)


def _state(database, vehicle_id: str) -> DetectorState:
    with database.read() as session:
        return DetectorState.from_dict(analysis_repository.get_state(session, vehicle_id).state)


def test_a_tyre_inflated_resolves_the_tyre_fault_and_relearns_that_tyre_only(
        client, database, fleet):
    at = fleet["now"].isoformat()
    response = _post(client, "zafira-001", kind="tyre_inflated", position="front_left", at=at,
                     note="2.3 bar")
    assert response.status_code == 201, response.text
    event = response.json()
    assert event["resolved_faults"] == [fleet["open_fault_id"]]
    assert event["recorded_by"] == "admin token (RIDEWATCH_ADMIN_TOKEN)"
    fault = client.get(f"/api/v1/faults/{fleet['open_fault_id']}", headers=ADMIN).json()
    assert (fault["status"], fault["resolution"]) == ("resolved", "maintenance")
    assert dt.datetime.fromisoformat(fault["resolved_at"]) == fleet["now"]
    baseline = _state(database, "zafira-001").baseline
    assert set(baseline.relearning) == {"front_left"}
    assert baseline.relearning["front_left"].parameters == ("tyre_stiffness",)
    listed = client.get("/api/v1/vehicles/zafira-001/events", headers=ADMIN).json()["items"]
    assert listed == [event]


def test_a_relearning_corner_loses_its_gain_prior_and_keeps_its_other_levels():
    """Detectors' relearn on a ready two-corner baseline: the corner is identified
    unconditioned while it learns (no u prior); its damper and spring levels stay."""
    level = ParameterBaseline(log_ratio=-0.01, std=0.01, tau=0.0, n_windows=20)
    corner = {name: level for name in PARAMETER_NAMES}
    ready = Baseline(status="ready", progress_s=600.0, levels={"front_left": corner,
                                                               "rear_left": corner},
                     gain_levels={"front_left": level, "rear_left": level})
    state = relearn_corner(DetectorState(baseline=ready), "front_left", ("tyre_stiffness",),
                           from_s=1000.0)
    assert set(state.baseline.gain_priors()) == {"rear_left"}
    assert state.baseline.levels == ready.levels  # until the new tyre is learned
    assert state.baseline.relearning["front_left"].from_s == 1000.0
    learning = relearn_corner(DetectorState(), "front_left", ("damper",), from_s=1000.0)
    assert learning.baseline == Baseline()  # a baseline still learning starts afresh


def test_a_rotation_relearns_every_tyre_and_a_damper_only_its_corner(client, database, fleet):
    assert _post(client, "zafira-002", kind="tyres_rotated").status_code == 201
    baseline = _state(database, "zafira-002").baseline
    assert {p: r.parameters for p, r in baseline.relearning.items()} == {
        p: ("tyre_stiffness",) for p in ("front_left", "front_right", "rear_left", "rear_right")}
    assert _post(client, "zafira-002", kind="damper_replaced",
                 position="rear_right").status_code == 201
    relearning = _state(database, "zafira-002").baseline.relearning
    assert relearning["rear_right"].parameters == ("tyre_stiffness", "damper")
    assert relearning["front_left"].parameters == ("tyre_stiffness",)


def test_work_before_a_faults_evidence_does_not_resolve_it(client, database, fleet):
    before = fleet["now"] - dt.timedelta(days=4)  # the tyre fault's evidence began 3 days ago
    response = _post(client, "zafira-001", kind="tyre_replaced", position="front_left",
                     at=before.isoformat())
    assert response.status_code == 201 and response.json()["resolved_faults"] == []
    other = _post(client, "zafira-001", kind="other", note="wipers")
    assert other.status_code == 201 and other.json()["resolved_faults"] == []
    assert [e["kind"] for e in client.get("/api/v1/vehicles/zafira-001/events",
                                          headers=ADMIN).json()["items"]] == [
        "tyre_replaced", "other"]  # by `at`, oldest first


@pytest.mark.parametrize("body, field", [
    ({"kind": "tyre_inflated"}, "position"),
    ({"kind": "tyres_rotated", "position": "front_left"}, "position"),
    ({"kind": "tyre_exploded", "position": "front_left"}, "kind"),
    ({"kind": "damper_replaced", "position": "middle"}, "position"),
    ({"kind": "other", "at": "2026-12-18T09:30:00"}, "at"),
    ({"kind": "other", "at": "2999-01-01T00:00:00Z"}, "at"),
    ({"kind": "other", "note": "x" * 2001}, "note"),
])
def test_invalid_events_name_the_field(client, fleet, body, field):
    response = _post(client, "zafira-001", **body)
    assert response.status_code == 422, response.text
    assert error_of(response)["field"] == field


def test_readers_list_events_and_only_admins_record_them(client, database, fleet):
    with database.write() as session:
        reader = {"Authorization": f"Bearer {issue_token(session, 'reader')}"}
    refused = client.post("/api/v1/vehicles/zafira-001/events", headers=reader,
                          json={"kind": "other"})
    assert refused.status_code == 403
    assert client.get("/api/v1/vehicles/zafira-001/events", headers=reader).status_code == 200
    assert _post(client, "nope", kind="other").status_code == 404


def test_events_appear_in_the_grafana_annotations_view(client, database, fleet):
    _post(client, "zafira-001", kind="damper_replaced", position="rear_right",
          at=fleet["now"].isoformat(), note="Bilstein B4")
    with database.engine.connect() as c:
        rows = c.execute(text("SELECT time, text, tags, vehicle_id FROM report_annotations"))
        [(at, label, tags, vehicle_id)] = rows.all()
    assert label == "damper_replaced at rear_right: Bilstein B4"
    assert tags == "maintenance,damper_replaced,zafira-001" and vehicle_id == "zafira-001"


@pytest.mark.slow
def test_a_replaced_tyre_is_learned_anew_and_the_receiver_is_told(client, settings, database):
    """27 min at 200 Hz: healthy; the front-left tyre 35 % low from minute 11 (a fault); at
    minute 14 a tyre 35 % softer than the old one goes on (the same stream goes on, so the
    data after the event is of the softer tyre). Without the relearn the fault's chain would
    report the new tyre as under-inflated for ever."""
    token = register(client, ZAFIRA)
    stream = demo_drive(27.0, "tyre", 35.0, 11.0, rate_hz=200.0, seed=3)
    batches = list(stream_batches(stream, ZAFIRA["vehicle_id"], T0))
    worker = _worker(settings.database_url, "w1")
    vehicle = ZAFIRA["vehicle_id"]
    with receiving() as receiver:
        client.post("/api/v1/webhooks", headers=ADMIN, json={
            "url": receiver.url, "secret": SECRET,
            "events": ["fault.opened", "fault.resolved"]})
        upload_all(client, token, batches[:84])  # to minute 14
        worker.run_until_idle()
        [fault] = client.get(f"/api/v1/vehicles/{vehicle}/faults",
                             headers=ADMIN).json()["items"]
        assert fault["kind"] == "tyre_under_inflation" and fault["severity"] == "critical"
        at = T0 + dt.timedelta(minutes=14)
        event = _post(client, vehicle, kind="tyre_replaced", position="front_left",
                      at=at.isoformat()).json()
        assert event["resolved_faults"] == [fault["fault_id"]]
        upload_all(client, token, batches[84:])
        worker.run_until_idle()
        deliverer = Deliverer(database, settings)
        deliverer.run_until_idle()
        deliverer.close()
        got = [r.body for r in receiver.delivered()]
    faults = client.get(f"/api/v1/vehicles/{vehicle}/faults", headers=ADMIN).json()["items"]
    assert [(f["status"], f["resolution"]) for f in faults] == [("resolved", "maintenance")]
    baseline = _state(database, vehicle).baseline
    assert baseline.relearning == {}  # learned: 10 moving minutes after minute 14
    tyre = baseline.levels["front_left"]["tyre_stiffness"]
    assert tyre.ratio < 0.85  # the softer tyre's level (healthy: about 1)
    assert [(b["event"], b["fault"]["fault_id"]) for b in got] == [
        ("fault.opened", fault["fault_id"]), ("fault.resolved", fault["fault_id"])]
    assert got[1]["fault"]["resolution"] == "maintenance"


def test_the_vehicle_page_marks_events_on_its_charts_and_shows_severity(client, fleet):
    _post(client, "zafira-001", kind="tyre_inflated", position="front_left",
          at=(fleet["now"] - dt.timedelta(hours=2)).isoformat())
    sign_in(client)
    page = client.get("/dashboard/vehicles/zafira-001?position=front_left&resolution=hour").text
    charts = re.findall(r"<svg.*?</svg>", page, flags=re.S)
    assert len(charts) >= 3
    for chart in charts[:3]:  # the ratio, wheel-hop and body trends
        assert "tyre inflated front left" in chart
    assert 'class="severity severity-critical"' in page  # the seeded tyre fault, 28.6 % low


def test_a_listing_range_without_a_time_zone_is_refused(client, fleet):
    response = client.get("/api/v1/vehicles/zafira-001/events", headers=ADMIN,
                          params={"since": "2026-12-01T00:00:00"})
    assert response.status_code == 422 and error_of(response)["field"] == "since"
