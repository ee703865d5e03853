"""SQL of the webhooks: the webhooks, the outbox of deliveries and its claims, the silences.

* :func:`add_deliveries` (in the transaction of a fault change): one executemany. On
  PostgreSQL it first takes the vehicle's row lock (``FOR NO KEY UPDATE``, which uploads'
  foreign-key checks do not wait for), so that two transactions changing one vehicle's faults
  take their outbox ids in the order they commit: the deliverer never sees a later id of a
  vehicle before an earlier one.
* :func:`claim_next` (deliverer): in one UPDATE, the due pending delivery with no earlier
  pending one of the same webhook and vehicle (in order per vehicle), of a vehicle not
  silenced now, unclaimed or whose lease ran out; it gets a lease.
* :func:`finish` / :func:`retry_later` (deliverer): only while the deliverer still holds the
  lease (a lease taken over leaves the row to its new holder).
"""

from __future__ import annotations

import datetime as dt
import uuid
from collections.abc import Sequence

from sqlalchemy import delete, exists, func, or_, select, update
from sqlalchemy.orm import Session, aliased

from app.core.db import dialect_insert
from app.models import Fault, Vehicle, VehicleSilence, Webhook, WebhookDelivery


def add_webhook(session: Session, url: str, events: Sequence[str], secret: str,
                created_by: str | None) -> Webhook:
    hook = Webhook(url=url, events=list(events), secret=secret, created_by=created_by)
    session.add(hook)
    session.flush()
    return hook


def webhooks(session: Session) -> list[Webhook]:
    return list(session.scalars(select(Webhook).order_by(Webhook.id)))


def get_webhook(session: Session, webhook_id: int) -> Webhook | None:
    return session.get(Webhook, webhook_id)


def delete_webhook(session: Session, webhook_id: int) -> bool:
    """Delete the webhook and its deliveries, pending ones included."""
    session.execute(delete(WebhookDelivery).where(WebhookDelivery.webhook_id == webhook_id))
    return session.execute(delete(Webhook).where(Webhook.id == webhook_id)).rowcount == 1


def lock_vehicle(session: Session, vehicle_id: str) -> None:
    """Hold the vehicle's row until commit (PostgreSQL; SQLite writers are serial anyway)."""
    session.execute(select(Vehicle.vehicle_id).where(Vehicle.vehicle_id == vehicle_id)
                    .with_for_update(key_share=True))


def add_deliveries(session: Session, vehicle_id: str, rows: list[dict]) -> None:
    if rows:
        lock_vehicle(session, vehicle_id)
        session.execute(WebhookDelivery.__table__.insert(), rows)


def deliveries(session: Session, webhook_id: int, status: str | None, limit: int,
               before: int | None) -> list[WebhookDelivery]:
    """Newest first (by outbox id); ``before``: only ids below it."""
    where = [WebhookDelivery.webhook_id == webhook_id]
    if status is not None:
        where.append(WebhookDelivery.status == status)
    if before is not None:
        where.append(WebhookDelivery.id < before)
    return list(session.scalars(select(WebhookDelivery).where(*where)
                                .order_by(WebhookDelivery.id.desc()).limit(limit)))


def claim_next(session: Session, deliverer: str, now: dt.datetime,
               lease_s: float) -> WebhookDelivery | None:
    """Lease the next due delivery (module docstring); None when nothing is due."""
    candidate, earlier = aliased(WebhookDelivery), aliased(WebhookDelivery)
    d = WebhookDelivery
    free = or_(d.lease_until.is_(None), d.lease_until < now)
    candidate_free = or_(candidate.lease_until.is_(None), candidate.lease_until < now)
    blocked = exists().where(earlier.webhook_id == candidate.webhook_id,
                             earlier.vehicle_id == candidate.vehicle_id,
                             earlier.status == "pending", earlier.id < candidate.id)
    silenced = exists().where(VehicleSilence.vehicle_id == candidate.vehicle_id,
                              VehicleSilence.until > now)
    chosen = (select(candidate.id)
              .where(candidate.status == "pending", candidate.next_attempt_at <= now,
                     candidate_free, ~blocked, ~silenced)
              .order_by(candidate.next_attempt_at, candidate.id).limit(1).scalar_subquery())
    claimed = session.execute(
        update(d).where(d.id == chosen, d.status == "pending", free)
        .values(claimed_by=deliverer, lease_until=now + dt.timedelta(seconds=lease_s))
        .returning(d.id)).scalar_one_or_none()
    return None if claimed is None else session.get(WebhookDelivery, claimed)


def announced_before(session: Session, delivery: WebhookDelivery) -> bool:
    """Whether the delivery's webhook was told of its fault outside a silence (a row not held)."""
    return session.execute(select(exists().where(
        WebhookDelivery.webhook_id == delivery.webhook_id,
        WebhookDelivery.fault_id == delivery.fault_id,
        WebhookDelivery.held.is_(False)))).scalar_one()


def fault_status(session: Session, fault_id: uuid.UUID) -> str | None:
    return session.execute(select(Fault.status).where(Fault.fault_id == fault_id)
                           ).scalar_one_or_none()


def _held_by(delivery_id: int, deliverer: str):
    return (WebhookDelivery.id == delivery_id, WebhookDelivery.claimed_by == deliverer,
            WebhookDelivery.status == "pending")


def finish(session: Session, delivery_id: int, deliverer: str, status: str, now: dt.datetime,
           values: dict) -> bool:
    """End a delivery (delivered, failed or dropped) if ``deliverer`` still holds it."""
    return session.execute(
        update(WebhookDelivery).where(*_held_by(delivery_id, deliverer))
        .values(status=status, finished_at=now, claimed_by=None, lease_until=None,
                **values)).rowcount == 1


def retry_later(session: Session, delivery_id: int, deliverer: str, at: dt.datetime,
                values: dict) -> bool:
    """Release a failed attempt to be tried again at ``at``, if ``deliverer`` still holds it."""
    return session.execute(
        update(WebhookDelivery).where(*_held_by(delivery_id, deliverer))
        .values(next_attempt_at=at, claimed_by=None, lease_until=None, **values)).rowcount == 1


def get_silence(session: Session, vehicle_id: str) -> VehicleSilence | None:
    return session.get(VehicleSilence, vehicle_id)


def silenced(session: Session, vehicle_id: str, now: dt.datetime) -> bool:
    return session.execute(select(exists().where(VehicleSilence.vehicle_id == vehicle_id,
                                                 VehicleSilence.until > now))).scalar_one()


def set_silence(session: Session, values: dict) -> None:
    """Insert or replace the vehicle's silence (the database decides which)."""
    stmt = dialect_insert(session, VehicleSilence).values(**values)
    session.execute(stmt.on_conflict_do_update(
        index_elements=[VehicleSilence.__table__.c.vehicle_id],
        set_={k: stmt.excluded[k] for k in values if k != "vehicle_id"}))


def delete_silence(session: Session, vehicle_id: str) -> bool:
    return session.execute(delete(VehicleSilence).where(
        VehicleSilence.vehicle_id == vehicle_id)).rowcount == 1


def held_count(session: Session, vehicle_id: str) -> int:
    return session.execute(select(func.count()).select_from(WebhookDelivery).where(
        WebhookDelivery.vehicle_id == vehicle_id, WebhookDelivery.status == "pending",
        WebhookDelivery.held.is_(True))).scalar_one()


def status_counts(session: Session) -> dict[str, int]:
    """Deliveries per status, the whole outbox (metrics)."""
    return dict(session.execute(select(WebhookDelivery.status, func.count())
                                .group_by(WebhookDelivery.status)).all())
