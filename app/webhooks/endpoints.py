"""Webhooks (admin) under /api/v1/webhooks and vehicles' silences under /api/v1/vehicles."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response

from app.api.body import json_body, request_body
from app.api.deps import Admin, IntegerId, ReadSession, SettingsDep, WriteSession, admin
from app.api.errors import error_responses
from app.dashboard.service import actor_name
from app.webhooks import service
from app.webhooks.schemas import (
    DeliveryPage,
    DeliveryStatus,
    SilenceIn,
    SilenceOut,
    WebhookCreated,
    WebhookIn,
    WebhookList,
)

router = APIRouter(prefix="/api/v1", tags=["webhooks"])
#: The largest outbox id (a BIGINT).
OUTBOX_ID_MAX = 2**63 - 1
#: A webhook or a silence is a URL, a secret, a note: well under 8 KiB even all escaped.
WEBHOOK_MAX_BODY_BYTES = 16 * 1024
BODY_ERRORS = error_responses(401, 403, 404, 408, 413, 415, 422, 503)
READ_ERRORS = error_responses(401, 403, 404, 422, 503)


@router.post("/webhooks", status_code=201, response_model=WebhookCreated,
             summary="Register a webhook", responses=BODY_ERRORS,
             openapi_extra=request_body(WebhookIn, WEBHOOK_MAX_BODY_BYTES))
def create_webhook(hook: Annotated[WebhookIn, json_body(WebhookIn, WEBHOOK_MAX_BODY_BYTES, admin)],
                   caller: Admin, settings: SettingsDep, session: WriteSession) -> WebhookCreated:
    """Fault changes of the chosen events are POSTed to `url`, signed with `secret`
    (`X-Ridewatch-Signature: sha256=<hex HMAC-SHA256 of the body>`), at least once, in order
    per vehicle, retried with exponential backoff for up to a day."""
    return service.create(session, hook, settings, actor_name(session, caller))


@router.get("/webhooks", response_model=WebhookList, summary="Registered webhooks",
            responses=error_responses(401, 403, 503))
def list_webhooks(_: Admin, session: ReadSession) -> WebhookList:
    """Every webhook: URL, events, who created it and when; never the secret."""
    return service.list_webhooks(session)


@router.delete("/webhooks/{webhook_id}", status_code=204, summary="Delete a webhook",
               responses=READ_ERRORS)
def delete_webhook(webhook_id: IntegerId, _: Admin, session: WriteSession) -> Response:
    """No more deliveries; its pending ones are dropped with it."""
    service.delete(session, webhook_id)
    return Response(status_code=204)


@router.get("/webhooks/{webhook_id}/deliveries", response_model=DeliveryPage,
            summary="A webhook's deliveries", responses=READ_ERRORS)
def list_deliveries(webhook_id: IntegerId, _: Admin, session: ReadSession,
                    status: DeliveryStatus | None = None,
                    limit: Annotated[int, Query(ge=1, le=500)] = 50,
                    before: Annotated[int | None, Query(ge=1, le=OUTBOX_ID_MAX)] = None
                    ) -> DeliveryPage:
    """Newest first: event, fault, status, attempts, the last answer's status and error."""
    return service.deliveries(session, webhook_id, status, limit, before)


@router.put("/vehicles/{vehicle_id}/silence", response_model=SilenceOut,
            summary="Silence a vehicle's notifications", responses=BODY_ERRORS,
            openapi_extra=request_body(SilenceIn, WEBHOOK_MAX_BODY_BYTES))
def set_silence(vehicle_id: str,
                body: Annotated[SilenceIn, json_body(SilenceIn, WEBHOOK_MAX_BODY_BYTES, admin)],
                caller: Admin, session: WriteSession) -> SilenceOut:
    """Until `until` (a maintenance window) faults are still recorded, their notifications
    held; then they are sent, except those of faults resolved meanwhile (dropped; a fault the
    receiver already knew of still gets its `fault.resolved`)."""
    return service.silence(session, vehicle_id, body, actor_name(session, caller))


@router.get("/vehicles/{vehicle_id}/silence", response_model=SilenceOut,
            summary="A vehicle's silence", responses=READ_ERRORS)
def get_silence(vehicle_id: str, _: Admin, session: ReadSession) -> SilenceOut:
    """The vehicle's silence (404 if none was set) and the deliveries it holds."""
    return service.silence_out(session, vehicle_id)


@router.delete("/vehicles/{vehicle_id}/silence", status_code=204,
               summary="Lift a vehicle's silence", responses=READ_ERRORS)
def end_silence(vehicle_id: str, _: Admin, session: WriteSession) -> Response:
    """The held notifications go out now."""
    service.end_silence(session, vehicle_id)
    return Response(status_code=204)
