"""SQL of the analysis work queue.

* :func:`enqueue` (ingestion, same transaction as the batches): upsert the
  vehicle's row, widening [pending_from, pending_until), adding the batches to
  ``pending_batches`` and bumping ``version``.
  On PostgreSQL the upsert also takes the row lock that orders concurrent
  batches of one vehicle.
* :func:`claim_next` (worker): take the oldest unclaimed row, or one whose
  claim is older than ``stale_after_s`` (its worker died), in one UPDATE.
* :func:`complete` (worker): delete the row if no batch arrived since the
  claim (same ``version``); otherwise release it, so the new data is claimed
  again.
"""

from __future__ import annotations

import datetime as dt
import functools
import os
import socket
import uuid
from collections.abc import Sequence
from dataclasses import dataclass

from sqlalchemy import bindparam, case, delete, or_, select, update
from sqlalchemy.orm import Session

from app.core.db import dialect_insert
from app.models import AnalysisWork, utcnow


def runner_id() -> str:
    """host:pid:random, unique per holder of a claim or lease (a worker, a job's runner)."""
    return f"{socket.gethostname()}:{os.getpid()}:{uuid.uuid4().hex[:8]}"


@dataclass(frozen=True)
class WorkClaim:
    """A worker's hold on one vehicle's pending data, data times [pending_from, pending_until)."""

    vehicle_id: str
    pending_from: dt.datetime
    pending_until: dt.datetime
    pending_batches: int
    version: int
    worker_id: str


@functools.cache
def _enqueue_statement(dialect: str):
    """The upsert of :func:`enqueue`, built once per dialect (building costs more than running)."""
    table = AnalysisWork.__table__
    stmt = dialect_insert(dialect, table).values(
        vehicle_id=bindparam("vehicle_id"), pending_from=bindparam("data_from"),
        pending_until=bindparam("data_until"), pending_batches=bindparam("batches"), version=1,
        enqueued_at=bindparam("now"))
    new = stmt.excluded
    return stmt.on_conflict_do_update(
        index_elements=[table.c.vehicle_id],
        set_={
            "pending_from": case((new.pending_from < table.c.pending_from, new.pending_from),
                                 else_=table.c.pending_from),
            "pending_until": case((new.pending_until > table.c.pending_until, new.pending_until),
                                  else_=table.c.pending_until),
            "pending_batches": table.c.pending_batches + new.pending_batches,
            "version": table.c.version + 1,
            "enqueued_at": new.enqueued_at,
        })


@dataclass(frozen=True)
class NewData:
    """``batches`` new batches of a vehicle's data over [data_from, data_until)."""

    vehicle_id: str
    data_from: dt.datetime
    data_until: dt.datetime
    batches: int = 1


def enqueue(session: Session, vehicle_id: str, data_from: dt.datetime,
            data_until: dt.datetime, batches: int = 1) -> None:
    """Mark a vehicle as having ``batches`` new batches of data over [data_from, data_until)."""
    enqueue_all(session, [NewData(vehicle_id, data_from, data_until, batches)])


def enqueue_all(session: Session, new_data: Sequence[NewData]) -> None:
    """:func:`enqueue` for several vehicles (distinct), in the order given: one executemany."""
    if not new_data:
        return
    now = utcnow()
    session.execute(_enqueue_statement(session.get_bind().dialect.name), [
        {"vehicle_id": d.vehicle_id, "data_from": d.data_from, "data_until": d.data_until,
         "batches": d.batches, "now": now} for d in new_data])


def claim_next(session: Session, worker_id: str, stale_after_s: float = 600.0) -> WorkClaim | None:
    """Claim the vehicle waiting longest (unclaimed, or claimed longer ago than the stale limit)."""
    now = utcnow()
    claimable = or_(AnalysisWork.claimed_at.is_(None),
                    AnalysisWork.claimed_at < now - dt.timedelta(seconds=stale_after_s))
    candidate = (select(AnalysisWork.vehicle_id).where(claimable)
                 .order_by(AnalysisWork.enqueued_at).limit(1).scalar_subquery())
    row = session.execute(
        update(AnalysisWork)
        .where(AnalysisWork.vehicle_id == candidate, claimable)
        .values(claimed_by=worker_id, claimed_at=now)
        .returning(AnalysisWork.vehicle_id, AnalysisWork.pending_from,
                   AnalysisWork.pending_until, AnalysisWork.pending_batches,
                   AnalysisWork.version)).first()
    return None if row is None else WorkClaim(*row, worker_id=worker_id)


def complete(session: Session, claim: WorkClaim) -> bool:
    """Finish a claim: True if the vehicle has nothing pending left, False if released for more."""
    mine = (AnalysisWork.vehicle_id == claim.vehicle_id,
            AnalysisWork.claimed_by == claim.worker_id)
    deleted = session.execute(delete(AnalysisWork).where(
        *mine, AnalysisWork.version == claim.version).returning(AnalysisWork.vehicle_id)).first()
    if deleted is None:
        session.execute(update(AnalysisWork).where(*mine)
                        .values(claimed_by=None, claimed_at=None))
    return deleted is not None
