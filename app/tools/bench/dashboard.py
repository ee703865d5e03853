"""``ridewatch bench dashboard``: the dashboard's queries on a seeded fleet, their plans and times.

Seeds, in SQL (``INSERT ... SELECT`` over a number series, so seeding takes seconds):
``N_VEHICLES`` = 1000 vehicles, each with a year (``DAYS`` = 365) of analysis windows at 4 corners,
``WINDOWS_PER_DAY`` windows per corner and day (1000 x 365 x 4 x 2 = 2.92 million windows), two
batches per vehicle and day (730 000 batches), one fault per vehicle and month (12 000 faults) and
a detector state per vehicle. Then, on SQLite and (when installed) PostgreSQL, after ANALYZE:

* each query's plan (SQLite ``EXPLAIN QUERY PLAN``, PostgreSQL ``EXPLAIN``) and whether it uses
  the index named for it (:data:`EXPECTED_INDEXES`);
* each query's median time over ``REPEATS`` runs, and as a ratio of the baseline measured in the
  same run: a full read of the windows table (``SELECT avg(tyre_stiffness_ratio)``), what any
  query not served by an index would cost.

:func:`seed_example` is the small, hand-made fleet of the tests and of the dashboard demo.
"""

from __future__ import annotations

import datetime as dt
import json
import math
import statistics
import tempfile
import time
import uuid
from pathlib import Path

from sqlalchemy import Engine, event, insert, text
from sqlalchemy.orm import Session

from app.core import migrations
from app.core.db import Database
from app.dashboard import repository
from app.dashboard.transfer import corner_parameters
from app.models import AnalysisWindow, Batch, DetectorStateRecord, Fault, Node, Vehicle, utcnow
from app.tools.postgres import ThrowawayPostgres, find_bindir
from detectors.baseline import ParameterBaseline
from detectors.decision import Baseline, DetectorState
from detectors.identification import CornerIdentification, Estimate, Peak, corner_peaks
from detectors.version import DETECTOR_VERSION
from detectors.vocabulary import (
    DAMPER,
    FAULT_KIND_NAMES,
    FAULT_PARAMETERS,
    PARAMETER_NAMES,
    PEAK_QUANTITIES,
    PEAKS,
    SPRING,
    TYRE,
    peak_column,
)
from model.parameters import CORNERS, ZAFIRA_2001, pressure_drop_pct

N_VEHICLES = 1000
DAYS = 365
WINDOWS_PER_DAY = 2
BATCHES_PER_DAY = 2
FAULT_EVERY_DAYS = 30
REPEATS = 5
#: The seeded windows' relative std of each fault parameter's ratio.
RATIO_STD = {TYRE.name: 0.03, DAMPER.name: 0.04, SPRING.name: 0.03}
#: The windows' unique key: its name on PostgreSQL (the naming convention's, cut to 63
#: characters with a hash), and SQLite's automatic name for a unique constraint's index.
WINDOWS_KEY = ("uq_analysis_windows_vehicle_id_position_started_at_dete_383b",
               "sqlite_autoindex_analysis_windows_1")
#: The query -> the index its plan must use (any of the names).
EXPECTED_INDEXES = {
    "fleet overview (sort status)": "ix_batches_vehicle_id_ended_at",
    "fleet overview (sort last data, desc)": "ix_batches_vehicle_id_ended_at",
    "faults, fleet, newest first": "ix_faults_detected_at_fault_id",
    "faults, fleet, open": "ix_faults_status_detected_at_fault_id",
    "trend, one corner, year by day": WINDOWS_KEY,
    "trend, one corner, 30 days by hour": WINDOWS_KEY,
    "coverage, one vehicle, 30 days": "ix_batches_vehicle_id_started_at",
}


# --- the tests' example fleet ----------------------------------------------------------------

def _state(levels: dict[str, dict[str, float]], peaks: dict[str, dict[str, float]],
           through: dt.datetime) -> dict:
    baseline = Baseline(status="ready", progress_s=600.0, started_s=0.0, ready_s=600.0,
                        levels={p: {k: ParameterBaseline(math.log(r), 0.01,
                                                         0.02, 10) for k, r in lv.items()}
                                for p, lv in levels.items()},
                        peaks=peaks)
    return DetectorState(baseline=baseline, analyzed_through_s=through.timestamp()).to_dict()


