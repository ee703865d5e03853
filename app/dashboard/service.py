"""Rules of the dashboard queries: statuses, cursors, fault evidence, acknowledge and resolve.

Cursors are opaque to clients: URL-safe base64 of the JSON key of the last item of a page.
"""

from __future__ import annotations

import base64
import datetime as dt
import json
import math
import uuid
from collections.abc import Sequence

from sqlalchemy.orm import Session

from app.analysis import repository as analysis_repository
from app.analysis.assembly import Run
from app.analysis.readback import fault_out
from app.analysis.repository import OPEN_STATUSES
from app.analysis.rows import parameters_of
from app.analysis.service import notify_faults
from app.analysis.step import read_run
from app.auth.service import Principal
from app.core.errors import Conflict, InvalidInput, NotFound
from app.dashboard import repository, spectrum, transfer
from app.dashboard.schemas import (
    RESOLUTIONS_S,
    TREND_QUANTITIES,
    Coverage,
    CoverageDay,
    EvidenceRow,
    FaultActionOut,
    FaultDetail,
    FleetFault,
    FleetFaultPage,
    FleetPage,
    FleetVehicle,
    SpectrumChannel,
    TransferCurve,
    TransferFunctions,
    Trend,
    TrendPoint,
    WindowSpectrum,
    WindowSummary,
)
from app.models import Fault, utcnow
from app.vehicles.repository import get_vehicle
from app.vehicles.service import vehicle_parameters
from detectors.calibration import reference_shifts
from detectors.decision import DetectorState
from detectors.identification import CornerIdentification
from detectors.version import DETECTOR_VERSION
from detectors.vocabulary import (
    BY_KIND,
    FAULT_KIND_NAMES,
    FAULT_PARAMETERS,
    PARAMETER_NAMES,
    PEAK_COLUMN_UNITS,
)
from detectors.windows import analysis_windows
from model.parameters import CORNERS, VehicleParameters

#: Longest range a trend or coverage query may span.
MAX_RANGE = dt.timedelta(days=400)


def encode_cursor(key: list) -> str:
    return base64.urlsafe_b64encode(json.dumps(key).encode()).decode()


def decode_cursor(cursor: str | None, size: int) -> list | None:
    if cursor is None:
        return None
    try:
        key = json.loads(base64.urlsafe_b64decode(cursor.encode()))
    except (ValueError, UnicodeDecodeError):
        key = None
    if not isinstance(key, list) or len(key) != size:
        raise InvalidInput("cursor is not one this service returned", field="cursor")
    return key


def _require_vehicle(session: Session, vehicle_id: str) -> None:
    if get_vehicle(session, vehicle_id) is None:
        raise NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")


# --- fleet -----------------------------------------------------------------------------------

def fleet(session: Session, *, status: str | None = None, prefix: str | None = None,
          sort: str = "status", descending: bool = False, limit: int = 100,
          cursor: str | None = None, stale_after_h: float = 24.0,
          now: dt.datetime | None = None) -> FleetPage:
    """Every vehicle with its status and counts; filter by status and id prefix; keyset pages."""
    now = now or utcnow()
    after = decode_cursor(cursor, 2)
    rows = list(session.execute(repository.fleet_statement(
        now, stale_after_h * 3600.0, status, prefix, sort, descending, limit + 1,
        tuple(after) if after else None)))
    page = rows[:limit]
    items = [FleetVehicle(vehicle_id=r.vehicle_id, profile=r.profile, status=r.status,
                          open_faults=r.open_faults,
                          open_faults_by_kind={k: getattr(r, k) for k in FAULT_KIND_NAMES},
                          last_data_at=r.last_data_at, last_received_at=r.last_received_at,
                          analyzed_through=r.analyzed_through,
                          baseline_status=r.baseline_status) for r in page]
    next_cursor = (encode_cursor([page[-1].sort_key, page[-1].vehicle_id])
                   if len(rows) > limit else None)
    return FleetPage(items=items, next_cursor=next_cursor,
                     counts=repository.fleet_status_counts(session, now, stale_after_h * 3600.0))


