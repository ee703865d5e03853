"""Export (reader): a vehicle's samples, windows and faults over a data-time range, streamed."""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from fastapi import APIRouter, Query
from fastapi.responses import StreamingResponse

from app.api.deps import DatabaseDep, Reader, SettingsDep
from app.api.errors import error_responses
from app.export import service
from app.export.service import MEDIA_TYPES, Export, Format

router = APIRouter(prefix="/api/v1/vehicles", tags=["export"])
From = Annotated[dt.datetime, Query(alias="from", description=(
    "Data time, inclusive, with a time zone (2026-12-12T10:00:00Z)."))]
To = Annotated[dt.datetime, Query(description="Data time, exclusive.")]
FormatQuery = Annotated[Format, Query(alias="format", description="csv or parquet.")]
RESPONSES = {200: {"description": "The file, streamed.", "content": {
    media: {"schema": {"type": "string", "format": "binary"}} for media in MEDIA_TYPES.values()
}}, **error_responses(401, 403, 404, 422, 503)}


def _stream(export: Export) -> StreamingResponse:
    return StreamingResponse(export.content, media_type=export.media_type, headers={
        "Content-Disposition": f'attachment; filename="{export.filename}"'})


@router.get("/{vehicle_id}/samples", summary="Export stored samples", responses=RESPONSES,
            response_class=StreamingResponse)
def export_samples(vehicle_id: str, _: Reader, database: DatabaseDep, settings: SettingsDep,
                   since: From, to: To, fmt: FormatQuery = "csv") -> StreamingResponse:
    """Every stored sample with a data time in [from, to), one row each: `timestamp` (ISO 8601
    UTC, microseconds), `node_id`, `sensor`, `position`, `unit`, `value` (SI: m/s2, kPa,
    km/h), batch by batch in data-time order. At most `RIDEWATCH_EXPORT_MAX_SPAN_H` (24 h)
    per request; the server holds one page of rows at a time, whatever the range."""
    return _stream(service.samples(database, vehicle_id, since, to, fmt,
                                   dt.timedelta(hours=settings.export_max_span_h)))


@router.get("/{vehicle_id}/windows", summary="Export analysis windows", responses=RESPONSES,
            response_class=StreamingResponse)
def export_windows(vehicle_id: str, _: Reader, database: DatabaseDep, since: From, to: To,
                   fmt: FormatQuery = "csv") -> StreamingResponse:
    """The vehicle's analysis windows starting in [from, to) (its active detector version):
    data times, usable or why not, the identified ratios, peaks and their stds."""
    return _stream(service.table(database, vehicle_id, "windows", since, to, fmt))


@router.get("/{vehicle_id}/faults/export", summary="Export faults", responses=RESPONSES,
            response_class=StreamingResponse)
def export_faults(vehicle_id: str, _: Reader, database: DatabaseDep, since: From, to: To,
                  fmt: FormatQuery = "csv") -> StreamingResponse:
    """The vehicle's faults detected in [from, to): kind, corner, status, severity (`warning` or
    `critical`), data times, size in the contract's quantity with its std, acknowledgement."""
    return _stream(service.table(database, vehicle_id, "faults", since, to, fmt))