def _peaks(ratios: dict[str, float], position: str) -> dict[str, float]:
    """Body and wheel-hop peak frequencies and damping ratios of the profile at these ratios."""
    peaks = corner_peaks(corner_parameters(ZAFIRA_2001, position, ratios), position)
    return {peak_column(name, q): peaks[name][i] for name in PEAKS
            for i, q in enumerate(PEAK_QUANTITIES)}


def _identification(position: str, at: dt.datetime, ratios: dict[str, float],
                    peaks: dict[str, float]) -> dict:
    """A usable window's identification (what the analysis worker stores), for the seed."""
    def est(value: float, rel_std: float) -> Estimate:
        return Estimate.log_normal(math.log(value), rel_std)

    def peak(name: str) -> Peak:
        return Peak(est(peaks[f"{name}_frequency_hz"], 0.01), est(peaks[f"{name}_damping_ratio"],
                                                                    0.05), est(1.0, 0.1))

    theta = (*(math.log(ratios[name]) for name in PARAMETER_NAMES), 0.0)
    return CornerIdentification(
        position=position, start_s=at.timestamp(), end_s=at.timestamp() + 60.0, usable=True,
        reason="ok", mean_speed_kmh=50.0, theta=theta,
        covariance=tuple(tuple(0.03**2 if i == j else 0.0 for j in range(4)) for i in range(4)),
        **{p.ratio_column: est(ratios[p.name], RATIO_STD[p.name]) for p in FAULT_PARAMETERS},
        sprung_mass_ratio=est(1.0, 0.02), road_gd_n0_m3=est(16e-6, 0.1),
        **{name: peak(name) for name in PEAKS}).to_dict()


