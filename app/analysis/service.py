"""Rules of the online analysis: the worker step, the baseline reset, health and faults.

**Worker step** (:func:`analyse_next`), for the vehicle waiting longest:

1. claim its work row (a short write transaction; one worker per vehicle at a time);
2. read, in a read transaction, its detector state, the batches from ``analyzed_through`` on
   (none stamped ahead of the server's clock) and the claim's late batches (behind it, in no
   analysis yet), and their chunks; plan runs of contiguous data, the late ones first
   (:mod:`app.analysis.assembly`);
3. run :func:`detectors.pipeline.analyse_stream` on each run, the state carried through;
4. in ONE write transaction: store the state (only if its revision is still the one read in 2,
   so a claim taken over or a baseline reset in the meantime makes this result stale and
   nothing is written), the windows, the faults opened, updated and resolved with their
   webhook notifications (:func:`notify_faults`), the batches accounted for in the ledger
   (``analysed``, or ``late``: analysed in a late run), and complete the claim. A batch enters
   the ledger once a judged window used its data (not for a ``dropout`` or ``too_short`` row
   alone, :mod:`app.analysis.assembly`); retention deletes only the samples of batches in it.

A window is analysed once: the state's revision guards its cursor, and the windows' unique key
(vehicle, position, start, detector_version) backs it up. A crash before step 4 loses nothing:
the claim goes stale and the next worker redoes the step from the stored state.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime as dt
import logging
import uuid
from dataclasses import dataclass

import numpy as np
from sqlalchemy.orm import Session

from app.analysis import repository
from app.analysis.assembly import (UNJUDGED, Run, from_data_s, plan_late_runs, plan_runs,
                                   run_stream, to_data_s)
from app.analysis.severity import severity
from app.analysis.schemas import (BaselineOut, BaselineWarningOut, CornerHealth, EstimateOut,
                                  FaultOut, FaultPage, PeakOut, PrognosisOut, VehicleHealth,
                                  WindowOut)
from app.core.db import Database
from app.core.errors import InvalidInput, NotFound
from app.ingest.repository import read_channel
from app.models import AnalysisWindow, DetectorStateRecord, Fault, utcnow
from app.vehicles.repository import get_vehicle
from app.webhooks import service as webhooks
from app.work import repository as work
from detectors.baseline import BASELINE_MOVING_S, PEAK_QUANTITIES
from detectors.decision import FAULT_KINDS, DetectorState
from detectors.decision import Fault as DetectedFault
from detectors.identification import CornerIdentification
from detectors.pipeline import analyse_stream
from detectors.prognosis import DAY_S, baseline_warnings, corner_prognoses
from detectors.version import DETECTOR_VERSION
from detectors.windows import SENSORS, WINDOW_S
from model.parameters import VehicleParameters, load_profile

log = logging.getLogger(__name__)
#: Prognosis: the longest trend (data days) and the most windows it is fitted to, and how many
#: resolved faults are looked at for the latest per kind.
TREND_DAYS = 14.0
TREND_WINDOWS = 2000
RESOLVED_LOOKED_AT = 100
_FAULT_NAMESPACE = uuid.UUID("6f1d0c3e-6a43-4d5e-9a55-2c8f0e9b1d27")


@dataclass(frozen=True)
class StepOutcome:
    """What one worker step did for one vehicle."""

    vehicle_id: str
    stored: bool  #: False: the result was stale (claim taken over, or a reset) and dropped
    windows: int = 0
    analyzed_through: dt.datetime | None = None
    opened: int = 0
    resolved: int = 0
    late_batches: int = 0
    more_pending: bool = False


@dataclass(frozen=True)
class Snapshot:
    """What step 2 read: the state row's revision (None: no row), state, warm start, cursor, and
    the version the results are stored under (the vehicle's active version)."""

    revision: int | None
    state: DetectorState
    warm_start: dict[str, CornerIdentification]
    cursor: dt.datetime | None
    version: str = DETECTOR_VERSION


def analyse_next(database: Database, worker_id: str, stale_after_s: float,
                 max_windows: int) -> StepOutcome | None:
    """Claim the vehicle waiting longest and analyse its new data (module docstring); None if idle."""
    with database.write() as session:
        claim = work.claim_next(session, worker_id, stale_after_s)
    if claim is None:
        return None
    vehicle_id = claim.vehicle_id
    with database.read() as session:
        snapshot = _snapshot(session, vehicle_id)
        params = vehicle_parameters(session, vehicle_id)
        spans = repository.batch_spans_after(session, vehicle_id, snapshot.cursor, utcnow())
        runs, more = plan_runs(snapshot.cursor, spans, max_windows)
        channels = repository.corner_channels(session, vehicle_id)
        late_runs, left = _late_runs(session, vehicle_id, snapshot, claim.pending_from,
                                     max_windows - sum(r.n_windows for r in runs))
        runs = late_runs + runs
        streams = [read_run(session, vehicle_id, run_channels(channels, run), run)
                   for run in runs]
    corners = sorted({p for s, p in channels if p is not None})
    result = analyse_runs(vehicle_id, runs, streams, corners, snapshot, params, worker_id)
    with database.write() as session:
        stored = repository.save_state(session, vehicle_id, snapshot.revision, result.state_values)
        if not stored:  # stale: leave the data pending for a step on the newer state
            work.enqueue(session, vehicle_id, claim.pending_from, claim.pending_until)
            work.complete(session, claim)
            return StepOutcome(vehicle_id, stored=False)
        repository.upsert_windows(session, result.windows)
        repository.upsert_faults(session, result.faults)
        notify_faults(session, vehicle_id, result.events)
        repository.record_batches(session, vehicle_id, result.analysed_batches, "analysed")
        repository.record_batches(session, vehicle_id, result.late_batches, "late")
        if more:
            work.enqueue(session, vehicle_id, result.cursor, max(s.ended_at for s in spans))
        if left:
            work.enqueue(session, vehicle_id, min(s.started_at for s in left),
                         max(s.ended_at for s in left))
        work.complete(session, claim)
    return StepOutcome(vehicle_id, True, len(result.windows), result.cursor, result.opened,
                       result.resolved, len(result.late_batches), more or bool(left))


def _late_runs(session: Session, vehicle_id: str, snapshot: Snapshot, since: dt.datetime,
               max_windows: int) -> tuple[list[Run], list]:
    """The late runs of the claim's data (from ``since``) behind the cursor, and the batches
    left for later: its batches no judged window used yet, with those up to a window before it
    (a window the claim's data completes starts there), at the corners they carry and over the
    data not judged yet (:func:`app.analysis.assembly.plan_late_runs`)."""
    if snapshot.cursor is None:
        return [], []
    late = repository.unaccounted_batches_before(session, vehicle_id, snapshot.cursor,
                                                 since - dt.timedelta(seconds=WINDOW_S))
    if not late:
        return [], []
    carried = repository.carried_corners(session, [b.batch_id for b in late])
    judged = repository.judged_windows(session, vehicle_id, snapshot.version, late[0].started_at,
                                       max(b.ended_at for b in late))
    return plan_late_runs(late, carried, judged, max_windows)


def run_channels(channels, run: Run):
    """The (sensor, position) channels a run reads: all, or a late run's corners and speed."""
    if not run.late:
        return channels
    return [(sensor, p) for sensor, p in channels if p is None or p in run.positions]


def _snapshot(session: Session, vehicle_id: str) -> Snapshot:
    record = repository.get_state(session, vehicle_id)
    if record is None:
        return Snapshot(None, DetectorState(), {}, None)
    warm = {p: CornerIdentification.from_dict(d) for p, d in record.warm_start.items()}
    return Snapshot(record.revision, DetectorState.from_dict(record.state), warm,
                     record.analyzed_through, results_version(record.detector_version))


def results_version(active: str) -> str:
    """The version new results are stored under: the vehicle's active version while it is the
    current detectors' (``DETECTOR_VERSION`` or a re-analysis's ``DETECTOR_VERSION+r<job>``),
    else ``DETECTOR_VERSION`` (the detectors changed: the vehicle moves on to their version)."""
    return active if active.split("+", 1)[0] == DETECTOR_VERSION else DETECTOR_VERSION


def vehicle_parameters(session: Session, vehicle_id: str) -> VehicleParameters:
    """The vehicle's model parameters: its profile with its registered overrides."""
    vehicle = get_vehicle(session, vehicle_id)
    return load_profile(vehicle.profile, vehicle.parameters)


def read_run(session: Session, vehicle_id: str, channels, run: Run):
    """The stored samples of one contiguous run as the detectors' SensorStream (None if empty)."""
    if not run.n_windows:
        return None
    return run_stream(run, {(sensor, position): read_channel(
        session, vehicle_id, sensor, position, run.start, run.analysed_until)
        for sensor, position in channels})


@dataclass
class AnalysisResult:
    state_values: dict
    cursor: dt.datetime | None
    windows: list[dict]
    faults: list[dict]
    analysed_batches: list  #: used by a judged window
    late_batches: list  #: used by a judged window of a late run
    opened: int
    resolved: int
    #: (webhook event, fault id) of the step's fault changes, in order
    events: list[tuple[str, uuid.UUID]] = dataclasses.field(default_factory=list)


def analyse_runs(vehicle_id: str, runs: list[Run], streams, corners: list[str],
                 snapshot: Snapshot, params: VehicleParameters, worker_id: str) -> AnalysisResult:
    """Step 3: the detectors over each run, state carried through; rows for step 4."""
    state, warm, cursor = snapshot.state, dict(snapshot.warm_start), snapshot.cursor
    version = snapshot.version
    windows: list[dict] = []
    faults: dict[str, tuple[DetectedFault, bool]] = {}  # key -> (latest, opened in this step)
    analysed_batches, late_batches = [], []
    for run, stream in zip(runs, streams):
        run_corners = list(run.positions) if run.late else corners
        run_windows: list[dict] = []
        k = 0
        while k < run.n_windows:
            analysis = analyse_stream(_from_window(stream, k), params, state, warm)
            for window, results, step in zip(analysis.windows, analysis.results, analysis.steps):
                run_windows += [_window_row(vehicle_id, r, window.moving_s, worker_id, version)
                                for r in results.values()]
                for f in step.opened:
                    faults[f.key] = (f, True)
                for f in step.updated + step.resolved:
                    faults[f.key] = (f, faults.get(f.key, (f, False))[1])
                state = step.state
            warm.update(analysis.warm_start)
            k += len(analysis.windows)
            if k < run.n_windows:  # a window the detectors could not judge (data missing at its end)
                run_windows += _unjudged_rows(vehicle_id, run_corners, run.start, k, "dropout",
                                              worker_id, version)
                k += 1
        if run.closed and run.end > run.analysed_until:
            run_windows += [_bare_row(vehicle_id, p, run.analysed_until, run.end, "too_short",
                                      worker_id, version) for p in run_corners]
        windows += run_windows
        used = [b.batch_id for b in run.batches if _judged_any(b, run_windows)]
        if run.late:  # behind the cursor, which stays where it is
            late_batches += [b for b in used if b not in late_batches]
            continue
        cursor = run.judged_until
        analysed_batches += [b.batch_id for b in run.batches
                             if b.ended_at <= cursor and b.batch_id in used]
    state = dataclasses.replace(state, analyzed_through_s=to_data_s(cursor) if cursor else None)
    values = {"detector_version": version, "state": state.to_dict(),
              "warm_start": {p: r.to_dict() for p, r in warm.items()},
              "analyzed_through": cursor, "baseline_status": state.baseline.status,
              "baseline_progress_s": state.baseline.progress_s}
    fault_rows = [_fault_row(vehicle_id, f, version) for f, _ in faults.values()]
    return AnalysisResult(values, cursor, windows, fault_rows, analysed_batches, late_batches,
                          opened=sum(o for _, o in faults.values()),
                          resolved=sum(f.status == "resolved" for f, _ in faults.values()),
                          events=[(event, row["fault_id"])
                                  for (f, opened), row in zip(faults.values(), fault_rows)
                                  for event in _step_events(f, opened)])


def _step_events(f: DetectedFault, opened: bool) -> list[str]:
    """The notifications of one fault's changes in one step: opened, updated (at most once a
    step, however many windows moved its estimate), resolved."""
    last = "fault.resolved" if f.status == "resolved" else None if opened else "fault.updated"
    return [e for e in ("fault.opened" if opened else None, last) if e]


def _judged_any(batch, rows: list[dict]) -> bool:
    """Whether a judged window among ``rows`` covers some of the batch's data."""
    return any(r["reason"] not in UNJUDGED and r["started_at"] < batch.ended_at
               and r["ended_at"] > batch.started_at for r in rows)


def _from_window(stream, k: int):
    """The stream from its k-th window on."""
    if k == 0:
        return stream
    chans = tuple(dataclasses.replace(c, samples=c.samples[int(round(k * WINDOW_S * c.sample_rate_hz)):])
                  for c in stream.channels)
    return dataclasses.replace(stream, start_s=stream.start_s + k * WINDOW_S, channels=chans)


def _bare_row(vehicle_id: str, position: str, start: dt.datetime, end: dt.datetime, reason: str,
              worker_id: str, version: str) -> dict:
    """A window the detectors did not see, judged unusable."""
    row = {c.name: None for c in AnalysisWindow.__table__.columns if c.name != "id"}
    row.update(vehicle_id=vehicle_id, position=position, started_at=start, ended_at=end,
               detector_version=version, usable=False, reason=reason,
               analysed_by=worker_id, analysed_at=utcnow())
    return row


def _unjudged_rows(vehicle_id, corners, run_start, k, reason, worker_id, version) -> list[dict]:
    start = run_start + dt.timedelta(seconds=k * WINDOW_S)
    end = start + dt.timedelta(seconds=WINDOW_S)
    return [_bare_row(vehicle_id, p, start, end, reason, worker_id, version) for p in corners]


def _window_row(vehicle_id: str, r: CornerIdentification, moving_s: float, worker_id: str,
                version: str) -> dict:
    row = _bare_row(vehicle_id, r.position, from_data_s(r.start_s), from_data_s(r.end_s),
                    r.reason, worker_id, version)
    row.update(usable=r.usable, moving_s=moving_s, mean_speed_kmh=r.mean_speed_kmh,
               identification=r.to_dict())
    if r.usable:
        for name in ("tyre_stiffness_ratio", "damper_ratio", "spring_ratio"):
            est = getattr(r, name)
            row[name], row[f"{name}_std"] = est.value, est.std
        for peak in ("wheel_hop", "body"):
            p = getattr(r, peak)
            for q in ("frequency_hz", "damping_ratio"):
                est = getattr(p, q)
                row[f"{peak}_{q}"], row[f"{peak}_{q}_std"] = est.value, est.std
        row["sprung_mass_ratio"] = r.sprung_mass_ratio.value
        row["road_gd_n0_m3"] = r.road_gd_n0_m3.value
    return row


def fault_id(vehicle_id: str, key: str, detector_version: str = DETECTOR_VERSION) -> uuid.UUID:
    """A fault's id, stable for (vehicle, detector key, version)."""
    return uuid.uuid5(_FAULT_NAMESPACE, f"{vehicle_id}/{detector_version}/{key}")


def _fault_row(vehicle_id: str, f: DetectedFault, version: str) -> dict:
    return {"fault_id": fault_id(vehicle_id, f.key, version), "vehicle_id": vehicle_id,
            "fault_key": f.key, "kind": f.kind, "position": f.position, "status": f.status,
            "detected_at": from_data_s(f.detected_at_s),
            "evidence_from": from_data_s(f.evidence_from_s),
            "resolved_at": from_data_s(f.resolved_at_s) if f.resolved_at_s is not None else None,
            "resolution": "returned_to_baseline" if f.status == "resolved" else None,
            "estimate": dict(f.estimate), "evidence": dict(f.evidence),
            "detector_version": version, "updated_at": utcnow()}


# --- baseline reset -------------------------------------------------------------------------

def reset_baseline(session: Session, vehicle_id: str) -> VehicleHealth:
    """Learn the baseline again from the next 10 minutes of moving data (from analyzed_through).

    The CUSUM chains start afresh and the vehicle's open faults are resolved
    (``resolution: baseline_reset``, at the analysed data time). The state's revision rises, so
    a worker step computed on the old state is dropped and redone.
    """
    _require_vehicle(session, vehicle_id)
    record = repository.get_state(session, vehicle_id)
    cursor = record.analyzed_through if record else None
    warm = record.warm_start if record else {}
    state = DetectorState(analyzed_through_s=to_data_s(cursor) if cursor else None)
    repository.save_state(session, vehicle_id, record.revision if record else None, {
        "detector_version": record.detector_version if record else DETECTOR_VERSION,
        "state": state.to_dict(), "warm_start": warm,
        "analyzed_through": cursor, "baseline_status": state.baseline.status,
        "baseline_progress_s": state.baseline.progress_s})
    resolved = repository.resolve_open_faults(session, vehicle_id, cursor, "baseline_reset")
    notify_faults(session, vehicle_id, [("fault.resolved", f) for f in resolved])
    session.flush()
    session.expire_all()
    return health(session, vehicle_id)


def notify_faults(session: Session, vehicle_id: str,
                  events: list[tuple[str, uuid.UUID]]) -> None:
    """The webhook notifications of a vehicle's fault changes, (event, fault id) in order, each
    with the fault as stored now and as ``GET .../faults`` shows it; in the caller's
    transaction, so they commit with the change."""
    if events:
        stored = {f.fault_id: f for f in repository.faults_by_id(session, {i for _, i in events})}
        webhooks.notify(session, vehicle_id, [(e, fault_out(stored[i])) for e, i in events])


# --- read-back --------------------------------------------------------------------------------

def _require_vehicle(session: Session, vehicle_id: str) -> None:
    if get_vehicle(session, vehicle_id) is None:
        raise NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")


def health(session: Session, vehicle_id: str) -> VehicleHealth:
    """The contract's health read-back: analyzed_through, baseline, corners, open faults."""
    _require_vehicle(session, vehicle_id)
    record: DetectorStateRecord | None = repository.get_state(session, vehicle_id)
    state = DetectorState.from_dict(record.state) if record else DetectorState()
    version = record.detector_version if record else None  # the active version (None: no analysis yet)
    b = state.baseline
    open_faults = repository.open_faults(session, vehicle_id, version)
    resolved = repository.list_faults(session, vehicle_id, "resolved", RESOLVED_LOOKED_AT, None,
                                      version)
    params = vehicle_parameters(session, vehicle_id)
    corners = {}
    channels = set(repository.corner_channels(session, vehicle_id))
    for position in sorted({p for _, p in channels if p}):
        corners[position] = _corner(session, vehicle_id, position, state, version,
                                    [f for f in open_faults if f.position == position],
                                    [f for f in resolved if f.position == position], params,
                                    [s for s in SENSORS if (s, position) in channels])
    return VehicleHealth(
        vehicle_id=vehicle_id, analyzed_through=record.analyzed_through if record else None,
        detector_version=version or DETECTOR_VERSION,
        baseline=BaselineOut(
            status=b.status, progress_s=b.progress_s, required_s=BASELINE_MOVING_S,
            started_at=from_data_s(b.started_s) if b.started_s is not None else None,
            ready_at=from_data_s(b.ready_s) if b.ready_s is not None else None,
            warnings=[BaselineWarningOut(position=w.position, parameter=w.name,
                                         reference=w.reference, quantity=w.quantity,
                                         size=w.size, ci_low=w.size_ci[0], ci_high=w.size_ci[1])
                      for w in baseline_warnings(b.levels, params)] if b.ready else []),
        corners=corners, open_faults=len(open_faults),
        late_batches=repository.late_batch_count(session, vehicle_id))


def _corner(session: Session, vehicle_id: str, position: str, state: DetectorState,
            version: str | None, faults: list[Fault], resolved: list[Fault],
            params: VehicleParameters, sensors: list[str]) -> CornerHealth:
    latest = repository.latest_window(session, vehicle_id, position, version, False)
    usable = (latest if latest is not None and latest.usable else
              repository.latest_window(session, vehicle_id, position, version, True))
    current = peaks = None
    if usable is not None:
        r = CornerIdentification.from_dict(usable.identification)
        current = {name: EstimateOut(**dataclasses.asdict(getattr(r, name)))
                   for name in ("tyre_stiffness_ratio", "damper_ratio", "spring_ratio",
                                "sprung_mass_ratio")}
        peaks = {name: PeakOut(**{q: EstimateOut(**dataclasses.asdict(getattr(getattr(r, name), q)))
                                  for q in ("frequency_hz", "damping_ratio", "amplitude")})
                 for name in ("body", "wheel_hop")}
    levels = state.baseline.levels.get(position)
    baseline = prognoses = None
    if levels is not None:
        baseline = {f"{name}_ratio": level.ratio for name, level in levels.items()}
        baseline.update({q: state.baseline.peaks[position][q] for q in PEAK_QUANTITIES})
        prognoses = _prognoses(session, vehicle_id, position, version, state, faults + resolved,
                               params)
    return CornerHealth(
        status="fault" if faults else "ok", sensors=sensors,
        reduced_sensitivity=len(sensors) < len(SENSORS), open_faults=[f.kind for f in faults],
        latest_window=_window_out(latest), current_window=_window_out(usable), current=current,
        peaks=peaks, baseline=baseline, prognosis=prognoses)


def _prognoses(session: Session, vehicle_id: str, position: str, version: str | None,
               state: DetectorState, faults: list[Fault], params: VehicleParameters
               ) -> dict[str, PrognosisOut] | None:
    """Each fault kind's trend at the corner (:func:`detectors.prognosis.corner_prognoses`)
    over its latest usable windows: at most TREND_DAYS and TREND_WINDOWS, and only since the
    latest change the detector found in that kind (the baseline becoming ready, an open
    fault's evidence after its first window, which straddles the onset, a fault's
    resolution): a line does not fit across a step."""
    rows = repository.trend_windows(session, vehicle_id, position, version,
                                    from_data_s(state.baseline.ready_s), TREND_WINDOWS)
    if not rows:
        return None
    end_s = np.array([to_data_s(r.ended_at) for r in rows])
    log_ratios, since_s = {}, {}
    for name, kind in FAULT_KINDS.items():
        ratio, std = (np.array([getattr(r, f"{name}_ratio{suffix}") for r in rows])
                      for suffix in ("", "_std"))
        log_ratios[name] = np.log(ratio), std / ratio
        since_s[name] = max([end_s.max() - TREND_DAYS * DAY_S] + [
            to_data_s(f.resolved_at) if f.resolved_at else to_data_s(f.evidence_from) + WINDOW_S
            for f in faults if f.kind == kind])
    found = corner_prognoses(end_s, log_ratios, state.baseline.levels[position], params, since_s)
    return {FAULT_KINDS[name]: PrognosisOut(**dataclasses.asdict(p))
            for name, p in found.items()} or None


def _window_out(w: AnalysisWindow | None) -> WindowOut | None:
    if w is None:
        return None
    return WindowOut(started_at=w.started_at, ended_at=w.ended_at, usable=w.usable,
                     reason=w.reason, mean_speed_kmh=w.mean_speed_kmh,
                     ride=(w.identification or {}).get("ride"))


def faults(session: Session, vehicle_id: str, status: str | None, limit: int,
           cursor: str | None) -> FaultPage:
    """A vehicle's faults of its active version, newest first (by detected_at), with an opaque
    cursor to the next page."""
    _require_vehicle(session, vehicle_id)
    rows = repository.list_faults(session, vehicle_id, status, limit + 1, _decode_cursor(cursor),
                                  repository.active_version(session, vehicle_id))
    page = rows[:limit]
    next_cursor = _encode_cursor(page[-1]) if len(rows) > limit else None
    return FaultPage(items=[fault_out(f) for f in page], next_cursor=next_cursor)


def fault_out(f: Fault) -> FaultOut:
    return FaultOut(fault_id=str(f.fault_id), kind=f.kind, position=f.position, status=f.status,
                    detected_at=f.detected_at, evidence_from=f.evidence_from,
                    resolved_at=f.resolved_at, resolution=f.resolution,
                    severity=severity(f.kind, f.estimate), estimate=f.estimate,
                    evidence=f.evidence, detector_version=f.detector_version,
                    acknowledged_by=f.acknowledged_by, acknowledged_at=f.acknowledged_at)


def _encode_cursor(f: Fault) -> str:
    return base64.urlsafe_b64encode(f"{f.detected_at.isoformat()}|{f.fault_id}".encode()).decode()


def _decode_cursor(cursor: str | None) -> tuple[dt.datetime, uuid.UUID] | None:
    if cursor is None:
        return None
    try:
        at, fid = base64.urlsafe_b64decode(cursor.encode()).decode().split("|")
        return dt.datetime.fromisoformat(at), uuid.UUID(fid)
    except (ValueError, UnicodeDecodeError):
        raise InvalidInput("cursor is not one this service returned", field="cursor") from None
