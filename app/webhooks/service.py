"""Rules of the webhooks: registration, the outbox rows a fault change writes, silences.

:func:`notify` is called by every place that changes a fault (the analysis worker's step, a
baseline reset, an operator's acknowledge or resolve, a maintenance event), inside that
change's transaction: the notification is committed with the change or not at all, and the
deliverer (:mod:`app.webhooks.deliverer`) sends it at least once afterwards.

**Silences.** While a vehicle is silenced its fault changes still write their rows, marked
``held``; the deliverer leaves them until the silence ends (or is lifted) and then sends them
in order, except for a fault that was resolved by then: its held notifications are
**dropped**, and if the receiver had heard of the fault before the silence (a row not held),
its ``fault.resolved`` alone is still sent. A silence is a maintenance window: a tyre let
down and pumped up again in the workshop is no news afterwards, but a fault the receiver was
told of must not stay open on its side for ever.
"""

from __future__ import annotations

import datetime as dt
import uuid
from collections.abc import Sequence

from sqlalchemy.orm import Session

from app.analysis.schemas import FaultOut
from app.core.config import Settings
from app.core.errors import InvalidInput, NotFound
from app.models import utcnow
from app.vehicles.repository import get_vehicle
from app.webhooks import repository, targets
from app.webhooks.schemas import (
    DeliveryOut,
    DeliveryPage,
    SilenceIn,
    SilenceOut,
    WebhookCreated,
    WebhookIn,
    WebhookList,
    WebhookOut,
)

#: Longest silence accepted: a maintenance window, not a way to switch notifications off.
MAX_SILENCE = dt.timedelta(days=90)


def create(session: Session, hook: WebhookIn, settings: Settings,
           created_by: str | None) -> WebhookCreated:
    """Register a webhook; its URL must be deliverable now (:func:`targets.resolve`)."""
    try:
        targets.resolve(hook.url, settings.webhook_allow_private)
    except targets.TargetRefused as exc:
        raise InvalidInput(f"url: {exc}", field="url") from None
    row = repository.add_webhook(session, hook.url, hook.events, hook.secret, created_by)
    return WebhookCreated(webhook_id=row.id)


def _out(hook) -> WebhookOut:
    return WebhookOut(webhook_id=hook.id, url=hook.url, events=hook.events,
                      created_by=hook.created_by, created_at=hook.created_at)


def list_webhooks(session: Session) -> WebhookList:
    return WebhookList(items=[_out(h) for h in repository.webhooks(session)])


def delete(session: Session, webhook_id: int) -> None:
    """Delete a webhook; its deliveries, pending ones too, go with it."""
    if not repository.delete_webhook(session, webhook_id):
        raise NotFound(f"no webhook {webhook_id}", field="webhook_id")


def deliveries(session: Session, webhook_id: int, status: str | None, limit: int,
               before: int | None) -> DeliveryPage:
    if repository.get_webhook(session, webhook_id) is None:
        raise NotFound(f"no webhook {webhook_id}", field="webhook_id")
    rows = repository.deliveries(session, webhook_id, status, limit + 1, before)
    page = rows[:limit]
    return DeliveryPage(
        items=[DeliveryOut(
            delivery_id=str(d.delivery_id), event=d.event, vehicle_id=d.vehicle_id,
            fault_id=str(d.fault_id), status=d.status, held=d.held, attempts=d.attempts,
            created_at=d.created_at,
            next_attempt_at=d.next_attempt_at if d.status == "pending" else None,
            last_attempt_at=d.last_attempt_at, last_status_code=d.last_status_code,
            last_error=d.last_error, finished_at=d.finished_at) for d in page],
        next_before=page[-1].id if len(rows) > limit else None)


def notify(session: Session, vehicle_id: str, changes: Sequence[tuple[str, FaultOut]]) -> int:
    """Write the outbox rows of a vehicle's fault changes, (event, fault as the API shows it)
    in the order they happened, for every webhook subscribed to the event; the number written.
    Call it in the change's own transaction."""
    hooks = repository.webhooks(session)
    if not hooks or not changes:
        return 0
    now = utcnow()
    held = repository.silenced(session, vehicle_id, now)
    rows = []
    for event, fault in changes:
        fault_json = fault.model_dump(mode="json")
        for hook in hooks:
            if event not in hook.events:
                continue
            delivery_id = uuid.uuid4()
            rows.append({"delivery_id": delivery_id, "webhook_id": hook.id,
                         "vehicle_id": vehicle_id, "fault_id": uuid.UUID(fault.fault_id),
                         "event": event, "held": held, "status": "pending", "attempts": 0,
                         "next_attempt_at": now, "created_at": now,
                         "payload": {"event": event, "delivery_id": str(delivery_id),
                                     "vehicle_id": vehicle_id, "fault": fault_json}})
    repository.add_deliveries(session, vehicle_id, rows)
    return len(rows)


# --- silences --------------------------------------------------------------------------------

def _require_vehicle(session: Session, vehicle_id: str) -> None:
    if get_vehicle(session, vehicle_id) is None:
        raise NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")


def silence_out(session: Session, vehicle_id: str) -> SilenceOut:
    _require_vehicle(session, vehicle_id)
    row = repository.get_silence(session, vehicle_id)
    if row is None:
        raise NotFound(f"vehicle {vehicle_id!r} is not silenced", field="vehicle_id")
    return SilenceOut(vehicle_id=vehicle_id, until=row.until, active=row.until > utcnow(),
                      note=row.note, set_by=row.set_by, set_at=row.set_at,
                      held_deliveries=repository.held_count(session, vehicle_id))


def silence(session: Session, vehicle_id: str, body: SilenceIn, set_by: str | None
            ) -> SilenceOut:
    """Hold the vehicle's notifications until ``body.until`` (replacing a silence it has)."""
    _require_vehicle(session, vehicle_id)
    now = utcnow()
    if body.until.tzinfo is None:
        raise InvalidInput("until needs a time zone (e.g. 2026-12-18T17:00:00Z)", field="until")
    if not now < body.until <= now + MAX_SILENCE:
        raise InvalidInput(f"until must lie in the future and at most {MAX_SILENCE.days} days "
                           "ahead", field="until")
    repository.set_silence(session, {"vehicle_id": vehicle_id, "until": body.until,
                                     "note": body.note, "set_by": set_by, "set_at": now})
    return silence_out(session, vehicle_id)


def end_silence(session: Session, vehicle_id: str) -> None:
    """Lift the vehicle's silence now: its held notifications go out."""
    _require_vehicle(session, vehicle_id)
    if not repository.delete_silence(session, vehicle_id):
        raise NotFound(f"vehicle {vehicle_id!r} is not silenced", field="vehicle_id")
