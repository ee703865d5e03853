"""GET /api/v1/vehicles/{id}/health and /faults (reader); POST .../baseline/reset (admin)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from app.analysis import readback, service
from app.analysis.schemas import FaultPage, FaultStatus, VehicleHealth
from app.api.deps import Admin, Reader, ReadSession, WriteSession
from app.api.errors import error_responses

router = APIRouter(prefix="/api/v1/vehicles", tags=["analysis"])


@router.get("/{vehicle_id}/health", response_model=VehicleHealth, summary="A vehicle's health",
            responses=error_responses(401, 403, 404, 422, 503))
def get_health(vehicle_id: str, _: Reader, session: ReadSession) -> VehicleHealth:
    """How far the data is analysed, the baseline, each corner's status and latest estimates."""
    return readback.health(session, vehicle_id)


@router.get("/{vehicle_id}/faults", response_model=FaultPage, summary="A vehicle's faults",
            responses=error_responses(401, 403, 404, 422, 503))
def get_faults(vehicle_id: str, _: Reader, session: ReadSession,
               status: FaultStatus | None = None,
               limit: Annotated[int, Query(ge=1, le=500)] = 50,
               cursor: str | None = None) -> FaultPage:
    """Newest first; filter by status; page on with `next_cursor`."""
    return readback.faults(session, vehicle_id, status, limit, cursor)


@router.post("/{vehicle_id}/baseline/reset", response_model=VehicleHealth,
             summary="Learn the baseline again", responses=error_responses(401, 403, 404, 422, 503))
def reset_baseline(vehicle_id: str, _: Admin, session: WriteSession) -> VehicleHealth:
    """The baseline is learned again from the next 10 minutes of moving data; no fault is raised
    while it learns; the vehicle's open faults are resolved (`resolution: baseline_reset`)."""
    return service.reset_baseline(session, vehicle_id)
