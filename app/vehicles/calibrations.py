"""Calibrated profile versions of a vehicle: fitted from its stored windows, used by its analysis.

:func:`calibrate` pools the vehicle's usable windows (:func:`detectors.calibration.calibrate`)
in a read transaction, then stores version N + 1 in a short write transaction (the fit takes
seconds; a write transaction held as long would stall every upload on SQLite, whose writers are
serialised, and the vehicle's worker steps on PostgreSQL). The write re-references the state
as it is then (worker steps in between analysed against the old parameters, as every window
analysed before the calibration's ``created_at`` is), and refuses with 409 if the vehicle's
calibrations or its detector version moved on, or a re-analysis of it started, meanwhile:

1. the windows: the active version's, within the asked span, and analysed against the vehicle's
   current parameters (after its latest calibration): a window's ratios are relative to the
   parameters in force when it was analysed, so windows of different references are never
   pooled (a recalibration needs drives since the last one; a vehicle that learned its
   wheelbase pools from where it was learned on, :func:`_since`); the latest
   :data:`MAX_WINDOWS` of them, which bounds the request's reads;
2. the detector state (its row locked on PostgreSQL in the write; SQLite serialises writers) is
   re-referenced to the calibrated parameters (:func:`detectors.calibration.rereference`:
   exact for the parameters the fit scales, every decision stays as it was) and stored with
   its revision raised, so a worker step computed on the old parameters is dropped and redone
   on the new;
3. the calibration row: this version's fitted values over the earlier versions' still in force,
   their stds, the whole result and its warnings, who and when.

From then on :func:`app.vehicles.service.vehicle_parameters` (the analysis, the read-back, the
dashboard, re-analysis) is profile + registered overrides + this version (+ a wheelbase the
vehicle learned, :mod:`detectors.wheelbase`). Stored windows are
never rewritten: those analysed before ``created_at`` stay relative to the earlier reference
(``applies_from`` is the data time from which new windows are relative to this one). A
calibration is refused while a re-analysis job that covers the vehicle is unfinished (its
chunks and handed-on state would straddle two references). The check comes after the state
row's lock, which a job's creation takes too (:func:`app.jobs.service.create_job`): on
PostgreSQL a job created while a calibration commits waits for it, or the calibration sees the
job.

:func:`retire` stores a version that retires the one in force (nothing deleted; the values in
force before it apply again) and re-references the state the same way.

The calibration also reads the wheelbase from the data (:func:`detectors.wheelbase.
wheelbase_from_speeds`): the raw samples of the latest windows at corners with both nodes,
fitted again with the speed free. It is reported (and warned of where the parameters' lies
outside its interval), not applied: a change of geometry maps no window's fit onto another, so
registering it (``PATCH``) learns the baseline again (:mod:`app.vehicles.reference`), which a
calibration must not do unasked. A car registered with a class profile has learned its
wheelbase before its baseline (:mod:`detectors.wheelbase`); its calibration pools only the
windows analysed against it (from ``learned_s`` on).
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import logging

import numpy as np
from sqlalchemy.orm import Session

from app.analysis import repository as analysis
from app.analysis.assembly import Run, from_data_s
from app.analysis.step import read_run
from app.core.db import Database
from app.core.errors import Conflict, InvalidInput, NotFound
from app.models import DetectorStateRecord, VehicleCalibration, utcnow
from app.vehicles import repository
from app.vehicles.reference import move_state, no_unfinished_job
from app.vehicles.schemas import (
    CalibratedParameterOut,
    CalibrationIn,
    CalibrationList,
    CalibrationOut,
    CalibrationWarning,
    WheelbaseOut,
)
from app.vehicles.service import (
    existing,
    in_service,
    parameters_in_force,
    vehicle_parameters,
)
from detectors.calibration import (
    CalibratedParameter,
    CalibrationError,
    prior_ranges,
    reference_shifts,
)
from detectors.calibration import calibrate as fit
from detectors.decision import DetectorState
from detectors.identification import CornerIdentification
from detectors.wheelbase import (
    WHEELBASE_WINDOWS,
    WheelbaseEstimate,
    delay_speeds,
    wheelbase_from_speeds,
)
from detectors.windows import SENSORS

log = logging.getLogger(__name__)

#: Windows a calibration pools at most, the latest in its span: 20 hours of driving at one
#: corner, or 5 at four, where the pooled std has long stopped mattering against what the held
#: parameters allow (detectors.calibration).
MAX_WINDOWS = 2400


def calibrate(database: Database, vehicle_id: str, body: CalibrationIn,
              created_by: str | None) -> CalibrationOut:
    """Fit, re-reference and store the vehicle's next calibration (module docstring). 422 naming
    ``since``/``until`` (or ``vehicle_id`` without a span) when the windows are too few; 409
    for a decommissioned vehicle, an unfinished re-analysis of it, or its calibrations or
    detector version moving on during the fit."""
    with database.read() as session:
        vehicle = in_service(session, vehicle_id)
        no_unfinished_job(session, vehicle_id, "calibrate")
        record = analysis.get_state(session, vehicle_id)
        latest = repository.latest_calibration(session, vehicle_id)
        reference, band_m = parameters_in_force(session, vehicle_id)
        rows = [] if record is None else repository.calibration_windows(
            session, vehicle_id, record.detector_version, _since(body.since, record, band_m),
            body.until, repository.reference_since(session, vehicle_id)[0], MAX_WINDOWS)
        channels = set(analysis.corner_channels(session, vehicle_id))
        sensors = {p: tuple(s for s in SENSORS if (s, p) in channels) for _, p in channels if p}
        delay_windows = _delay_windows(session, vehicle_id, rows, sensors, channels)
        spans = [(r.position, r.started_at, r.ended_at) for r in rows]
        identifications = [CornerIdentification.from_dict(r.identification) for r in rows]
        version = (latest.version if latest else 0) + 1
        earlier = (dict(latest.parameters), dict(latest.stds)) if latest else ({}, {})
    try:
        result = fit(identifications, reference, prior_ranges(vehicle.profile), sensors)
    except CalibrationError as exc:
        since = f" analysed since calibration {version - 1}" if version > 1 else ""
        raise InvalidInput(f"{exc} (usable windows{since} in the span)",
                           field=_span_field(body)) from None
    assert record is not None, "windows come from an analysed vehicle"
    used = [(start, end) for position, start, end in spans if position in result.positions]
    report = {name: _parameter_out(p) for name, p in result.parameters.items()}
    warnings = [CalibrationWarning(parameter=p.name, message=_warning(p))
                for p in result.parameters.values() if p.outside_prior]
    wheelbase = _wheelbase(delay_windows, reference, vehicle.profile)
    if wheelbase is not None and wheelbase.reference_outside:
        warnings.append(CalibrationWarning(parameter="wheelbase",
                                           message=_wheelbase_warning(wheelbase, reference)))
    with database.write() as session:
        in_service(session, vehicle_id)
        current = analysis.get_state(session, vehicle_id, lock=True)
        no_unfinished_job(session, vehicle_id, "calibrate")  # after the lock (create_job's)
        now_latest = repository.latest_calibration(session, vehicle_id)
        if (current is None or current.detector_version != record.detector_version
                or (now_latest.version if now_latest else 0) != version - 1
                or vehicle_parameters(session, vehicle_id) != reference):
            raise Conflict("the vehicle's calibrations, parameters or detector version moved "
                           "on while calibrating; try again", field="vehicle_id")
        move_state(session, vehicle_id, current, result.shifts(), "while calibrating")
        values = {
            "vehicle_id": vehicle_id, "version": version,
            "data_from": min(start for start, _ in used),
            "data_until": max(end for _, end in used),
            "windows": result.windows, "positions": list(result.positions),
            "applies_from": current.analyzed_through,
            "parameters": {**earlier[0], **result.overrides()},
            "stds": {**earlier[1], **result.stds()},
            "report": {"result": {n: p.model_dump() for n, p in report.items()},
                       "warnings": [w.model_dump() for w in warnings],
                       "wheelbase": (None if wheelbase is None else
                                     _wheelbase_out(wheelbase, reference).model_dump())},
            "created_by": created_by, "created_at": utcnow()}
        if not repository.insert_calibration(session, values):
            raise Conflict(f"calibration {version} of {vehicle_id!r} was stored by a "
                           "concurrent request; read it, or try again", field="vehicle_id")
        return get(session, vehicle_id, version)


def retire(database: Database, vehicle_id: str, version: int,
           created_by: str | None) -> CalibrationOut:
    """Retire the calibration in force: store version N + 1 with the values in force before
    version N (the earlier version's, or none: the profile and registered overrides again),
    ``retires`` = N, and move the detector state onto that reference as a calibration does
    (:func:`detectors.calibration.rereference` over
    :func:`detectors.calibration.reference_shifts`: every decision stays as it was). Nothing is
    deleted: version N stays readable, and windows analysed while it was in force stay relative
    to it. A retirement is itself a version in force, so retiring it restores version N's
    values. 404 for an unknown version, 409 for one not in force, a decommissioned vehicle, an
    unfinished re-analysis of it, or its analysis moving on meanwhile."""
    with database.write() as session:
        in_service(session, vehicle_id)
        retired = repository.get_calibration(session, vehicle_id, version)
        if retired is None:
            raise NotFound(f"vehicle {vehicle_id!r} has no calibration {version}",
                           field="version")
        latest = repository.latest_calibration(session, vehicle_id)
        assert latest is not None, "a stored version implies a latest one"
        if latest.version != version:
            raise Conflict(f"calibration {version} is not in force (version {latest.version} "
                           "is); only the version in force can be retired", field="version")
        state = analysis.get_state(session, vehicle_id, lock=True)
        no_unfinished_job(session, vehicle_id, "retire it")  # after the lock (create_job's)
        before = repository.get_calibration(session, vehicle_id, version - 1)
        old_reference = vehicle_parameters(session, vehicle_id)
        if not repository.insert_calibration(session, {
                "vehicle_id": vehicle_id, "version": version + 1, "retires": version,
                "data_from": None, "data_until": None, "windows": 0,
                "positions": list(retired.positions),
                "applies_from": state.analyzed_through if state else None,
                "parameters": dict(before.parameters) if before else {},
                "stds": dict(before.stds) if before else {},
                "report": {"result": {}, "warnings": []},
                "created_by": created_by, "created_at": utcnow()}):
            raise Conflict(f"calibration {version + 1} of {vehicle_id!r} was stored by a "
                           "concurrent request; read it, or try again", field="version")
        if state is not None:
            move_state(session, vehicle_id, state,
                       reference_shifts(old_reference, vehicle_parameters(session, vehicle_id)),
                       "while retiring")
        return get(session, vehicle_id, version + 1)


def _delay_windows(session: Session, vehicle_id: str, rows, sensors, channels) -> list:
    """The stored samples (one SensorStream each: the speed and the corner's nodes) of the
    latest :data:`detectors.wheelbase.WHEELBASE_WINDOWS` of ``rows`` at corners with both
    nodes, for the wheelbase's delay fits (raw samples retention deleted read as dropout and
    are skipped by them)."""
    both = [r for r in rows if set(sensors.get(r.position, ())) == set(SENSORS)]
    streams = []
    for r in both[-WHEELBASE_WINDOWS:]:
        run = Run(r.started_at, r.ended_at, 1, True, ())
        stream = read_run(session, vehicle_id, [(s, p) for s, p in channels
                                                if p is None or p == r.position], run)
        if stream is not None:
            streams.append(stream)
    return streams


def _since(since: dt.datetime | None, record: DetectorStateRecord,
           band_m: tuple[float, float] | None) -> dt.datetime | None:
    """The span's start: ``since``, or later where the vehicle learned its wheelbase
    (detectors.wheelbase): the windows before it were analysed against the profile's."""
    learning = DetectorState.wheelbase_of(record.state)
    if band_m is None or not learning.learned or learning.learned_s is None:
        return since
    learned = from_data_s(learning.learned_s)
    return learned if since is None else max(since, learned)


def _wheelbase(streams, reference, profile: str) -> WheelbaseEstimate | None:
    """The wheelbase the windows' rear-wheel delay shows (detectors.wheelbase), or None
    (also where a delay fit fails: the wheelbase is a report, the calibration stands)."""
    try:
        speeds = [s for stream in streams for s in delay_speeds(stream, reference)]
        return wheelbase_from_speeds(speeds, reference, prior_ranges(profile))
    except (ArithmeticError, ValueError, np.linalg.LinAlgError):
        log.warning("the wheelbase's delay fits failed; the calibration reports none",
                    exc_info=True)
        return None


def _wheelbase_out(w: WheelbaseEstimate, reference) -> WheelbaseOut:
    low, high = w.interval_m
    return WheelbaseOut(value_m=w.value_m, std_m=w.std_m, ci_low_m=low, ci_high_m=high,
                        reference_m=w.reference_m, windows=w.windows,
                        overrides=w.overrides(reference))


def _wheelbase_warning(w: WheelbaseEstimate, reference) -> str:
    low, high = w.interval_m
    split = ", ".join(f"{n} = {v:.3f} m" for n, v in w.overrides(reference).items())
    return (f"the rear wheels' delay puts the wheelbase at {w.value_m:.3f} m (95 % {low:.3f}-"
            f"{high:.3f}) against the parameters' {w.reference_m:.3f} m: register {split} "
            "(PATCH the vehicle; the baseline is then learned again)")


def list_calibrations(session: Session, vehicle_id: str) -> CalibrationList:
    existing(session, vehicle_id)
    return CalibrationList(items=[_out(c) for c in repository.list_calibrations(session,
                                                                                vehicle_id)])


def get(session: Session, vehicle_id: str, version: int) -> CalibrationOut:
    existing(session, vehicle_id)
    found = repository.get_calibration(session, vehicle_id, version)
    if found is None:
        raise NotFound(f"vehicle {vehicle_id!r} has no calibration {version}", field="version")
    return _out(found)


def _span_field(body: CalibrationIn) -> str:
    """The input a caller widens when the windows are too few: the span's start, its end, or
    (no span given) the vehicle, which has not driven enough yet."""
    return "since" if body.since else "until" if body.until else "vehicle_id"


def _parameter_out(p: CalibratedParameter) -> CalibratedParameterOut:
    low, high = p.interval or (None, None)
    fields = dataclasses.asdict(p)
    return CalibratedParameterOut(**{k: v for k, v in fields.items()
                                     if k not in ("name", "n_windows")},
                                  ci_low=low, ci_high=high, windows=p.n_windows)


def _warning(p: CalibratedParameter) -> str:
    assert p.interval is not None and p.prior_range is not None
    (low, high), (lo, hi) = p.interval, p.prior_range
    return (f"{p.name} fitted {p.value:.6g} (95 % {low:.6g}-{high:.6g}) lies outside the "
            f"profile class's range {lo:.6g}-{hi:.6g}: a car unlike its class, or a fault "
            "present during the span (now calibrated in: the baseline will not flag it)")


def _out(c: VehicleCalibration) -> CalibrationOut:
    return CalibrationOut(
        vehicle_id=c.vehicle_id, version=c.version, created_at=c.created_at,
        created_by=c.created_by, retires=c.retires, data_from=c.data_from,
        data_until=c.data_until,
        windows=c.windows, positions=c.positions, applies_from=c.applies_from,
        parameters=c.parameters, stds=c.stds,
        result={n: CalibratedParameterOut(**p) for n, p in c.report["result"].items()},
        wheelbase=WheelbaseOut(**c.report["wheelbase"]) if c.report.get("wheelbase") else None,
        warnings=[CalibrationWarning(**w) for w in c.report["warnings"]])