def seed_example(database: Database, now: dt.datetime | None = None, days: int = 14,
                 windows_per_day: int = 12) -> dict:
    """A small fleet with every status (rows written directly, no worker):

    * ``zafira-001``: fault; its front-left tyre stiffness falls from 1.0 to 0.8 over the last
      three days (an open ``tyre_under_inflation``), an earlier damper fault at rear right
      resolved; batches every hour with one sequence gap of 2 and one late batch per day;
    * ``zafira-002``: ok (baseline ready, recent data); ``zafira-003``: learning (no detector
      state yet); ``zafira-004``: no recent data (last batch 3 days ago).

    Returns the seeded values the tests check against (ids, window values per corner).
    """
    now = (now or utcnow()).replace(minute=0, second=0, microsecond=0)
    start = now - dt.timedelta(days=days)
    step = dt.timedelta(days=1) / windows_per_day
    healthy = {name: 1.0 for name in PARAMETER_NAMES}
    base_peaks = {p: _peaks(healthy, p) for p in CORNERS}
    vehicles = ["zafira-001", "zafira-002", "zafira-003", "zafira-004"]
    windows, batches, tyre_fl = [], [], []
    fade_start = now - dt.timedelta(days=3)
    for vehicle_id in ("zafira-001", "zafira-002"):
        for k in range(days * windows_per_day):
            at = start + k * step
            fading = vehicle_id == "zafira-001" and at >= fade_start
            ratio = (1.0 - 0.2 * min(1.0, (at - fade_start) / dt.timedelta(days=1)) if fading
                     else 1.0)
            for position in CORNERS:
                r = ratio if position == "front_left" else 1.0
                if vehicle_id == "zafira-001" and position == "front_left":
                    tyre_fl.append((at, r))
                peaks = base_peaks[position]
                ratios = {**healthy, TYRE.name: r}
                windows.append(dict(
                    vehicle_id=vehicle_id, position=position, started_at=at,
                    ended_at=at + dt.timedelta(seconds=60), detector_version=DETECTOR_VERSION,
                    usable=True, reason="ok", moving_s=60.0, mean_speed_kmh=50.0,
                    wheel_hop_frequency_hz=peaks["wheel_hop_frequency_hz"] * r ** 0.5,
                    wheel_hop_frequency_hz_std=0.1,
                    wheel_hop_damping_ratio=peaks["wheel_hop_damping_ratio"],
                    wheel_hop_damping_ratio_std=0.01,
                    body_frequency_hz=peaks["body_frequency_hz"], body_frequency_hz_std=0.02,
                    body_damping_ratio=peaks["body_damping_ratio"], body_damping_ratio_std=0.01,
                    **{p.ratio_column: ratios[p.name] for p in FAULT_PARAMETERS},
                    **{p.ratio_std_column: RATIO_STD[p.name] for p in FAULT_PARAMETERS},
                    sprung_mass_ratio=1.0, road_gd_n0_m3=16e-6,
                    identification=_identification(position, at, ratios, {
                        **peaks, "wheel_hop_frequency_hz": peaks["wheel_hop_frequency_hz"]
                        * r ** 0.5}),
                    analysed_by="seed"))
    last_data = {"zafira-001": now, "zafira-002": now, "zafira-003": now,
                 "zafira-004": now - dt.timedelta(days=3)}
    for vehicle_id in vehicles:
        sequence = 0
        for hour in range(days * 24):
            at = start + dt.timedelta(hours=hour)
            if at + dt.timedelta(seconds=60) > last_data[vehicle_id]:
                break
            gap = 2 if vehicle_id == "zafira-001" and hour % 24 == 5 else 0
            sequence += 1 + gap
            batches.append(dict(
                batch_id=uuid.uuid5(uuid.NAMESPACE_URL, f"{vehicle_id}/{hour}"),
                vehicle_id=vehicle_id, gateway_id="gw-1", sequence=sequence, started_at=at,
                ended_at=at + dt.timedelta(seconds=60), n_samples=120000,
                fingerprint="0" * 64, late=vehicle_id == "zafira-001" and hour % 24 == 7,
                gap_before=gap, received_at=at + dt.timedelta(seconds=70)))
    current = {**healthy, TYRE.name: 0.8}
    cur_peaks = _peaks(current, "front_left")
    evidence = {f"baseline_{TYRE.ratio_column}": 1.0, f"current_{TYRE.ratio_column}": 0.8,
                **{f"baseline_{q}": v for q, v in base_peaks["front_left"].items()},
                **{f"current_{q}": v for q, v in cur_peaks.items()}}
    drop = float(pressure_drop_pct(0.8, ZAFIRA_2001.tyre_carcass_share))
    faults = [
        dict(fault_id=uuid.uuid5(uuid.NAMESPACE_URL, "zafira-001/tyre"), vehicle_id="zafira-001",
             fault_key=f"front_left/{TYRE.name}/1", kind=TYRE.kind,
             position="front_left", status="open", detected_at=now - dt.timedelta(days=2),
             evidence_from=now - dt.timedelta(days=3),
             estimate={"ratio_to_baseline": 0.8, "ratio_ci_low": 0.77, "ratio_ci_high": 0.83,
                       TYRE.quantity: drop, TYRE.quantity_std: 3.4, SPRING.quantity: -20.0},
             evidence=evidence, detector_version=DETECTOR_VERSION),
        dict(fault_id=uuid.uuid5(uuid.NAMESPACE_URL, "zafira-001/damper"),
             vehicle_id="zafira-001", fault_key=f"rear_right/{DAMPER.name}/1", kind=DAMPER.kind,
             position="rear_right", status="resolved", detected_at=now - dt.timedelta(days=10),
             evidence_from=now - dt.timedelta(days=10, hours=1),
             resolved_at=now - dt.timedelta(days=8), resolution="returned_to_baseline",
             estimate={"ratio_to_baseline": 0.7, "ratio_ci_low": 0.62, "ratio_ci_high": 0.79,
                       DAMPER.quantity: -30.0, DAMPER.quantity_std: 5.0},
             evidence={f"baseline_{DAMPER.ratio_column}": 1.0,
                       f"current_{DAMPER.ratio_column}": 0.7,
                       **{f"baseline_{q}": v for q, v in base_peaks["rear_right"].items()},
                       **{f"current_{q}": v for q, v in base_peaks["rear_right"].items()}},
             detector_version=DETECTOR_VERSION),
    ]
    levels = {p: dict(healthy) for p in CORNERS}
    with database.write() as session:
        session.execute(insert(Vehicle), [dict(vehicle_id=v, profile=ZAFIRA_2001.name,
                                               parameters={}) for v in vehicles])
        session.execute(insert(Node), [dict(vehicle_id=v, node_id=f"vib-{p}",
                                            sensor="accelerometer", position=p, sensitivity=3.77)
                                       for v in vehicles for p in CORNERS])
        session.execute(insert(AnalysisWindow), windows)
        session.execute(insert(Batch), batches)
        session.execute(insert(Fault), faults)
        session.execute(insert(DetectorStateRecord), [
            dict(vehicle_id=v, detector_version=DETECTOR_VERSION,
                 state=_state(levels, base_peaks, last_data[v]), warm_start={},
                 analyzed_through=last_data[v], baseline_status="ready",
                 baseline_progress_s=600.0, revision=1)
            for v in ("zafira-001", "zafira-002", "zafira-004")])
    return {"now": now, "start": start, "vehicles": vehicles, "tyre_fl": tyre_fl,
            "open_fault_id": str(faults[0]["fault_id"]),
            "resolved_fault_id": str(faults[1]["fault_id"]), "batches": batches,
            "evidence": evidence}


