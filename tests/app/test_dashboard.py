"""Dashboard queries on SQLite and PostgreSQL, against the seeded fleet's known design and
second computations in Python (aggregates, pagination, the quarter-car wheel-hop closed form)."""

from __future__ import annotations

import datetime as dt
import math
import uuid
from collections import defaultdict

import numpy as np
import pytest
from ingest_helpers import ADMIN, error_of, sign_in
from sqlalchemy import create_engine, select, text

from app.auth.service import issue_token
from app.dashboard.grafana import REPORT_VIEWS, readonly_role_sql
from app.dashboard.transfer import corner_parameters
from app.models import Fault
from app.tools.bench.dashboard import (
    EXPECTED_INDEXES,
    bench_statements,
    explain,
    seed_example,
    seed_fleet,
    uses_index,
)
from model.parameters import CORNERS, ZAFIRA_2001


@pytest.fixture
def fleet(database):
    return seed_example(database)


@pytest.fixture
def reader(database) -> dict:
    with database.write() as session:
        token = issue_token(session, "reader", label="ops-screen")
    return {"Authorization": f"Bearer {token}"}


def _all_pages(client, url: str, headers: dict, **params) -> list[dict]:
    items, cursor = [], None
    while True:
        body = client.get(url, headers=headers, params={**params, **(
            {"cursor": cursor} if cursor else {})}).json()
        items += body["items"]
        cursor = body["next_cursor"]
        if cursor is None:
            return items


def test_fleet_statuses_follow_their_precedence(client, fleet, reader):
    body = client.get("/api/v1/fleet", headers=reader).json()
    status = {v["vehicle_id"]: v["status"] for v in body["items"]}
    assert status == {"zafira-001": "fault", "zafira-002": "ok", "zafira-003": "learning",
                      "zafira-004": "no_recent_data"}
    assert [v["vehicle_id"] for v in body["items"]][:1] == ["zafira-001"]  # most urgent first
    assert body["counts"] == {"fault": 1, "no_recent_data": 1, "learning": 1, "ok": 1}
    first = body["items"][0]
    assert first["open_faults"] == 1  # the resolved damper fault does not count
    assert first["open_faults_by_kind"] == {"tyre_under_inflation": 1, "damper_wear": 0,
                                            "spring_weakening": 0}
    assert dt.datetime.fromisoformat(first["last_data_at"]) == max(
        b["ended_at"] for b in fleet["batches"] if b["vehicle_id"] == "zafira-001")
    only = client.get("/api/v1/fleet", headers=reader, params={"status": "learning"}).json()
    assert [v["vehicle_id"] for v in only["items"]] == ["zafira-003"]
    # stale after 4 days: zafira-004 (3 days without data) counts as recent, so ok
    wide = client.get("/api/v1/fleet", headers=reader, params={"stale_after_h": 96}).json()
    assert {v["vehicle_id"]: v["status"] for v in wide["items"]}["zafira-004"] == "ok"


@pytest.mark.parametrize("sort", ["vehicle_id", "status", "open_faults", "last_data_at"])
def test_fleet_pages_are_the_sorted_whole(client, fleet, reader, sort):
    """Keyset pages of 1 concatenate to the one-page answer, which is sorted by (key, id)."""
    rank = {"fault": 0, "no_recent_data": 1, "learning": 2, "ok": 3}
    key = {"vehicle_id": lambda v: v["vehicle_id"], "status": lambda v: rank[v["status"]],
           "open_faults": lambda v: v["open_faults"],
           "last_data_at": lambda v: v["last_data_at"] or ""}[sort]
    for descending in (False, True):
        whole = client.get("/api/v1/fleet", headers=reader,
                           params={"sort": sort, "descending": descending}).json()["items"]
        paged = _all_pages(client, "/api/v1/fleet", reader, sort=sort, descending=descending,
                           limit=1)
        assert paged == whole and len(whole) == 4
        expected = sorted(whole, key=lambda v: (key(v), v["vehicle_id"]), reverse=descending)
        assert whole == expected


def test_fleet_needs_a_reader_key_and_a_valid_cursor(client, database, fleet, reader):
    assert client.get("/api/v1/fleet").status_code == 401
    with database.write() as session:
        device_token = issue_token(session, "device", vehicle_id="zafira-002")
    device = client.get("/api/v1/fleet", headers={"Authorization": f"Bearer {device_token}"})
    assert device.status_code == 403
    bad = client.get("/api/v1/fleet", headers=reader, params={"cursor": "bm9wZQ=="})
    assert bad.status_code == 422 and error_of(bad)["field"] == "cursor"


