"""The analysis read back: a vehicle's health (baseline, corners, peaks, prognosis) and faults.

Everything here reads; it shows the vehicle's active detector version (the one its state row
names: live analysis, or a re-analysis switched over to), and nothing before its first
analysis. The contract's shapes are :mod:`app.analysis.schemas`.
"""

from __future__ import annotations

import base64
import dataclasses
import datetime as dt
import uuid

import numpy as np
from sqlalchemy.orm import Session

from app.analysis import repository
from app.analysis.assembly import from_data_s, to_data_s
from app.analysis.schemas import (
    BaselineOut,
    BaselineWarningOut,
    CornerHealth,
    EstimateOut,
    FaultOut,
    FaultPage,
    PeakOut,
    PrognosisOut,
    VehicleHealth,
    WheelbaseLearningOut,
    WindowOut,
)
from app.analysis.severity import severity
from app.core.errors import InvalidInput, NotFound
from app.models import AnalysisWindow, DetectorStateRecord, Fault
from app.vehicles.repository import get_vehicle, reference_since
from app.vehicles.service import registered_parameters
from detectors.baseline import BASELINE_MIN_WINDOWS, BASELINE_MOVING_S
from detectors.decision import DetectorState
from detectors.identification import CornerIdentification
from detectors.prognosis import DAY_S, baseline_warnings, corner_prognoses
from detectors.version import DETECTOR_VERSION
from detectors.vocabulary import (
    BY_NAME,
    FAULT_PARAMETERS,
    PEAK_COLUMNS,
    PEAK_QUANTITIES,
    PEAKS,
    RATIO_COLUMNS,
    SPRUNG_MASS_RATIO,
)
from detectors.wheelbase import LEARN_WINDOWS, WheelbaseLearning, in_force, wheelbase_m
from detectors.windows import SENSORS, WINDOW_S
from model.parameters import VehicleParameters

#: Prognosis: the longest trend (data days) and the most windows it is fitted to, and how many
#: resolved faults are looked at for the latest per kind.
TREND_DAYS = 14.0
TREND_WINDOWS = 2000
RESOLVED_LOOKED_AT = 100


def require_vehicle(session: Session, vehicle_id: str) -> None:
    if get_vehicle(session, vehicle_id) is None:
        raise NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")


def _wheelbase(learning: WheelbaseLearning, registered: VehicleParameters, band_m
               ) -> WheelbaseLearningOut:
    """The health's view of the wheelbase the vehicle learns (detectors.wheelbase); for one
    that learns none (``registered``), its registration's."""
    if band_m is None:
        learning = WheelbaseLearning()  # whatever it learned before does not apply
    estimate = learning.estimate
    low, high = estimate.interval_m if estimate else (None, None)
    return WheelbaseLearningOut(
        status="registered" if band_m is None else learning.status,
        value_m=estimate.value_m if estimate else None, ci_low_m=low, ci_high_m=high,
        profile_m=wheelbase_m(registered),
        learned_at=from_data_s(learning.learned_s) if learning.learned_s is not None else None,
        windows=learning.windows, required_windows=LEARN_WINDOWS)


def health(session: Session, vehicle_id: str) -> VehicleHealth:
    """The contract's health read-back: analyzed_through, baseline, corners, open faults."""
    require_vehicle(session, vehicle_id)
    record: DetectorStateRecord | None = repository.get_state(session, vehicle_id)
    state = DetectorState.from_dict(record.state) if record else DetectorState()
    # the active version (None: no analysis yet)
    version = record.detector_version if record else None
    b = state.baseline
    open_faults = repository.open_faults(session, vehicle_id, version)
    resolved = repository.list_faults(session, vehicle_id, "resolved", RESOLVED_LOOKED_AT, None,
                                      version)
    registered, band_m = registered_parameters(session, vehicle_id)
    params = in_force(registered, state.wheelbase, band_m)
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
            windows=b.windows,
            required_windows=BASELINE_MIN_WINDOWS,
            started_at=from_data_s(b.started_s) if b.started_s is not None else None,
            ready_at=from_data_s(b.ready_s) if b.ready_s is not None else None,
            wheelbase=_wheelbase(state.wheelbase, registered, band_m),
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
                   for name in (*RATIO_COLUMNS, SPRUNG_MASS_RATIO)}
        peaks = {peak: PeakOut(**{q: EstimateOut(**dataclasses.asdict(getattr(getattr(r, peak), q)))
                                  for q in (*PEAK_QUANTITIES, "amplitude")})
                 for peak in PEAKS}
    levels = state.baseline.levels.get(position)
    baseline = prognoses = None
    if levels is not None:
        baseline = {BY_NAME[name].ratio_column: level.ratio for name, level in levels.items()}
        baseline.update({q: state.baseline.peaks[position][q] for q in PEAK_COLUMNS})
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
    resolution, the latest calibration or change of the registered parameters, whose reference
    the windows before it do not share): a line does not fit across a step."""
    rows = repository.trend_windows(session, vehicle_id, position, version,
                                    from_data_s(state.baseline.ready_s), TREND_WINDOWS)
    if not rows:
        return None
    end_s = np.array([to_data_s(r.ended_at) for r in rows])
    log_ratios, since_s = {}, {}
    _, applies_from = reference_since(session, vehicle_id)  # earlier: another reference
    recalibrated = [to_data_s(applies_from)] if applies_from else []
    for p in FAULT_PARAMETERS:
        ratio, std = (np.array([getattr(r, column) for r in rows])
                      for column in (p.ratio_column, p.ratio_std_column))
        log_ratios[p.name] = np.log(ratio), std / ratio
        since_s[p.name] = max([end_s.max() - TREND_DAYS * DAY_S] + recalibrated + [
            to_data_s(f.resolved_at) if f.resolved_at else to_data_s(f.evidence_from) + WINDOW_S
            for f in faults if f.kind == p.kind])
    found = corner_prognoses(end_s, log_ratios, state.baseline.levels[position], params, since_s)
    return {BY_NAME[name].kind: PrognosisOut(**dataclasses.asdict(trend))
            for name, trend in found.items()} or None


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
    require_vehicle(session, vehicle_id)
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
