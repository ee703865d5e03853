"""The analysis's actions on a vehicle besides the worker step: the baseline reset, and the
webhook notifications of fault changes (the step's, a reset's, a maintenance event's, a fault
acknowledged or resolved on the dashboard), each in the caller's transaction."""

from __future__ import annotations

import uuid

from sqlalchemy.orm import Session

from app.analysis import repository
from app.analysis.assembly import to_data_s
from app.analysis.readback import fault_out, health, require_vehicle
from app.analysis.schemas import VehicleHealth
from app.vehicles.service import registered_parameters
from app.webhooks import service as webhooks
from detectors.decision import DetectorState
from detectors.version import DETECTOR_VERSION
from detectors.wheelbase import WheelbaseLearning


def reset_baseline(session: Session, vehicle_id: str) -> VehicleHealth:
    """Learn the baseline again from the next 10 minutes of moving data (from analyzed_through),
    against the wheelbase the vehicle learned if it keeps it
    (:meth:`detectors.wheelbase.WheelbaseLearning.kept`).

    The decision chains start afresh and the vehicle's open faults are resolved
    (``resolution: baseline_reset``, at the analysed data time). The state's revision rises, so
    a worker step computed on the old state is dropped and redone.
    """
    require_vehicle(session, vehicle_id)
    record = repository.get_state(session, vehicle_id)
    cursor = record.analyzed_through if record else None
    warm = record.warm_start if record else {}
    learning = DetectorState.wheelbase_of(record.state) if record else WheelbaseLearning()
    state = DetectorState(analyzed_through_s=to_data_s(cursor) if cursor else None,
                          wheelbase=learning.kept(registered_parameters(session, vehicle_id)[1]))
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