# --- faults ----------------------------------------------------------------------------------

def fleet_fault(f: Fault) -> FleetFault:
    return FleetFault(**fault_out(f).model_dump(), vehicle_id=f.vehicle_id)


def faults(session: Session, *, vehicle_id: str | None = None,
           status: str | Sequence[str] | None = None,
           kind: str | None = None, position: str | None = None,
           detected_from: dt.datetime | None = None, detected_to: dt.datetime | None = None,
           limit: int = 50, cursor: str | None = None) -> FleetFaultPage:
    """Faults across the fleet, newest first, filtered; keyset pages on (detected_at, fault_id)."""
    key = decode_cursor(cursor, 2)
    try:
        after = (dt.datetime.fromisoformat(key[0]), uuid.UUID(key[1])) if key else None
    except (TypeError, ValueError):
        raise InvalidInput("cursor is not one this service returned", field="cursor") from None
    rows = list(session.scalars(repository.faults_statement(
        vehicle_id=vehicle_id, status=status, kind=kind, position=position,
        detected_from=detected_from, detected_to=detected_to, limit=limit + 1, after=after)))
    page = rows[:limit]
    next_cursor = (encode_cursor([page[-1].detected_at.isoformat(), str(page[-1].fault_id)])
                   if len(rows) > limit else None)
    return FleetFaultPage(items=[fleet_fault(f) for f in page], next_cursor=next_cursor)


def _get_fault(session: Session, fault_id: uuid.UUID) -> Fault:
    fault = repository.get_fault(session, fault_id)
    if fault is None:
        raise NotFound(f"no fault {fault_id}", field="fault_id")
    return fault


def _baseline_ratios(session: Session, vehicle_id: str, position: str) -> dict[str, float]:
    """The corner's healthy levels from the detector state (1, nominal, where none is stored)."""
    record = analysis_repository.get_state(session, vehicle_id)
    levels = (DetectorState.from_dict(record.state).baseline.levels.get(position, {})
              if record else {})
    return {name: levels[name].ratio if name in levels else 1.0 for name in PARAMETER_NAMES}


def fault_detail(session: Session, fault_id: uuid.UUID) -> FaultDetail:
    """A fault with its evidence as a table and the transfer functions behind it.

    Baseline curves use the corner's baseline ratios; current curves the same with the fault's
    parameter at its current level (``current_<parameter>_ratio`` of the evidence). The curves
    are drawn on the parameters the fault was found against (``faults.reference``; the
    parameters in force for a fault stored without), the corner's other levels moved onto them
    from the parameters in force (:func:`detectors.calibration.reference_shifts`), so a
    calibration, its retirement or a changed registration since leaves them as they were.
    """
    fault = _get_fault(session, fault_id)
    parameter = BY_KIND[fault.kind]
    name, column = parameter.name, parameter.ratio_column
    ev = fault.evidence
    now = vehicle_parameters(session, fault.vehicle_id)
    found_against = parameters_of(fault.reference) if fault.reference else now
    shifts = reference_shifts(found_against, now)[fault.position]
    baseline = {n: ratio * math.exp(shifts[n]) for n, ratio in
                _baseline_ratios(session, fault.vehicle_id, fault.position).items()}
    baseline[name] = ev.get(f"baseline_{column}", baseline[name])
    current = dict(baseline)
    current[name] = ev.get(f"current_{column}", baseline[name])
    rows = [(column, "1", baseline[name], current[name])]
    rows += [(q, u, ev[f"baseline_{q}"], ev[f"current_{q}"]) for q, u in PEAK_COLUMN_UNITS.items()
             if f"baseline_{q}" in ev and f"current_{q}" in ev]
    comparison = [EvidenceRow(quantity=q, unit=u, baseline=b, current=c,
                              change_pct=100.0 * (c / b - 1.0) if b else float("nan"))
                  for q, u, b, c in rows]
    tf = _transfer_functions(found_against, fault.position, baseline, current)
    actions = [FaultActionOut(action=a.action, actor=a.actor, at=a.at, note=a.note)
               for a in repository.fault_actions(session, fault.fault_id)]
    return FaultDetail(**fleet_fault(fault).model_dump(), parameter=name, comparison=comparison,
                       transfer_functions=tf, actions=actions)


