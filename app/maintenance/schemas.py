"""Request and response models of the maintenance-event API."""

from __future__ import annotations

import datetime as dt
import typing
from typing import Literal

from pydantic import BaseModel, Field

from app.schemas import Position, StrictModel
from app.webhooks.schemas import Note

MaintenanceKind = Literal["tyre_inflated", "tyre_replaced", "tyres_rotated", "damper_replaced",
                          "spring_replaced", "other"]
MAINTENANCE_KINDS: tuple[MaintenanceKind, ...] = typing.get_args(MaintenanceKind)


class MaintenanceEventIn(StrictModel):
    kind: MaintenanceKind
    position: Position | None = Field(None, description=(
        "The corner worked on: required for a tyre, damper or spring; absent for "
        "tyres_rotated (every corner); optional for other."))
    at: dt.datetime | None = Field(None, description=(
        "When the work was done (with a time zone; default now), comparable with data times; "
        "not in the future."))
    note: Note | None = None


class MaintenanceEventOut(BaseModel):
    event_id: int
    vehicle_id: str
    kind: MaintenanceKind
    position: Position | None
    at: dt.datetime
    note: str | None
    resolved_faults: list[str] = Field(description=(
        "Faults this event resolved (`resolution: maintenance`)."))
    recorded_by: str | None
    recorded_at: dt.datetime


class MaintenanceEventList(BaseModel):
    items: list[MaintenanceEventOut] = Field(description="By `at`, oldest first.")
