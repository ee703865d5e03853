"""POST (admin) and GET (reader) /api/v1/vehicles/{vehicle_id}/events: maintenance events."""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from fastapi import APIRouter, Query

from app.api.body import json_body, request_body
from app.api.deps import Admin, Reader, ReadSession, WriteSession, admin
from app.api.errors import error_responses
from app.dashboard.service import actor_name
from app.maintenance import service
from app.maintenance.schemas import MaintenanceEventIn, MaintenanceEventList, MaintenanceEventOut

router = APIRouter(prefix="/api/v1/vehicles", tags=["maintenance"])
#: An event is a kind, a corner, a time and a note of at most 2000 characters.
EVENT_MAX_BODY_BYTES = 16 * 1024


@router.post("/{vehicle_id}/events", status_code=201, response_model=MaintenanceEventOut,
             summary="Record maintenance",
             responses=error_responses(401, 403, 404, 408, 413, 415, 422, 503),
             openapi_extra=request_body(MaintenanceEventIn, EVENT_MAX_BODY_BYTES))
def record_event(vehicle_id: str,
                 body: Annotated[MaintenanceEventIn,
                                 json_body(MaintenanceEventIn, EVENT_MAX_BODY_BYTES, admin)],
                 caller: Admin, session: WriteSession) -> MaintenanceEventOut:
    """The matching open faults resolve (`resolution: maintenance`, webhooks told) and the
    renewed parameter's baseline is learned again at the corner (every corner's tyre after a
    rotation) from the next 10 minutes of moving data after `at`."""
    return service.record(session, vehicle_id, body, actor_name(session, caller))


@router.get("/{vehicle_id}/events", response_model=MaintenanceEventList,
            summary="A vehicle's maintenance", responses=error_responses(401, 403, 404, 422, 503))
def list_events(vehicle_id: str, _: Reader, session: ReadSession,
                since: Annotated[dt.datetime | None, Query(description="Inclusive.")] = None,
                until: Annotated[dt.datetime | None, Query(description="Exclusive.")] = None
                ) -> MaintenanceEventList:
    """Oldest first: kind, corner, time, note, the faults each resolved."""
    return service.list_events(session, vehicle_id, since, until)
