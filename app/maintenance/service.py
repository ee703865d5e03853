"""Rules of maintenance events: which faults an event resolves, which baselines it resets.

| kind | faults resolved (open, evidence begun before ``at``) | learned again |
|---|---|---|
| ``tyre_inflated``, ``tyre_replaced`` | ``tyre_under_inflation`` at the corner | its tyre |
| ``tyres_rotated`` | ``tyre_under_inflation`` at every corner | every tyre |
| ``damper_replaced`` | ``damper_wear`` at the corner | its damper |
| ``spring_replaced`` | ``spring_weakening`` at the corner | its spring |
| ``other`` | none | nothing (an annotation) |

Faults resolve with ``resolution: maintenance`` at ``at`` (their detection if later), and
webhooks are told (``fault.resolved``). A reset parameter is learned again from the corner's
next 10 minutes of moving data after ``at`` (:func:`detectors.decision.relearn_corner`); the
corner's other parameters and the other corners stay monitored. A rotation moves every tyre
to another corner, so every corner's tyre level is learned again: a level cannot be carried
with its tyre, since the identified stiffness is relative to the corner it runs at (load and
nominal) and the corner's DTPS gain to its new tyre (u) is new too. The event, the state, the
faults and the notifications are one transaction.
"""

from __future__ import annotations

import datetime as dt

from sqlalchemy.orm import Session

from app.analysis import repository as analysis_repository
from app.analysis.assembly import to_data_s
from app.analysis.service import notify_faults
from app.core.errors import InvalidInput, NotFound
from app.maintenance import repository
from app.maintenance.schemas import MaintenanceEventIn, MaintenanceEventList, MaintenanceEventOut
from app.models import MaintenanceEvent, utcnow
from app.vehicles.repository import get_vehicle
from detectors.decision import DetectorState, relearn_corner
from detectors.vocabulary import DAMPER, SPRING, TYRE
from model.parameters import CORNERS

#: Kind -> the fault parameters it renews (none: the event touches no fault).
RENEWS = {"tyre_inflated": (TYRE,), "tyre_replaced": (TYRE,), "tyres_rotated": (TYRE,),
          "damper_replaced": (DAMPER,), "spring_replaced": (SPRING,), "other": ()}
#: Kinds done on every corner at once, without a position.
WHOLE_CAR = ("tyres_rotated",)
#: How far ahead of the server's clock ``at`` may lie (clocks a little apart).
MAX_AHEAD = dt.timedelta(minutes=5)


def _out(e: MaintenanceEvent) -> MaintenanceEventOut:
    return MaintenanceEventOut(event_id=e.id, vehicle_id=e.vehicle_id, kind=e.kind,
                               position=e.position, at=e.at, note=e.note,
                               resolved_faults=e.resolved_faults, recorded_by=e.recorded_by,
                               recorded_at=e.recorded_at)


def _require_vehicle(session: Session, vehicle_id: str) -> None:
    if get_vehicle(session, vehicle_id) is None:
        raise NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")


def _checked(body: MaintenanceEventIn, now: dt.datetime) -> dt.datetime:
    """The event's time; refuses a position where none belongs or a missing one."""
    if body.kind in WHOLE_CAR and body.position is not None:
        raise InvalidInput(f"{body.kind} concerns every corner; give no position",
                           field="position")
    if RENEWS[body.kind] and body.kind not in WHOLE_CAR and body.position is None:
        raise InvalidInput(f"{body.kind} needs the corner worked on", field="position")
    at = body.at or now
    if at.tzinfo is None:
        raise InvalidInput("at needs a time zone (e.g. 2026-12-18T09:30:00Z)", field="at")
    if at > now + MAX_AHEAD:
        raise InvalidInput("at lies in the future", field="at")
    return at


def record(session: Session, vehicle_id: str, body: MaintenanceEventIn,
           recorded_by: str | None) -> MaintenanceEventOut:
    """Store the event; resolve the faults it mends and reset the baselines it renews (module
    docstring), in the caller's transaction."""
    _require_vehicle(session, vehicle_id)
    now = utcnow()
    at = _checked(body, now)
    renewed = RENEWS[body.kind]
    parameters = tuple(p.name for p in renewed)
    positions = list(CORNERS) if body.kind in WHOLE_CAR else [body.position]
    resolved = []
    if parameters:
        stored = analysis_repository.get_state(session, vehicle_id, lock=True)
        if stored is not None:
            state = DetectorState.from_dict(stored.state)
            for position in positions:
                state = relearn_corner(state, position, parameters, to_data_s(at))
            analysis_repository.save_state(session, vehicle_id, stored.revision, {
                "state": state.to_dict(), "baseline_status": state.baseline.status,
                "baseline_progress_s": state.baseline.progress_s})
        resolved = repository.resolve_for_maintenance(
            session, vehicle_id, stored.detector_version if stored else None,
            [p.kind for p in renewed], positions, at)
        notify_faults(session, vehicle_id, [("fault.resolved", f) for f in resolved])
    event = repository.add_event(session, {
        "vehicle_id": vehicle_id, "kind": body.kind, "position": body.position, "at": at,
        "note": body.note, "resolved_faults": [str(f) for f in resolved],
        "recorded_by": recorded_by, "recorded_at": now})
    return _out(event)


def list_events(session: Session, vehicle_id: str, since: dt.datetime | None = None,
                until: dt.datetime | None = None) -> MaintenanceEventList:
    _require_vehicle(session, vehicle_id)
    for name, value in (("since", since), ("until", until)):
        if value is not None and value.tzinfo is None:
            raise InvalidInput(f"{name} needs a time zone (e.g. 2026-12-12T10:00:00Z)",
                               field=name)
    return MaintenanceEventList(items=[_out(e) for e in repository.events(session, vehicle_id,
                                                                          since, until)])
