"""Vehicles: registration and its lifecycle.

``POST /api/v1/vehicles`` registers (admin); ``GET /api/v1/vehicles/{vehicle_id}`` reads
(reader); listing, ``PATCH`` (profile, overrides, calibration), decommissioning and issuing a
further device token are admin's.

Registration bodies are read as uploads are (:mod:`app.api.body`): a body that is not
``application/json`` is 415, and JSON is parsed with the same parser, so a body nested past its
depth is 415 (not JSON this service can read) rather than FastAPI's undocumented 400.
"""

from __future__ import annotations

from collections.abc import Callable, Coroutine
from typing import Any

from fastapi import APIRouter, Request, Response
from fastapi.routing import APIRoute
from starlette.exceptions import HTTPException

from app.api.body import parse_json
from app.api.deps import Admin, ReadSession, Reader, WriteSession
from app.api.errors import error_responses
from app.core.errors import UnsupportedMediaType
from app.auth.schemas import CredentialIssued
from app.vehicles import service
from app.vehicles.schemas import VehicleCreated, VehicleIn, VehicleList, VehicleOut, VehicleUpdate


class _JsonRequest(Request):
    async def json(self) -> Any:
        """The body parsed as uploads are; not JSON (or too deep) is 415."""
        if not hasattr(self, "_json"):
            try:
                self._json = parse_json(await self.body())
            except UnsupportedMediaType as exc:  # FastAPI turns any other error here into 400
                raise HTTPException(415, exc.message) from None
        return self._json


class JsonBodyRoute(APIRoute):
    """A route whose request body, if it has one, must be ``application/json`` (else 415)."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handler = super().get_route_handler()

        async def json_only(request: Request) -> Response:
            if self.body_field is not None:
                media_type = request.headers.get("content-type", "").split(";")[0].strip()
                if media_type.lower() != "application/json":
                    raise UnsupportedMediaType(f"Content-Type must be application/json, not "
                                               f"{media_type or 'missing'!r}")
            return await handler(_JsonRequest(request.scope, request.receive))

        return json_only


router = APIRouter(prefix="/api/v1/vehicles", tags=["vehicles"], route_class=JsonBodyRoute)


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


@router.get("", response_model=VehicleList, summary="Registered vehicles",
            responses=error_responses(401, 403, 503))
def list_vehicles(_: Admin, session: ReadSession) -> VehicleList:
    """Every vehicle by id, decommissioned ones included."""
    return service.list_vehicles(session)


@router.patch("/{vehicle_id}", response_model=VehicleOut, summary="Change a vehicle",
              responses=error_responses(401, 403, 404, 409, 415, 422, 503))
def update_vehicle(vehicle_id: str, changes: VehicleUpdate, _: Admin,
                   session: WriteSession) -> VehicleOut:
    """Profile, overrides (replaced whole) or nodes' sensitivity; 409 once decommissioned."""
    return service.update(session, vehicle_id, changes)


@router.post("/{vehicle_id}/decommission", response_model=VehicleOut,
             summary="Take a vehicle out of service",
             responses=error_responses(401, 403, 404, 422, 503))
def decommission_vehicle(vehicle_id: str, _: Admin, session: WriteSession) -> VehicleOut:
    """Its uploads are refused with 403 from then on (within the credential check interval on
    every worker); its data and analysis stay readable."""
    return service.decommission(session, vehicle_id)


@router.post("/{vehicle_id}/device-tokens", status_code=201, response_model=CredentialIssued,
             summary="Issue a further device token",
             responses=error_responses(401, 403, 404, 409, 422, 503))
def issue_device_token(vehicle_id: str, _: Admin, session: WriteSession) -> CredentialIssued:
    """A new token for the vehicle, shown only once; its other tokens keep working until
    revoked (``DELETE /api/v1/credentials/{credential_id}``)."""
    return service.issue_device_token(session, vehicle_id)
