"""SQL of maintenance events and the faults they resolve."""

from __future__ import annotations

import datetime as dt
import uuid
from collections.abc import Sequence

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from app.analysis.repository import OPEN_STATUSES
from app.models import Fault, MaintenanceEvent, utcnow


def add_event(session: Session, values: dict) -> MaintenanceEvent:
    event = MaintenanceEvent(**values)
    session.add(event)
    session.flush()
    return event


def events(session: Session, vehicle_id: str, since: dt.datetime | None,
           until: dt.datetime | None) -> list[MaintenanceEvent]:
    """The vehicle's events with ``at`` in [since, until), oldest first."""
    where = [MaintenanceEvent.vehicle_id == vehicle_id]
    if since is not None:
        where.append(MaintenanceEvent.at >= since)
    if until is not None:
        where.append(MaintenanceEvent.at < until)
    return list(session.scalars(select(MaintenanceEvent).where(*where)
                                .order_by(MaintenanceEvent.at, MaintenanceEvent.id)))


def resolve_for_maintenance(session: Session, vehicle_id: str, version: str | None,
                            kinds: Sequence[str], positions: Sequence[str] | None,
                            at: dt.datetime) -> list[uuid.UUID]:
    """Resolve the open faults of ``kinds`` at ``positions`` (None: any) whose evidence began
    before ``at`` (a fault whose evidence began after the work is not mended by it), at
    ``at`` or their detection if later; their ids, oldest detection first."""
    where = [Fault.vehicle_id == vehicle_id, Fault.status.in_(OPEN_STATUSES),
             Fault.kind.in_(list(kinds)), Fault.evidence_from < at]
    if version is not None:
        where.append(Fault.detector_version == version)
    if positions is not None:
        where.append(Fault.position.in_(list(positions)))
    found = list(session.execute(select(Fault.fault_id, Fault.detected_at).where(*where)
                                 .order_by(Fault.detected_at, Fault.fault_id)
                                 .with_for_update()))
    for fault_id, detected_at in found:
        session.execute(update(Fault).where(Fault.fault_id == fault_id).values(
            status="resolved", resolved_at=max(at, detected_at), resolution="maintenance",
            updated_at=utcnow()))
    return [fault_id for fault_id, _ in found]