def test_faults_across_the_fleet_filter_and_page(client, fleet, reader):
    everything = _all_pages(client, "/api/v1/faults", reader, limit=1)
    assert [f["fault_id"] for f in everything] == [fleet["open_fault_id"],
                                                   fleet["resolved_fault_id"]]  # newest first
    def ids(**params):
        return [f["fault_id"] for f in client.get("/api/v1/faults", headers=reader,
                                                  params=params).json()["items"]]
    assert ids(status="open") == [fleet["open_fault_id"]]
    assert ids(kind="damper_wear") == [fleet["resolved_fault_id"]]
    assert ids(position="front_left", vehicle_id="zafira-001") == [fleet["open_fault_id"]]
    assert ids(vehicle_id="zafira-002") == []
    cut = (fleet["now"] - dt.timedelta(days=5)).isoformat()
    assert ids(detected_from=cut) == [fleet["open_fault_id"]]
    assert ids(detected_to=cut) == [fleet["resolved_fault_id"]]
    assert everything[0]["vehicle_id"] == "zafira-001"


def test_fault_detail_shows_the_evidence_and_the_shifted_wheel_hop(client, fleet, reader):
    """The current curve's wheel-hop peak moves down as the quarter-car closed form says,
    f_wh ~ sqrt((k + k_t) / m_u): ratio sqrt((k + 0.8 k_t) / (k + k_t)); the body peak stays."""
    detail = client.get(f"/api/v1/faults/{fleet['open_fault_id']}", headers=reader).json()
    assert detail["parameter"] == "tyre_stiffness" and detail["vehicle_id"] == "zafira-001"
    rows = {r["quantity"]: r for r in detail["comparison"]}
    assert rows["tyre_stiffness_ratio"]["baseline"] == 1.0
    assert rows["tyre_stiffness_ratio"]["current"] == 0.8
    assert rows["tyre_stiffness_ratio"]["change_pct"] == pytest.approx(-20.0)
    tf = detail["transfer_functions"]
    assert tf["input"] == "z_r1" and tf["ratios_current"]["tyre_stiffness"] == 0.8
    f = np.array(tf["f_hz"])
    curves = {c["output"]: c for c in detail["transfer_functions"]["curves"]}
    tyre = curves["tyre_deflection_front_left"]
    band = (f > 4) & (f < 15)
    f_base = f[band][np.argmax(np.array(tyre["baseline"])[band])]
    f_cur = f[band][np.argmax(np.array(tyre["current"])[band])]
    k, k_t = ZAFIRA_2001.k[0], ZAFIRA_2001.k_t[0]
    step = f[1] / f[0]  # log grid: one step is this factor
    assert f_cur / f_base == pytest.approx(math.sqrt((k + 0.8 * k_t) / (k + k_t)), rel=step - 1)
    assert f_base == pytest.approx(rows["wheel_hop_frequency_hz"]["baseline"], rel=step - 1)
    assert f_cur == pytest.approx(rows["wheel_hop_frequency_hz"]["current"], rel=step - 1)
    body = curves["body_displacement_front_left"]
    low = f < 3
    assert f[low][np.argmax(np.array(body["baseline"])[low])] == pytest.approx(
        f[low][np.argmax(np.array(body["current"])[low])], rel=step - 1)
    missing = client.get(f"/api/v1/faults/{uuid.uuid4()}", headers=reader)
    assert missing.status_code == 404


def test_the_curves_scale_the_corner_by_the_named_ratios():
    """The transfer functions' model: k_t, c, k of the corner times the ratios named by the
    fault parameters (a missing one 1), every other parameter the profile's."""
    got = corner_parameters(ZAFIRA_2001, "rear_left", {"tyre_stiffness": 0.8, "spring": 0.9})
    i = CORNERS.index("rear_left")
    for symbol, ratio in (("k_t", 0.8), ("c", 1.0), ("k", 0.9)):
        want = list(getattr(ZAFIRA_2001, symbol))
        want[i] *= ratio
        assert getattr(got, symbol) == tuple(want)
    assert got.replace(k_t=ZAFIRA_2001.k_t, k=ZAFIRA_2001.k) == ZAFIRA_2001


def test_the_pages_read_each_kinds_size(client, fleet, reader):
    """The fault table reads a tyre's pressure drop as a pressure change (its sign turned, a
    true minus) and a damper's change as it is, with the stds; the prognosis names each
    quantity; the corner strip gives the three ratios of the corner's latest window."""
    sign_in(client)
    faults = {f["kind"]: f["estimate"] for f in client.get(
        "/api/v1/faults", headers=reader).json()["items"]}
    page = client.get("/dashboard/faults?status=resolved").text + client.get("/dashboard").text
    tyre, damper = faults["tyre_under_inflation"], faults["damper_wear"]
    minus = "\u2212"
    assert (f"pressure {minus}{tyre['pressure_drop_pct']:.1f} ± "
            f"{tyre['pressure_drop_pct_std']:.1f} %") in page
    assert (f"damping {minus}{-damper['damping_change_pct']:.1f} ± "
            f"{damper['damping_change_pct_std']:.1f} %") in page
    vehicle = client.get("/dashboard/vehicles/zafira-001?position=front_left").text
    for label in ("pressure drop", "damping change", "stiffness change"):
        assert f"<td>{label} " in vehicle
    current = client.get("/api/v1/vehicles/zafira-001/health",
                         headers=reader).json()["corners"]["front_left"]["current"]
    assert (f"tyre {current['tyre_stiffness_ratio']['value']:.2f} · damper "
            f"{current['damper_ratio']['value']:.2f} · spring "
            f"{current['spring_ratio']['value']:.2f}") in vehicle