def _transfer_functions(params: VehicleParameters, position: str, baseline: dict[str, float],
                        current: dict[str, float]) -> TransferFunctions:
    curves = transfer.corner_curves(params, position, baseline, current)
    return TransferFunctions(
        f_hz=transfer.F_HZ.tolist(), input=f"z_r{CORNERS.index(position) + 1}",
        ratios_baseline=baseline, ratios_current=current,
        curves=[TransferCurve(output=f"{q}_{position}", unit=transfer.CURVE_OUTPUTS[q],
                              baseline=m[0].tolist(), current=m[1].tolist())
                for q, m in curves.items()])


def corner_transfer(session: Session, vehicle_id: str, position: str) -> TransferFunctions | None:
    """A corner's transfer functions: baseline levels against its latest usable window's
    ratios (None before any usable window)."""
    _require_vehicle(session, vehicle_id)
    window = analysis_repository.latest_window(
        session, vehicle_id, position, analysis_repository.active_version(session, vehicle_id),
        usable_only=True)
    if window is None:
        return None
    baseline = _baseline_ratios(session, vehicle_id, position)
    current = {p.name: getattr(window, p.ratio_column) or 1.0 for p in FAULT_PARAMETERS}
    return _transfer_functions(vehicle_parameters(session, vehicle_id), position, baseline,
                               current)


def actor_name(session: Session, principal: Principal) -> str:
    """Who acted: the API key's role, id and label (the environment's admin token by name)."""
    if principal.credential_id is None:
        return f"{principal.role} token (RIDEWATCH_ADMIN_TOKEN)"
    label = repository.credential_label(session, principal.credential_id)
    return f"{principal.role} key {principal.credential_id}" + (f" ({label})" if label else "")


def acknowledge(session: Session, fault_id: uuid.UUID, principal: Principal,
                note: str | None = None) -> FaultDetail:
    """An open fault becomes acknowledged; who and when are recorded, and webhooks told
    (``fault.acknowledged``). 409 unless open."""
    fault = _get_fault(session, fault_id)
    at, actor = utcnow(), actor_name(session, principal)
    if not repository.set_fault_status(session, fault_id, ("open",), {
            "status": "acknowledged", "acknowledged_by": actor, "acknowledged_at": at}):
        raise Conflict(f"fault {fault_id} is {fault.status}; only an open fault can be "
                       "acknowledged", field="status")
    repository.record_action(session, fault_id, "acknowledge", actor, note, at)
    notify_faults(session, fault.vehicle_id, [("fault.acknowledged", fault_id)])
    session.expire_all()
    return fault_detail(session, fault_id)


def resolve(session: Session, fault_id: uuid.UUID, principal: Principal,
            note: str | None = None) -> FaultDetail:
    """An open or acknowledged fault is resolved by an operator (``resolution`` ``operator``:
    neither the detectors' return to baseline nor a reset). ``resolved_at`` is a data time: the
    vehicle's ``analyzed_through`` (not before ``detected_at``). Who and when are recorded, and
    webhooks told (``fault.resolved``)."""
    fault = _get_fault(session, fault_id)
    record = analysis_repository.get_state(session, fault.vehicle_id)
    through = record.analyzed_through if record else None
    resolved_at = max(fault.detected_at, through) if through else fault.detected_at
    at, actor = utcnow(), actor_name(session, principal)
    if not repository.set_fault_status(session, fault_id, OPEN_STATUSES, {
            "status": "resolved", "resolved_at": resolved_at, "resolution": "operator"}):
        raise Conflict(f"fault {fault_id} is already resolved", field="status")
    repository.record_action(session, fault_id, "resolve", actor, note, at)
    notify_faults(session, fault.vehicle_id, [("fault.resolved", fault_id)])
    session.expire_all()
    return fault_detail(session, fault_id)