# --- plans -----------------------------------------------------------------------------------

def explain(session: Session, statement) -> list[str]:
    """The database's plan of ``statement`` as lines (SQLite EXPLAIN QUERY PLAN details, or
    PostgreSQL EXPLAIN), obtained by running EXPLAIN on the exact SQL and parameters sent."""
    connection = session.connection()
    sqlite = connection.dialect.name == "sqlite"
    lines: list[str] = []

    def _explain(conn, cursor, statement_sql, parameters, context, executemany):
        cursor.execute(("EXPLAIN QUERY PLAN " if sqlite else "EXPLAIN ") + statement_sql,
                       parameters)
        lines.extend(str(row[3] if sqlite else row[0]) for row in cursor.fetchall())

    event.listen(connection, "before_cursor_execute", _explain)
    try:
        connection.execute(statement).fetchall()
    finally:
        event.remove(connection, "before_cursor_execute", _explain)
    return lines


def uses_index(plan: list[str], index: str | tuple[str, ...]) -> bool:
    """Whether a plan reads through ``index`` or one of several names (SQLite "USING [COVERING]
    INDEX name", PostgreSQL "Index [Only] Scan using name" / "Bitmap Index Scan on name")."""
    return any(f"INDEX {n} " in f"{line} " or f"using {n} " in f"{line} " or f"on {n} " in
               f"{line} " for n in _names(index) for line in plan)


def bench_statements(now: dt.datetime, vehicle_id: str) -> dict:
    """The measured queries, named as in :data:`EXPECTED_INDEXES`."""
    version = DETECTOR_VERSION
    faults = dict(vehicle_id=None, kind=None, position=None, detected_from=None,
                  detected_to=None, limit=51, after=None)
    return {
        "fleet overview (sort status)": repository.fleet_statement(
            now, 86400.0, None, None, "status", False, 101, None),
        "fleet overview (sort last data, desc)": repository.fleet_statement(
            now, 86400.0, None, None, "last_data_at", True, 101, None),
        "faults, fleet, newest first": repository.faults_statement(status=None, **faults),
        "faults, fleet, open": repository.faults_statement(status="open", **faults),
        "trend, one corner, year by day": repository.trend_statement(
            vehicle_id, "front_left", version, 86400, now - dt.timedelta(days=365), now),
        "trend, one corner, 30 days by hour": repository.trend_statement(
            vehicle_id, "front_left", version, 3600, now - dt.timedelta(days=30), now),
        "coverage, one vehicle, 30 days": repository.coverage_statement(
            vehicle_id, now - dt.timedelta(days=30), now),
    }


# --- the seeded fleet ------------------------------------------------------------------------

_SERIES = {"sqlite": "WITH RECURSIVE seq(i) AS (SELECT 0 UNION ALL SELECT i + 1 FROM seq "
                     "WHERE i < {n} - 1) ",
           "postgresql": "WITH seq(i) AS (SELECT generate_series(0, {n} - 1)) "}
_VEHICLE_ID = {"sqlite": "printf('fleet-%04d', {x})",
               "postgresql": "'fleet-' || lpad(CAST({x} AS TEXT), 4, '0')"}
_TIME = {"sqlite": "(strftime('%Y-%m-%d %H:%M:%S', {x}, 'unixepoch') || '.000000')",
         "postgresql": "to_timestamp({x})"}
_TRUE = {"sqlite": "1", "postgresql": "true"}
_FALSE = {"sqlite": "0", "postgresql": "false"}
#: A uuid from the counter i (32 hex digits).
_UUID = {"sqlite": "printf('%032x', i)", "postgresql": "CAST(lpad(to_hex(i), 32, '0') AS uuid)"}


