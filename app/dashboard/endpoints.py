"""Dashboard queries (reader) and fault actions (admin) under /api/v1."""

from __future__ import annotations

import datetime as dt
import uuid
from typing import Annotated

from fastapi import APIRouter, Query

from app.analysis.schemas import FaultKind, FaultStatus
from app.api.body import json_body, request_body
from app.api.deps import Admin, Reader, ReadSession, WriteSession, admin
from app.api.errors import error_responses
from app.dashboard import service
from app.dashboard.schemas import (
    Coverage,
    FaultActionIn,
    FaultDetail,
    FleetFaultPage,
    FleetPage,
    FleetSort,
    Resolution,
    Trend,
    VehicleStatus,
    WindowSpectrum,
)
from app.schemas import Position

router = APIRouter(prefix="/api/v1", tags=["dashboard"])
READ_ERRORS = error_responses(401, 403, 404, 422, 503)
ACTION_ERRORS = error_responses(401, 403, 404, 408, 409, 413, 415, 422, 503)
#: An action's body holds a note of at most 2000 characters (12 kB even if all escaped).
ACTION_MAX_BODY_BYTES = 16 * 1024
#: The optional body of a fault action, read after the admin key is checked.
ActionBody = Annotated[FaultActionIn | None,
                       json_body(FaultActionIn, ACTION_MAX_BODY_BYTES, admin, required=False)]
ACTION_BODY_DOC = request_body(FaultActionIn, ACTION_MAX_BODY_BYTES, required=False)


@router.get("/fleet", response_model=FleetPage, summary="Fleet overview", responses=READ_ERRORS)
def get_fleet(_: Reader, session: ReadSession,
              status: VehicleStatus | None = None,
              prefix: Annotated[str | None, Query(max_length=64,
                                                  description="vehicle_id prefix")] = None,
              sort: FleetSort = "status", descending: bool = False,
              stale_after_h: Annotated[float, Query(gt=0, le=24 * 365, description=(
                  "Hours without data after which a vehicle is `no_recent_data`."))] = 24.0,
              limit: Annotated[int, Query(ge=1, le=1000)] = 100,
              cursor: str | None = None) -> FleetPage:
    """Every vehicle with its status (fault / no_recent_data / learning / ok), open faults by
    kind, last data time and `analyzed_through`. `sort=status` puts the most urgent first."""
    return service.fleet(session, status=status, prefix=prefix, sort=sort, descending=descending,
                         limit=limit, cursor=cursor, stale_after_h=stale_after_h)


@router.get("/faults", response_model=FleetFaultPage, summary="Faults across the fleet",
            responses=READ_ERRORS)
def get_faults(_: Reader, session: ReadSession,
               vehicle_id: str | None = None, status: FaultStatus | None = None,
               kind: FaultKind | None = None, position: Position | None = None,
               detected_from: Annotated[dt.datetime | None, Query(
                   description="Data time, inclusive.")] = None,
               detected_to: Annotated[dt.datetime | None, Query(
                   description="Data time, exclusive.")] = None,
               limit: Annotated[int, Query(ge=1, le=500)] = 50,
               cursor: str | None = None) -> FleetFaultPage:
    """Newest first (by `detected_at`); page on with `next_cursor`."""
    return service.faults(session, vehicle_id=vehicle_id, status=status, kind=kind,
                          position=position, detected_from=detected_from,
                          detected_to=detected_to, limit=limit, cursor=cursor)


@router.get("/faults/{fault_id}", response_model=FaultDetail, summary="A fault with its evidence",
            responses=READ_ERRORS)
def get_fault(fault_id: uuid.UUID, _: Reader, session: ReadSession) -> FaultDetail:
    """Baseline against current parameter ratio, peak frequencies and damping ratios, and the
    corner's transfer functions (|H| per metre of road, baseline and current), the actions."""
    return service.fault_detail(session, fault_id)


@router.post("/faults/{fault_id}/acknowledge", response_model=FaultDetail,
             summary="Acknowledge a fault", responses=ACTION_ERRORS,
             openapi_extra=ACTION_BODY_DOC)
def acknowledge(fault_id: uuid.UUID, caller: Admin, body: ActionBody,
                session: WriteSession) -> FaultDetail:
    """An open fault becomes `acknowledged`; `acknowledged_by`/`_at` record who and when."""
    return service.acknowledge(session, fault_id, caller, body.note if body else None)


@router.post("/faults/{fault_id}/resolve", response_model=FaultDetail,
             summary="Resolve a fault", responses=ACTION_ERRORS,
             openapi_extra=ACTION_BODY_DOC)
def resolve(fault_id: uuid.UUID, caller: Admin, body: ActionBody,
            session: WriteSession) -> FaultDetail:
    """An open or acknowledged fault becomes `resolved` (by an operator: `resolution` null);
    the action (who, when, note) is listed in `actions`."""
    return service.resolve(session, fault_id, caller, body.note if body else None)


@router.get("/vehicles/{vehicle_id}/trends/{position}", response_model=Trend,
            summary="A corner's trends", responses=READ_ERRORS)
def get_trend(vehicle_id: str, position: Position, _: Reader, session: ReadSession,
              resolution: Resolution = "day",
              since: Annotated[dt.datetime | None, Query(description=(
                  "Data time, inclusive (default: 200 buckets before `until`)."))] = None,
              until: Annotated[dt.datetime | None, Query(description=(
                  "Data time, exclusive (default: now)."))] = None) -> Trend:
    """Identified wheel-hop and body frequencies, damping ratios and parameter ratios, averaged
    per bucket in SQL (buckets by data time; weeks start on Monday 00:00 UTC)."""
    return service.trend(session, vehicle_id, position, resolution, since, until)


@router.get("/vehicles/{vehicle_id}/coverage", response_model=Coverage,
            summary="Data coverage per day", responses=READ_ERRORS)
def get_coverage(vehicle_id: str, _: Reader, session: ReadSession,
                 since: dt.datetime | None = None,
                 until: dt.datetime | None = None) -> Coverage:
    """Batches received per UTC day of data (default: the last 30 days), with sequence gaps and
    late batches."""
    return service.coverage(session, vehicle_id, since, until)


@router.get("/vehicles/{vehicle_id}/windows/{position}/{started_at}/spectrum",
            response_model=WindowSpectrum, summary="A window's spectra against its fit",
            responses=READ_ERRORS)
def get_window_spectrum(vehicle_id: str, position: Position, started_at: dt.datetime,
                        _: Reader, session: ReadSession) -> WindowSpectrum:
    """The power spectral densities of the corner's strut-top acceleration and tyre pressure
    in the window starting at `started_at` (data time): Welch's estimate from the stored
    samples against the identification's model S(f; theta) at the window's fit and at the
    baseline's ratios. 404 once retention has deleted the window's samples."""
    return service.window_spectrum(session, vehicle_id, position, started_at)