# --- trends and coverage ---------------------------------------------------------------------

def time_range(since: dt.datetime | None, until: dt.datetime | None,
               default: dt.timedelta = MAX_RANGE, max_range: dt.timedelta = MAX_RANGE,
               names: tuple[str, str] = ("since", "until")) -> tuple[dt.datetime, dt.datetime]:
    """[since, until) checked: aware times, since first, spanning at most ``max_range``
    (``until`` defaults to now, ``since`` to ``default`` before it); errors name the query
    parameter (``names``)."""
    until = until or utcnow()
    since = since or until - default
    for name, value in zip(names, (since, until)):
        if value.tzinfo is None:
            raise InvalidInput(f"{name} needs a time zone (e.g. 2026-12-12T10:00:00Z)", field=name)
    if not since < until:
        raise InvalidInput(f"{names[0]} must be before {names[1]}", field=names[0])
    if until - since > max_range:
        raise InvalidInput(f"{names[0]} to {names[1]} spans {_duration(until - since)}, longer "
                           f"than the {_duration(max_range)} allowed", field=names[0])
    return since, until


def _duration(span: dt.timedelta) -> str:
    hours = span.total_seconds() / 3600
    return f"{hours / 24:g} days" if hours >= 48 else f"{hours:g} h"


def _from_epoch(seconds: int) -> dt.datetime:
    return dt.datetime.fromtimestamp(int(seconds), dt.UTC)


def trend(session: Session, vehicle_id: str, position: str, resolution: str,
          since: dt.datetime | None = None, until: dt.datetime | None = None,
          detector_version: str | None = None) -> Trend:
    """A corner's identified quantities averaged per bucket of ``resolution`` (in SQL), of
    ``detector_version`` (default: the vehicle's active version)."""
    _require_vehicle(session, vehicle_id)
    detector_version = (detector_version or analysis_repository.active_version(session, vehicle_id)
                        or DETECTOR_VERSION)
    width_s = RESOLUTIONS_S[resolution]
    since, until = time_range(since, until, min(dt.timedelta(seconds=200 * width_s),
                                                  MAX_RANGE))
    rows = session.execute(repository.trend_statement(vehicle_id, position, detector_version,
                                                      width_s, since, until))
    points = [TrendPoint(bucket_start=_from_epoch(r.bucket_s), windows=r.windows,
                         usable_windows=r.usable_windows,
                         mean={q: getattr(r, q) for q in TREND_QUANTITIES},
                         mean_std={q: getattr(r, f"{q}_std") for q in TREND_QUANTITIES})
              for r in rows]
    return Trend(vehicle_id=vehicle_id, position=position, resolution=resolution,
                 detector_version=detector_version, units=TREND_QUANTITIES, points=points)


def coverage(session: Session, vehicle_id: str, since: dt.datetime | None = None,
             until: dt.datetime | None = None) -> Coverage:
    """Batches received per UTC day of data: sequence gaps, late batches."""
    _require_vehicle(session, vehicle_id)
    since, until = time_range(since, until, dt.timedelta(days=30))
    days = [CoverageDay(day=_from_epoch(r.day_s).date(), batches=r.batches, samples=r.samples,
                        sequence_gaps=r.sequence_gaps, gap_events=r.gap_events,
                        late_batches=r.late_batches, first_data_at=r.first_data_at,
                        last_data_at=r.last_data_at)
            for r in session.execute(repository.coverage_statement(vehicle_id, since, until))]
    return Coverage(vehicle_id=vehicle_id, days=days)


# --- windows and their spectra ---------------------------------------------------------------

def _active_version(session: Session, vehicle_id: str) -> str:
    return analysis_repository.active_version(session, vehicle_id) or DETECTOR_VERSION


