"""The worker step (:func:`analyse_next`), for the vehicle waiting longest:

1. claim its work row (a short write transaction; one worker per vehicle at a time);
2. read, in a read transaction, its detector state, the batches from ``analyzed_through`` on
   (none stamped ahead of the server's clock) and the claim's late batches (behind it, in no
   analysis yet), and their chunks; plan runs of contiguous data, the late ones first
   (:mod:`app.analysis.assembly`);
3. run :func:`detectors.pipeline.analyse_stream` on each run, the state carried through (a
   vehicle learning its wheelbase, :mod:`detectors.wheelbase`, with its plausible band);
4. in ONE write transaction: store the state (only if its revision is still the one read in 2,
   so a claim taken over or a baseline reset in the meantime makes this result stale and
   nothing is written), the windows and faults (typed rows, :mod:`app.analysis.rows`): opened,
   updated and resolved, with their webhook notifications
   (:func:`app.analysis.service.notify_faults`), the batches accounted for in the ledger
   (``analysed``, or ``late``: analysed in a late run), and complete the claim. A batch enters
   the ledger once a judged window used its data (not for a ``dropout`` or ``too_short`` row
   alone, :mod:`app.analysis.assembly`); retention deletes only the samples of batches in it.

A window is analysed once: the state's revision guards its cursor, and the windows' unique key
(vehicle, position, start, detector_version) backs it up. A crash before step 4 loses nothing:
the claim goes stale and the next worker redoes the step from the stored state.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import uuid
from dataclasses import dataclass

from sqlalchemy.orm import Session

from app.analysis import repository
from app.analysis.assembly import Run, plan_late_runs, plan_runs, run_stream, to_data_s
from app.analysis.rows import FaultRow, WindowRow, unjudged_rows
from app.analysis.service import notify_faults
from app.core.db import Database
from app.ingest.repository import read_channel
from app.models import utcnow
from app.vehicles.service import registered_parameters
from app.work import repository as work
from detectors.decision import DetectorState
from detectors.decision import Fault as DetectedFault
from detectors.identification import CornerIdentification
from detectors.pipeline import analyse_stream
from detectors.version import DETECTOR_VERSION
from detectors.wheelbase import in_force
from detectors.windows import WINDOW_S
from model.parameters import VehicleParameters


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
    """Claim the vehicle waiting longest and analyse its new data (module docstring); None if
    idle."""
    with database.write() as session:
        claim = work.claim_next(session, worker_id, stale_after_s)
    if claim is None:
        return None
    vehicle_id = claim.vehicle_id
    with database.read() as session:
        snapshot = _snapshot(session, vehicle_id)
        params, band_m = registered_parameters(session, vehicle_id)
        spans = repository.batch_spans_after(session, vehicle_id, snapshot.cursor, utcnow())
        runs, more = plan_runs(snapshot.cursor, spans, max_windows)
        channels = repository.corner_channels(session, vehicle_id)
        late_runs, left = _late_runs(session, vehicle_id, snapshot, claim.pending_from,
                                     max_windows - sum(r.n_windows for r in runs))
        runs = late_runs + runs
        streams = [read_run(session, vehicle_id, run_channels(channels, run), run)
                   for run in runs]
    corners = sorted({p for s, p in channels if p is not None})
    result = analyse_runs(vehicle_id, runs, streams, corners, snapshot, params, worker_id,
                          wheelbase_band_m=band_m)
    with database.write() as session:
        stored = repository.save_state(session, vehicle_id, snapshot.revision,
                                       result.state_values())
        if not stored:  # stale: leave the data pending for a step on the newer state
            work.enqueue(session, vehicle_id, claim.pending_from, claim.pending_until)
            work.complete(session, claim)
            return StepOutcome(vehicle_id, stored=False)
        repository.upsert_windows(session, result.windows)
        repository.count_windows(session, result.windows)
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


def read_run(session: Session, vehicle_id: str, channels, run: Run):
    """The stored samples of one contiguous run as the detectors' SensorStream (None if empty)."""
    if not run.n_windows:
        return None
    return run_stream(run, {(sensor, position): read_channel(
        session, vehicle_id, sensor, position, run.start, run.analysed_until)
        for sensor, position in channels})


@dataclass
class AnalysisResult:
    """Step 3's result: the state to store, the rows to write, the batches accounted for."""

    state: DetectorState
    warm_start: dict[str, CornerIdentification]
    detector_version: str
    cursor: dt.datetime | None
    windows: list[WindowRow]
    faults: list[FaultRow]
    analysed_batches: list[uuid.UUID]  #: used by a judged window
    late_batches: list[uuid.UUID]  #: used by a judged window of a late run
    opened: int
    resolved: int
    #: (webhook event, fault id) of the step's fault changes, in order
    events: list[tuple[str, uuid.UUID]] = dataclasses.field(default_factory=list)

    def state_values(self) -> dict:
        """The ``detector_state`` columns of the result."""
        return {"detector_version": self.detector_version, "state": self.state.to_dict(),
                "warm_start": {p: r.to_dict() for p, r in self.warm_start.items()},
                "analyzed_through": self.cursor, "baseline_status": self.state.baseline.status,
                "baseline_progress_s": self.state.baseline.progress_s}