def seed_fleet(engine: Engine, now: dt.datetime, n_vehicles: int = N_VEHICLES,
               days: int = DAYS, windows_per_day: int = WINDOWS_PER_DAY) -> dict[str, int]:
    """Bulk-seed the fleet of the module docstring, in SQL; returns the row counts."""
    d = engine.dialect.name
    t0 = int((now - dt.timedelta(days=days)).timestamp())
    vid = _VEHICLE_ID[d]
    tm = _TIME[d]
    per_vehicle_windows = days * windows_per_day * 4
    per_vehicle_batches = days * BATCHES_PER_DAY
    per_vehicle_faults = days // FAULT_EVERY_DAYS
    fault_evidence_from = f"{t0} + (i % {per_vehicle_faults} + 1) * {FAULT_EVERY_DAYS * 86400}"
    kinds = (f"CASE i % {len(FAULT_KIND_NAMES)} "
             + "".join(f"WHEN {k} THEN '{kind}' " for k, kind in enumerate(FAULT_KIND_NAMES[:-1]))
             + f"ELSE '{FAULT_KIND_NAMES[-1]}' END")
    corner = "CASE {x} WHEN 0 THEN 'front_left' WHEN 1 THEN 'front_right' " \
             "WHEN 2 THEN 'rear_left' ELSE 'rear_right' END"
    state = json.dumps(DetectorState().to_dict())
    window_step_s = 86400 // windows_per_day
    ratio = {TYRE.name: "1.0 - (i % 11) * 0.001", DAMPER.name: "1.0", SPRING.name: "1.0"}
    ratio_columns = ", ".join(f"{p.ratio_column}, {p.ratio_std_column}" for p in FAULT_PARAMETERS)
    ratio_values = ", ".join(f"{ratio[p.name]}, {RATIO_STD[p.name]}" for p in FAULT_PARAMETERS)
    statements = [
        (_SERIES[d].format(n=n_vehicles) +
         f"INSERT INTO vehicles (vehicle_id, profile, parameters, registered_at) "
         f"SELECT {vid.format(x='i')}, '{ZAFIRA_2001.name}', '{{}}', {tm.format(x=t0)} FROM seq"),
        (_SERIES[d].format(n=n_vehicles) +
         f"INSERT INTO detector_states (vehicle_id, detector_version, state, warm_start, "
         f"analyzed_through, baseline_status, baseline_progress_s, revision, updated_at) "
         f"SELECT {vid.format(x='i')}, '{DETECTOR_VERSION}', :state, '{{}}', "
         f"{tm.format(x=f'{t0} + {days * 86400} - (i % 50) * 3600')}, "
         f"CASE WHEN i % 20 = 0 THEN 'learning' ELSE 'ready' END, 600.0, 1, "
         f"{tm.format(x=t0)} FROM seq"),
        # windows: i = ((vehicle * days + day) * windows_per_day + k) * 4 + corner
        (_SERIES[d].format(n=n_vehicles * per_vehicle_windows) +
         "INSERT INTO analysis_windows (vehicle_id, position, started_at, ended_at, "
         "detector_version, usable, reason, moving_s, mean_speed_kmh, wheel_hop_frequency_hz, "
         "wheel_hop_frequency_hz_std, wheel_hop_damping_ratio, body_frequency_hz, "
         f"body_frequency_hz_std, body_damping_ratio, {ratio_columns}, analysed_by, analysed_at) "
         f"SELECT {vid.format(x=f'i / {per_vehicle_windows}')}, {corner.format(x='i % 4')}, "
         f"{tm.format(x=f'{t0} + (i % {per_vehicle_windows}) / 4 * {window_step_s}')}, "
         f"{tm.format(x=f'{t0} + (i % {per_vehicle_windows}) / 4 * {window_step_s} + 60')}, "
         f"'{DETECTOR_VERSION}', {_TRUE[d]}, 'ok', 60.0, 50.0, "
         "8.9 + (i % 7) * 0.01, 0.1, 0.3, 1.2 + (i % 5) * 0.01, 0.02, 0.25, "
         f"{ratio_values}, 'seed', "
         f"{tm.format(x=t0)} FROM seq"),
        (_SERIES[d].format(n=n_vehicles * per_vehicle_batches) +
         "INSERT INTO batches (batch_id, vehicle_id, gateway_id, sequence, started_at, ended_at, "
         "n_samples, fingerprint, late, gap_before, received_at) "
         f"SELECT {_UUID[d]}, {vid.format(x=f'i / {per_vehicle_batches}')}, 'gw', "
         f"i % {per_vehicle_batches}, "
         f"{tm.format(x=f'{t0} + (i % {per_vehicle_batches}) * {86400 // BATCHES_PER_DAY}')}, "
         f"{tm.format(x=f'{t0} + (i % {per_vehicle_batches}) * {86400 // BATCHES_PER_DAY} + 60')}, "
         f"120000, 'seed', CASE WHEN i % 97 = 0 THEN {_TRUE[d]} ELSE {_FALSE[d]} END, "
         f"CASE WHEN i % 89 = 0 THEN 1 ELSE 0 END, {tm.format(x=t0)} FROM seq"),
        (_SERIES[d].format(n=n_vehicles * per_vehicle_faults) +
         "INSERT INTO faults (fault_id, vehicle_id, fault_key, kind, position, status, "
         "detected_at, evidence_from, estimate, evidence, detector_version, updated_at) "
         f"SELECT {_UUID[d]}, {vid.format(x=f'i / {per_vehicle_faults}')}, 'k' || i, {kinds}, "
         f"{corner.format(x='i % 4')}, CASE WHEN i % 10 = 0 THEN 'open' ELSE 'resolved' END, "
         f"{tm.format(x=f'{fault_evidence_from} + i % 86400')}, "
         f"{tm.format(x=fault_evidence_from)}, "
         f"'{{}}', '{{}}', '{DETECTOR_VERSION}', {tm.format(x=t0)} FROM seq"),
    ]
    with engine.begin() as connection:
        for sql in statements:
            connection.execute(text(sql), {"state": state})
        connection.exec_driver_sql("ANALYZE")
    return {"vehicles": n_vehicles, "windows": n_vehicles * per_vehicle_windows,
            "batches": n_vehicles * per_vehicle_batches,
            "faults": n_vehicles * per_vehicle_faults}