def corner_windows(session: Session, vehicle_id: str, position: str, since: dt.datetime,
                   until: dt.datetime, limit: int = 50) -> list[WindowSummary]:
    """A corner's windows of the active version starting in [since, until), newest first."""
    _require_vehicle(session, vehicle_id)
    rows = session.scalars(repository.corner_windows_statement(
        vehicle_id, position, _active_version(session, vehicle_id), since, until, limit))
    return [WindowSummary(started_at=w.started_at, ended_at=w.ended_at, usable=w.usable,
                          reason=w.reason, mean_speed_kmh=w.mean_speed_kmh,
                          tyre_stiffness_ratio=w.tyre_stiffness_ratio) for w in rows]


def window_extent(session: Session, vehicle_id: str, position: str, since: dt.datetime,
                  until: dt.datetime) -> tuple[dt.datetime, dt.datetime] | None:
    """First and last start of the corner's windows in [since, until) (None: no window)."""
    first, last = session.execute(repository.window_extent_statement(
        vehicle_id, position, _active_version(session, vehicle_id), since, until)).one()
    return None if first is None else (first, last)


#: Channels of a corner's spectrum: (name, title, unit).
#: A corner's node (detectors.windows.SENSORS) -> its spectrum's channel name, title and unit.
SPECTRUM_CHANNELS = {"accelerometer": ("acceleration", "Strut-top acceleration", "(m/s²)²/Hz"),
                     "tyre_pressure": ("pressure", "Dynamic tyre pressure", "kPa²/Hz")}


def window_spectrum(session: Session, vehicle_id: str, position: str,
                    started_at: dt.datetime) -> WindowSpectrum:
    """The measured spectra of the corner's window starting at ``started_at`` against the
    model's at its stored fit and at the baseline (:mod:`app.dashboard.spectrum`), from the
    window's stored samples. 404 without the window or its samples (retention deletes them),
    422 for a window nothing was fitted to."""
    _require_vehicle(session, vehicle_id)
    if started_at.tzinfo is None:
        raise InvalidInput("started_at needs a time zone (e.g. 2026-12-12T10:00:00Z)",
                           field="started_at")
    version = _active_version(session, vehicle_id)
    row = repository.get_window(session, vehicle_id, position, started_at, version)
    if row is None:
        raise NotFound(f"no window of {vehicle_id} at {position} starting {started_at}",
                       field="started_at")
    if not row.usable:
        raise InvalidInput(f"the window is unusable ({row.reason}): nothing was fitted",
                           field="started_at")
    run = Run(row.started_at, row.ended_at, 1, True, ())
    stream = read_run(session, vehicle_id, analysis_repository.corner_channels(session,
                                                                               vehicle_id), run)
    (window,) = analysis_windows(stream)
    if position not in window.positions or not window.usable:
        raise NotFound("the window's samples are no longer stored whole (retention deletes "
                       "raw samples after RIDEWATCH_RETENTION_DAYS)", field="started_at")
    record = analysis_repository.get_state(session, vehicle_id)
    levels = (DetectorState.from_dict(record.state).baseline.levels.get(position)
              if record else None)
    fit = CornerIdentification.from_dict(row.identification)
    found = spectrum.corner_spectra(window, vehicle_parameters(session, vehicle_id), position,
                                    fit.theta, {name: levels[name].log_ratio
                                                for name in spectrum.BASELINE_THETA}
                                    if levels else None)
    channels = [SpectrumChannel(channel=name, title=title, unit=unit,
                                measured=found.measured[k].tolist(),
                                fitted=found.fitted[k].tolist(),
                                baseline=found.baseline[k].tolist()
                                if found.baseline is not None else None)
                for k, (name, title, unit) in enumerate(SPECTRUM_CHANNELS[sensor]
                                                        for sensor in window.sensors_at(position))]
    return WindowSpectrum(vehicle_id=vehicle_id, position=position, started_at=row.started_at,
                          ended_at=row.ended_at, detector_version=version,
                          segments=found.segments, f_hz=found.f_hz.tolist(), channels=channels,
                          ratios={p.name: getattr(row, p.ratio_column)
                                  for p in FAULT_PARAMETERS})