def analyse_runs(vehicle_id: str, runs: list[Run], streams, corners: list[str],
                 snapshot: Snapshot, params: VehicleParameters, worker_id: str,
                 wheelbase_band_m: tuple[float, float] | None = None) -> AnalysisResult:
    """Step 3: the detectors over each run, state carried through; rows for step 4.
    ``params``, ``wheelbase_band_m``: the vehicle's registered parameters and the band of the
    wheelbase it learns (:func:`app.vehicles.service.registered_parameters`); the state's
    learned wheelbase applies over them. A late run learns no wheelbase: the windows after it
    were analysed already."""
    state, warm, cursor = snapshot.state, dict(snapshot.warm_start), snapshot.cursor
    version, now = snapshot.version, utcnow()
    windows: list[WindowRow] = []
    faults: dict[str, tuple[DetectedFault, bool]] = {}  # key -> (latest, opened in this step)
    analysed_batches: list[uuid.UUID] = []
    late_batches: list[uuid.UUID] = []
    for run, stream in zip(runs, streams):
        run_corners = list(run.positions) if run.late else corners
        run_windows: list[WindowRow] = []
        counted_s = [(to_data_s(a), to_data_s(b)) for a, b in run.counted]
        k = 0
        while k < run.n_windows:
            analysis = analyse_stream(_from_window(stream, k), params, state, warm,
                                      counted_s=counted_s, wheelbase_band_m=wheelbase_band_m,
                                      learn_wheelbase=not run.late)
            for window, results, step in zip(analysis.windows, analysis.results, analysis.steps):
                run_windows += [WindowRow.of(vehicle_id, r, window.moving_s, worker_id, version,
                                             now) for r in results.values()]
                for f in step.opened:
                    faults[f.key] = (f, True)
                for f in step.updated + step.resolved:
                    faults[f.key] = (f, faults.get(f.key, (f, False))[1])
                state = step.state
            warm.update(analysis.warm_start)
            k += len(analysis.windows)
            if k < run.n_windows:  # a window the detectors could not judge (data missing at end)
                start = run.start + dt.timedelta(seconds=k * WINDOW_S)
                run_windows += unjudged_rows(vehicle_id, run_corners, start,
                                             start + dt.timedelta(seconds=WINDOW_S), "dropout",
                                             worker_id, version, now)
                k += 1
        if run.closed and run.end > run.analysed_until:
            run_windows += unjudged_rows(vehicle_id, run_corners, run.analysed_until, run.end,
                                         "too_short", worker_id, version, now)
        windows += run_windows
        used = [b.batch_id for b in run.batches
                if any(w.judged and w.covers(b.started_at, b.ended_at) for w in run_windows)]
        if run.late:  # behind the cursor, which stays where it is
            late_batches += [b for b in used if b not in late_batches]
            continue
        cursor = run.judged_until
        analysed_batches += [b.batch_id for b in run.batches
                             if b.ended_at <= cursor and b.batch_id in used]
    state = dataclasses.replace(state, analyzed_through_s=to_data_s(cursor) if cursor else None)
    reference = in_force(params, state.wheelbase, wheelbase_band_m)
    fault_rows = [FaultRow.of(vehicle_id, f, version, now, reference) for f, _ in faults.values()]
    return AnalysisResult(state, warm, version, cursor, windows, fault_rows, analysed_batches,
                          late_batches, opened=sum(o for _, o in faults.values()),
                          resolved=sum(f.status == "resolved" for f, _ in faults.values()),
                          events=[(event, row.fault_id)
                                  for (f, opened), row in zip(faults.values(), fault_rows)
                                  for event in _step_events(f, opened)])


def _step_events(f: DetectedFault, opened: bool) -> list[str]:
    """The notifications of one fault's changes in one step: opened, updated (at most once a
    step, however many windows moved its estimate), resolved."""
    last = "fault.resolved" if f.status == "resolved" else None if opened else "fault.updated"
    return [e for e in ("fault.opened" if opened else None, last) if e]


def _from_window(stream, k: int):
    """The stream from its k-th window on."""
    if k == 0:
        return stream
    chans = tuple(dataclasses.replace(c, samples=c.samples[round(k * WINDOW_S * c.sample_rate_hz):])
                  for c in stream.channels)
    return dataclasses.replace(stream, start_s=stream.start_s + k * WINDOW_S, channels=chans)