@pytest.mark.slow
def test_acknowledge_then_resolve_records_who_and_when(client, database, fleet, reader):
    fault_id = fleet["open_fault_id"]
    url = f"/api/v1/faults/{fault_id}"
    assert client.post(f"{url}/acknowledge", headers=reader).status_code == 403
    before = dt.datetime.now(dt.UTC)
    ack = client.post(f"{url}/acknowledge", headers=ADMIN, json={"note": "booked in"})
    assert ack.status_code == 200, ack.text
    body = ack.json()
    assert body["status"] == "acknowledged"
    assert body["acknowledged_by"] == "admin token (RIDEWATCH_ADMIN_TOKEN)"
    assert dt.datetime.fromisoformat(body["acknowledged_at"]) >= before
    assert client.post(f"{url}/acknowledge", headers=ADMIN).status_code == 409
    with database.write() as session:
        admin_key = issue_token(session, "admin", label="workshop")
    done = client.post(f"{url}/resolve", headers={"Authorization": f"Bearer {admin_key}"})
    assert done.status_code == 200
    assert [(a["action"], a["actor"], a["note"]) for a in done.json()["actions"]] == [
        ("acknowledge", "admin token (RIDEWATCH_ADMIN_TOKEN)", "booked in"),
        ("resolve", done.json()["actions"][1]["actor"], None)]
    assert done.json()["actions"][1]["actor"].endswith("(workshop)")
    with database.read() as session:
        stored = session.get(Fault, uuid.UUID(fault_id))
        assert stored.status == "resolved" and stored.resolution == "operator"
        assert stored.resolved_at >= stored.detected_at
    assert client.post(f"{url}/resolve", headers=ADMIN).status_code == 409
    # the per-vehicle listing of the analysis API still reads the manually resolved fault
    listed = client.get("/api/v1/vehicles/zafira-001/faults", headers=reader)
    assert listed.status_code == 200
    items = {f["fault_id"]: f for f in listed.json()["items"]}
    assert {f["status"] for f in items.values()} == {"resolved"}
    assert items[fault_id]["resolution"] == "operator"


@pytest.mark.parametrize("resolution,width", [("hour", dt.timedelta(hours=1)),
                                               ("day", dt.timedelta(days=1))])