def _names(index: str | tuple[str, ...]) -> tuple[str, ...]:
    return (index,) if isinstance(index, str) else index


def _median_s(session: Session, statement) -> float:
    times = []
    for _ in range(REPEATS):
        t = time.perf_counter()
        session.execute(statement).fetchall()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def measure(database_url: str, now: dt.datetime) -> dict:
    """Seed, then plan and time every query on one database."""
    migrations.upgrade(database_url)
    database = Database.from_url(database_url)
    t = time.perf_counter()
    counts = seed_fleet(database.engine, now)
    seed_s = time.perf_counter() - t
    out = {"seed_s": seed_s, "rows": counts, "queries": {}}
    with database.read() as session:
        baseline_s = _median_s(session, text(f"SELECT avg({TYRE.ratio_column}) "
                                             "FROM analysis_windows"))
        out["baseline_full_read_s"] = baseline_s
        for name, statement in bench_statements(now, "fleet-0421").items():
            plan = explain(session, statement)
            seconds = _median_s(session, statement)
            out["queries"][name] = {"seconds": seconds, "ratio_to_full_read": seconds / baseline_s,
                                    "index": "/".join(_names(EXPECTED_INDEXES[name])),
                                    "uses_index": uses_index(plan, EXPECTED_INDEXES[name]),
                                    "plan": plan}
    database.dispose()
    return out


def run(json_output: bool = False) -> dict:
    now = dt.datetime(2026, 12, 13, tzinfo=dt.UTC)
    results = {}
    if find_bindir() is not None:  # first, so that a test can interrupt a run with it up
        with ThrowawayPostgres() as cluster:
            results["postgresql"] = measure(cluster.create_database("fleet"), now)
    with tempfile.TemporaryDirectory() as tmp:
        results["sqlite"] = measure(f"sqlite:///{Path(tmp) / 'fleet.db'}", now)
    if json_output:
        print(json.dumps(results, indent=2))
        return results
    for db, r in results.items():
        rows = ", ".join(f"{n} {k}" for k, n in r["rows"].items())
        print(f"\n{db}: seeded {rows} in {r['seed_s']:.1f} s; baseline (full read of the "
              f"windows) {1e3 * r['baseline_full_read_s']:.1f} ms")
        for name, q in r["queries"].items():
            print(f"  {name:40s} {1e3 * q['seconds']:8.2f} ms  {q['ratio_to_full_read']:7.4f} x "
                  f"baseline  index {q['index']}: {'used' if q['uses_index'] else 'NOT USED'}")
            for line in q["plan"]:
                print(f"      | {line}")
    return results
