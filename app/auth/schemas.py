"""Request and response models of the credentials API."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Literal

from pydantic import BaseModel, Field, StringConstraints

from app.schemas import StrictModel

#: Who or what a credential is for: printable, at most the column's 200 characters.
Label = Annotated[str, StringConstraints(strict=True, min_length=1, max_length=200,
                                         pattern=r"^[^\x00-\x1f\x7f-\x9f]+$")]


class ApiKeyIn(StrictModel):
    role: Literal["reader", "admin"]
    label: Label | None = None


class CredentialOut(BaseModel):
    """A stored credential as listed: never its token or hash."""

    credential_id: int
    role: Literal["device", "reader", "admin"]
    vehicle_id: str | None = Field(description="The vehicle a device token uploads for.")
    label: str | None
    created_at: dt.datetime


class CredentialIssued(CredentialOut):
    token: str = Field(description="The secret; shown only this once, stored as a hash.")


class CredentialList(BaseModel):
    items: list[CredentialOut]
