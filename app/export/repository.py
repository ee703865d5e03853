"""SQL of the export: pages of a vehicle's chunks, windows and faults in data-time order.

Every page is a keyset query in a read transaction of its own, so an export of any length holds
one page at a time and no transaction stays open while the client reads.
"""

from __future__ import annotations

import datetime as dt
import uuid

from sqlalchemy import Row, and_, or_, select
from sqlalchemy.orm import Session

from app.ingest.repository import MAX_CHUNK_S
from app.models import AnalysisWindow, Batch, Chunk, Fault


def batch_page(session: Session, vehicle_id: str, since: dt.datetime, until: dt.datetime,
               after: tuple[dt.datetime, uuid.UUID] | None, limit: int) -> list[Row]:
    """(batch_id, started_at, n_samples) of the batches whose data may fall in [since, until),
    ordered by (started_at, batch_id), after the key ``after``; served by the batches'
    (vehicle_id, started_at) index over a window widened by the longest chunk."""
    where = [Batch.vehicle_id == vehicle_id, Batch.started_at < until, Batch.ended_at > since,
             Batch.started_at >= since - dt.timedelta(seconds=MAX_CHUNK_S)]
    if after is not None:
        at, batch_id = after
        where.append(or_(Batch.started_at > at,
                         and_(Batch.started_at == at, Batch.batch_id > batch_id)))
    return list(session.execute(
        select(Batch.batch_id, Batch.started_at, Batch.n_samples).where(*where)
        .order_by(Batch.started_at, Batch.batch_id).limit(limit)))


def batch_chunks(session: Session, batch_ids: list[uuid.UUID]) -> list[Chunk]:
    """The chunks of ``batch_ids``, in the order of the ids given, then by node."""
    rank = {b: k for k, b in enumerate(batch_ids)}
    chunks = session.scalars(select(Chunk).where(Chunk.batch_id.in_(batch_ids)))
    return sorted(chunks, key=lambda c: (rank[c.batch_id], c.node_id))


def window_page(session: Session, vehicle_id: str, detector_version: str, since: dt.datetime,
                until: dt.datetime, after: tuple[dt.datetime, str] | None,
                limit: int) -> list[AnalysisWindow]:
    """Windows of the version starting in [since, until), by (started_at, position)."""
    w = AnalysisWindow
    where = [w.vehicle_id == vehicle_id, w.detector_version == detector_version,
             w.started_at >= since, w.started_at < until]
    if after is not None:
        at, position = after
        where.append(or_(w.started_at > at, and_(w.started_at == at, w.position > position)))
    return list(session.scalars(select(w).where(*where).order_by(w.started_at, w.position)
                                .limit(limit)))


def fault_page(session: Session, vehicle_id: str, detector_version: str, since: dt.datetime,
               until: dt.datetime, after: tuple[dt.datetime, uuid.UUID] | None,
               limit: int) -> list[Fault]:
    """Faults of the version detected in [since, until), by (detected_at, fault_id)."""
    where = [Fault.vehicle_id == vehicle_id, Fault.detector_version == detector_version,
             Fault.detected_at >= since, Fault.detected_at < until]
    if after is not None:
        at, fault_id = after
        where.append(or_(Fault.detected_at > at,
                         and_(Fault.detected_at == at, Fault.fault_id > fault_id)))
    return list(session.scalars(select(Fault).where(*where)
                                .order_by(Fault.detected_at, Fault.fault_id).limit(limit)))
