"""Pydantic types shared by the API's request and response models."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Literal

from pydantic import AfterValidator, AwareDatetime, BaseModel, ConfigDict, Field, StringConstraints

Sensor = Literal["accelerometer", "tyre_pressure", "speed"]
Position = Literal["front_left", "front_right", "rear_left", "rear_right"]
#: An identifier chosen by an operator or gateway: 1-64 characters, no control characters
#: (C0, DEL, C1; NUL included), so that SQLite and PostgreSQL (which cannot store NUL) answer
#: the same 422 naming the field.
Identifier = Annotated[str, StringConstraints(strict=True, min_length=1, max_length=64,
                                              pattern=r"^[^\x00-\x1f\x7f-\x9f]+$")]
#: A vehicle id, also used in URLs.
VehicleId = Annotated[str, StringConstraints(strict=True, min_length=1, max_length=64,
                                             pattern=r"^[A-Za-z0-9][A-Za-z0-9._-]*$")]


def in_utc(value: dt.datetime) -> dt.datetime:
    """The time in UTC; one that UTC cannot hold (year 1 east of Greenwich, 9999 west) is
    refused here rather than by the database driver."""
    try:
        return value.astimezone(dt.UTC)
    except OverflowError:
        raise ValueError("out of the range of UTC date-times (years 1-9999)") from None


#: A date-time with a time zone, in UTC.
UtcDatetime = Annotated[AwareDatetime, AfterValidator(in_utc)]


class StrictModel(BaseModel):
    """A request model: unknown fields are an error."""

    model_config = ConfigDict(extra="forbid")


class ErrorDetail(BaseModel):
    code: str = Field(description="Stable machine-readable code, e.g. `invalid`, `conflict`.")
    message: str
    field: str | None = Field(None, description="JSON path of the offending input, e.g. "
                                                "`channels[1].samples[407]`.")


class ErrorBody(BaseModel):
    """Every error answer of the service."""

    error: ErrorDetail
