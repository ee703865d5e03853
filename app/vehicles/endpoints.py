"""POST /api/v1/vehicles (admin), GET /api/v1/vehicles/{vehicle_id} (reader)."""

from __future__ import annotations

from fastapi import APIRouter

from app.api.deps import Admin, ReadSession, Reader, WriteSession
from app.api.errors import error_responses
from app.vehicles import service
from app.vehicles.schemas import VehicleCreated, VehicleIn, VehicleOut

router = APIRouter(prefix="/api/v1/vehicles", tags=["vehicles"])


@router.post("", status_code=201, response_model=VehicleCreated, summary="Register a vehicle",
             responses=error_responses(401, 403, 409, 415, 422, 503))
def register_vehicle(vehicle: VehicleIn, _: Admin, session: WriteSession) -> VehicleCreated:
    """Register a vehicle with its nodes; the answer holds its device token, shown only once."""
    return service.register(session, vehicle)


@router.get("/{vehicle_id}", response_model=VehicleOut, summary="A vehicle's registration",
            responses=error_responses(401, 403, 404, 422, 503))
def get_vehicle(vehicle_id: str, _: Reader, session: ReadSession) -> VehicleOut:
    """Profile, overrides, nodes and a summary of the stored batches."""
    return service.describe(session, vehicle_id)
