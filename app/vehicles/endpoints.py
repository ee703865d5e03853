"""POST /api/v1/vehicles (admin), GET /api/v1/vehicles/{vehicle_id} (reader).

The registration body is read as uploads are (:mod:`app.api.body`), after the admin key is
checked and within :data:`REGISTRATION_MAX_BODY_BYTES`: not ``application/json`` is 415, and a
body nested past the parser's depth is 415 (not JSON this service can read).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter

from app.api.body import json_body, request_body
from app.api.deps import ReadSession, Reader, WriteSession, admin
from app.api.errors import error_responses
from app.vehicles import service
from app.vehicles.schemas import VehicleCreated, VehicleIn, VehicleOut

#: A registration is a few hundred bytes; 16 nodes with long ids and overrides stay far below.
REGISTRATION_MAX_BODY_BYTES = 64 * 1024

router = APIRouter(prefix="/api/v1/vehicles", tags=["vehicles"])


@router.post("", status_code=201, response_model=VehicleCreated, summary="Register a vehicle",
             responses=error_responses(401, 403, 408, 409, 413, 415, 422, 503),
             openapi_extra=request_body(VehicleIn, REGISTRATION_MAX_BODY_BYTES))
def register_vehicle(vehicle: Annotated[VehicleIn, json_body(VehicleIn,
                                                             REGISTRATION_MAX_BODY_BYTES, admin)],
                     session: WriteSession) -> VehicleCreated:
    """Register a vehicle with its nodes; the answer holds its device token, shown only once."""
    return service.register(session, vehicle)


@router.get("/{vehicle_id}", response_model=VehicleOut, summary="A vehicle's registration",
            responses=error_responses(401, 403, 404, 422, 503))
def get_vehicle(vehicle_id: str, _: Reader, session: ReadSession) -> VehicleOut:
    """Profile, overrides, nodes and a summary of the stored batches."""
    return service.describe(session, vehicle_id)