def test_trend_buckets_equal_python_means(client, fleet, reader, resolution, width):
    since, until = fleet["start"], fleet["now"]
    body = client.get("/api/v1/vehicles/zafira-001/trends/front_left", headers=reader,
                      params={"resolution": resolution, "since": since.isoformat(),
                              "until": until.isoformat()}).json()
    epoch = dt.datetime(1970, 1, 5, tzinfo=dt.UTC)  # a Monday; day/hour align anyway
    groups = defaultdict(list)
    for at, ratio in fleet["tyre_fl"]:
        groups[epoch + (at - epoch) // width * width].append(ratio)
    got = {dt.datetime.fromisoformat(p["bucket_start"]): p for p in body["points"]}
    assert sorted(got) == sorted(groups)
    for start, ratios in groups.items():
        assert got[start]["windows"] == got[start]["usable_windows"] == len(ratios)
        assert got[start]["mean"]["tyre_stiffness_ratio"] == pytest.approx(np.mean(ratios))
    assert body["units"]["wheel_hop_frequency_hz"] == "Hz"


def test_week_buckets_start_on_monday(client, fleet, reader):
    body = client.get("/api/v1/vehicles/zafira-002/trends/rear_left", headers=reader,
                      params={"resolution": "week", "until": fleet["now"].isoformat()}).json()
    starts = [dt.datetime.fromisoformat(p["bucket_start"]) for p in body["points"]]
    assert starts and all(s.weekday() == 0 and s.hour == 0 for s in starts)
    assert sum(p["windows"] for p in body["points"]) == 14 * 12


@pytest.mark.slow
def test_coverage_counts_batches_gaps_and_late_per_day(client, fleet, reader):
    body = client.get("/api/v1/vehicles/zafira-001/coverage", headers=reader,
                      params={"since": fleet["start"].isoformat(),
                              "until": fleet["now"].isoformat()}).json()
    expected = defaultdict(lambda: [0, 0, 0])
    for b in fleet["batches"]:
        if b["vehicle_id"] == "zafira-001" and b["started_at"] < fleet["now"]:
            day = expected[b["started_at"].date().isoformat()]
            day[0] += 1
            day[1] += b["gap_before"]
            day[2] += b["late"]
    assert {d["day"]: [d["batches"], d["sequence_gaps"], d["late_batches"]]
            for d in body["days"]} == dict(expected)
    assert sum(d["sequence_gaps"] for d in body["days"]) == 2 * 14
    bad = client.get("/api/v1/vehicles/zafira-001/coverage", headers=reader,
                     params={"since": "2026-01-01T00:00:00"})
    assert bad.status_code == 422 and error_of(bad)["field"] == "since"
    assert client.get("/api/v1/vehicles/nope/coverage", headers=reader).status_code == 404


def test_queries_are_served_by_their_indexes(database):
    """EXPLAIN names each query's index (PostgreSQL with sequential scans priced out, since a
    small table is cheaper to scan; the benchmark checks the plans on a seeded 1000-vehicle fleet
    without that)."""
    now = dt.datetime(2026, 12, 13, tzinfo=dt.UTC)
    seed_fleet(database.engine, now, n_vehicles=5, days=120, windows_per_day=2)
    with database.read() as session:
        if session.get_bind().dialect.name == "postgresql":
            session.execute(text("SET LOCAL enable_seqscan = off"))
        for name, statement in bench_statements(now, "fleet-0003").items():
            plan = explain(session, statement)
            assert uses_index(plan, EXPECTED_INDEXES[name]), (name, plan)


def test_report_views_and_a_select_only_role(database, fleet):
    with database.read() as session:
        rows = {r.vehicle_id: r for r in session.execute(text("SELECT * FROM report_fleet_status"))}
        assert rows["zafira-001"].open_faults == 1
        assert rows["zafira-003"].baseline_status == "learning"
        days = session.execute(text("SELECT sum(sequence_gaps) FROM report_coverage_daily "
                                    "WHERE vehicle_id = 'zafira-001'")).scalar_one()
        assert days == 2 * 14
        for view in REPORT_VIEWS:
            session.execute(text(f"SELECT * FROM {view} LIMIT 1")).all()
    if database.engine.dialect.name != "postgresql":
        return
    role = f"grafana_{uuid.uuid4().hex[:8]}"
    url = database.engine.url
    with database.engine.connect().execution_options(isolation_level="AUTOCOMMIT") as c:
        for statement in readonly_role_sql(role, url.database, "s3cret'pw").split(";\n"):
            if statement.strip():
                c.exec_driver_sql(statement)
    engine = create_engine(url.set(username=role, password="s3cret'pw"))
    try:
        with engine.connect() as c:
            assert c.execute(text("SELECT count(*) FROM report_faults")).scalar_one() == 2
        for forbidden in ("SELECT * FROM credentials", "SELECT * FROM faults",
                          "DELETE FROM report_faults"):
            with (engine.connect() as c,
                  pytest.raises(Exception, match="permission denied|read-only")):
                c.execute(text(forbidden))
    finally:
        engine.dispose()
        with database.engine.connect().execution_options(isolation_level="AUTOCOMMIT") as c:
            c.exec_driver_sql(f"DROP OWNED BY {role}")
            c.exec_driver_sql(f"DROP ROLE {role}")


def test_only_the_active_version_counts_after_a_reanalysis(client, database, fleet, reader):
    """A re-analysis writes faults under a new version beside the old; once a vehicle switches
    (its detector state's version), the fleet and the fault list show that version only."""
    from app.models import DetectorStateRecord
    with database.write() as session:
        old = session.execute(select(Fault).where(Fault.vehicle_id == "zafira-001",
                                                  Fault.status == "open")).scalar_one()
        new_version = old.detector_version + "+r1"
        session.add(Fault(**{c.key: getattr(old, c.key) for c in Fault.__table__.columns
                             if c.key not in ("fault_id", "fault_key", "detector_version")},
                          fault_id=uuid.uuid4(), fault_key=old.fault_key + "+r1",
                          detector_version=new_version))
    def open_tyre_faults():
        fleet_row = next(v for v in client.get("/api/v1/fleet", headers=reader).json()["items"]
                         if v["vehicle_id"] == "zafira-001")
        listed = client.get("/api/v1/faults", headers=reader,
                            params={"vehicle_id": "zafira-001", "status": "open"}).json()["items"]
        return fleet_row["open_faults"], [f["detector_version"] for f in listed]
    assert open_tyre_faults() == (1, [old.detector_version])  # not switched yet
    with database.write() as session:
        state = session.get(DetectorStateRecord, "zafira-001")
        state.detector_version = new_version
    assert open_tyre_faults() == (1, [new_version])
