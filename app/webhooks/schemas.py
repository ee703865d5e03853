"""Request and response models of the webhook and silence API."""

from __future__ import annotations

import datetime as dt
import typing
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, Field, StringConstraints

from app.schemas import StrictModel

Event = Literal["fault.opened", "fault.updated", "fault.acknowledged", "fault.resolved"]
EVENTS: tuple[Event, ...] = typing.get_args(Event)
DeliveryStatus = Literal["pending", "delivered", "failed", "dropped"]
#: A note of an operator's (a silence's reason).
Note = Annotated[str, StringConstraints(strict=True, max_length=2000)]


def _distinct(events: list[str]) -> list[str]:
    if len(set(events)) != len(events):
        raise ValueError("each event at most once")
    return events


class WebhookIn(StrictModel):
    url: str = Field(min_length=1, max_length=2048, description=(
        "http or https URL the deliveries are POSTed to. Its host must resolve to public "
        "addresses only (unless RIDEWATCH_WEBHOOK_ALLOW_PRIVATE); redirects are not followed."))
    events: Annotated[list[Event], AfterValidator(_distinct)] = Field(
        min_length=1, max_length=len(EVENTS), description="The fault changes to notify.")
    secret: str = Field(min_length=16, max_length=256, description=(
        "Key of the X-Ridewatch-Signature HMAC-SHA256; never shown again."))


class WebhookCreated(BaseModel):
    webhook_id: int


class WebhookOut(BaseModel):
    webhook_id: int
    url: str
    events: list[Event]
    created_by: str | None
    created_at: dt.datetime


class WebhookList(BaseModel):
    items: list[WebhookOut]


class DeliveryOut(BaseModel):
    delivery_id: str
    event: Event
    vehicle_id: str
    fault_id: str
    status: DeliveryStatus = Field(description=(
        "pending (waiting, being retried or held by a silence), delivered (a 2xx answer), "
        "failed (given up after RIDEWATCH_WEBHOOK_RETRY_FOR_S), dropped (held by a silence "
        "for a fault resolved before it ended)."))
    held: bool = Field(description="Written while the vehicle was silenced.")
    attempts: int
    created_at: dt.datetime
    next_attempt_at: dt.datetime | None = Field(description="Null once finished.")
    last_attempt_at: dt.datetime | None
    last_status_code: int | None = Field(description="HTTP status of the last answer.")
    last_error: str | None = Field(description="Why the last attempt failed.")
    finished_at: dt.datetime | None


class DeliveryPage(BaseModel):
    items: list[DeliveryOut] = Field(description="Newest first.")
    next_before: int | None = Field(description="Pass as `before` for the next page; null at "
                                                "the end.")


class SilenceIn(StrictModel):
    until: dt.datetime = Field(description="End of the silence (with a time zone), in the "
                                           "future and at most 90 days ahead.")
    note: Note | None = None


class SilenceOut(BaseModel):
    vehicle_id: str
    until: dt.datetime
    active: bool = Field(description="Whether notifications are held now.")
    note: str | None
    set_by: str | None
    set_at: dt.datetime
    held_deliveries: int = Field(description="Deliveries waiting for the silence to end.")
