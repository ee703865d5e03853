"""Vehicles: registration and its lifecycle.

``POST /api/v1/vehicles`` registers (admin); ``GET /api/v1/vehicles/{vehicle_id}`` reads
(reader); listing, ``PATCH`` (profile, overrides, calibration), decommissioning and issuing a
further device token are admin's. ``POST .../calibrations`` fits and stores a calibrated
profile version, ``POST .../calibrations/{version}/retire`` retires the one in force (admin,
:mod:`app.vehicles.calibrations`); reading them is a reader's.

Bodies are read as uploads are (:mod:`app.api.body`), after the admin key is
checked and within :data:`REGISTRATION_MAX_BODY_BYTES`: not ``application/json`` is 415, and a
body nested past the parser's depth is 415 (not JSON this service can read).
"""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path

from app.api.body import json_body, request_body
from app.api.deps import Admin, DatabaseDep, Reader, ReadSession, WriteSession, admin
from app.api.errors import error_responses
from app.auth.schemas import CredentialIssued
from app.vehicles import calibrations, reference, service
from app.vehicles.schemas import (
    CalibrationIn,
    CalibrationList,
    CalibrationOut,
    VehicleCreated,
    VehicleIn,
    VehicleList,
    VehicleOut,
    VehicleUpdate,
)

#: A registration is a few hundred bytes; 16 nodes with long ids and overrides stay far below.
REGISTRATION_MAX_BODY_BYTES = 64 * 1024
#: A calibration's body is two timestamps.
CALIBRATION_MAX_BODY_BYTES = 4 * 1024
#: The optional body of a calibration, read after the admin key is checked.
CalibrationBody = Annotated[CalibrationIn | None,
                            json_body(CalibrationIn, CALIBRATION_MAX_BODY_BYTES, admin,
                                      required=False)]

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


@router.get("", response_model=VehicleList, summary="Registered vehicles",
            responses=error_responses(401, 403, 503))
def list_vehicles(_: Admin, session: ReadSession) -> VehicleList:
    """Every vehicle by id, decommissioned ones included."""
    return service.list_vehicles(session)


@router.patch("/{vehicle_id}", response_model=VehicleOut, summary="Change a vehicle",
              responses=error_responses(401, 403, 404, 408, 409, 413, 415, 422, 503),
              openapi_extra=request_body(VehicleUpdate, REGISTRATION_MAX_BODY_BYTES))
def update_vehicle(vehicle_id: str,
                   changes: Annotated[VehicleUpdate, json_body(VehicleUpdate,
                                                               REGISTRATION_MAX_BODY_BYTES, admin)],
                   session: WriteSession) -> VehicleOut:
    """Profile, overrides (replaced whole) or nodes' sensitivity; 409 once decommissioned. The
    baseline follows the parameters in force: re-referenced where only a corner's tyre, damper
    or spring moved, learned again otherwise (:mod:`app.vehicles.reference`)."""
    return reference.update(session, vehicle_id, changes)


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


@router.post("/{vehicle_id}/calibrations", status_code=201, response_model=CalibrationOut,
             summary="Calibrate a vehicle's parameters",
             responses=error_responses(401, 403, 404, 408, 409, 413, 415, 422, 503),
             openapi_extra=request_body(CalibrationIn, CALIBRATION_MAX_BODY_BYTES,
                                        required=False))
def calibrate_vehicle(vehicle_id: str, body: CalibrationBody, caller: Admin,
                      database: DatabaseDep) -> CalibrationOut:
    """Fit the parameters the nodes observe (each instrumented corner's tyre, damper and spring;
    the sprung mass) from the vehicle's windows in the span, store them as its next calibrated
    profile version and move its baseline onto them; 422 naming the span when its windows are
    too few, 409 while a re-analysis of it is unfinished or once it is decommissioned."""
    return calibrations.calibrate(database, vehicle_id, body or CalibrationIn(),
                                  created_by=caller.key)


@router.post("/{vehicle_id}/calibrations/{version}/retire", status_code=201,
             response_model=CalibrationOut, summary="Retire the calibration in force",
             responses=error_responses(401, 403, 404, 409, 422, 503))
def retire_calibration(vehicle_id: str, version: Annotated[int, Path(ge=1, le=2**31 - 1)],
                       caller: Admin, database: DatabaseDep) -> CalibrationOut:
    """Store the next version with the values in force before ``version`` (the profile and
    registered overrides again, or the calibration before it) and move the baseline onto them;
    nothing is deleted. 409 unless ``version`` is the one in force, while a re-analysis of the
    vehicle is unfinished, or once it is decommissioned. No body is read."""
    return calibrations.retire(database, vehicle_id, version, created_by=caller.key)


@router.get("/{vehicle_id}/calibrations", response_model=CalibrationList,
            summary="A vehicle's calibrations", responses=error_responses(401, 403, 404, 422, 503))
def list_calibrations(vehicle_id: str, _: Reader, session: ReadSession) -> CalibrationList:
    """Every calibrated profile version, latest (the one in force) first."""
    return calibrations.list_calibrations(session, vehicle_id)


@router.get("/{vehicle_id}/calibrations/{version}", response_model=CalibrationOut,
            summary="One calibration of a vehicle",
            responses=error_responses(401, 403, 404, 422, 503))
def get_calibration(vehicle_id: str, version: Annotated[int, Path(ge=1, le=2**31 - 1)],
                    _: Reader, session: ReadSession) -> CalibrationOut:
    """One calibrated profile version, with its whole result."""
    return calibrations.get(session, vehicle_id, version)
