"""SQL of batches, chunks and the sequence record; the time-range read of a channel.

Chunks hold little-endian float32 samples; :func:`read_channel` turns them
back into numpy arrays for the analysis and re-analysis jobs.
"""

from __future__ import annotations

import datetime as dt
import math
import uuid
from dataclasses import dataclass

import numpy as np
from sqlalchemy import Row, func, insert, select, update
from sqlalchemy.orm import Session

from app.core.db import dialect_insert
from app.ingest.schemas import DURATION_RANGE_S, RATE_RANGE_HZ
from app.models import Batch, Chunk, Node

SAMPLE_DTYPE = np.dtype("<f4")
#: Longest a chunk can last, s: the longest batch plus one period of the slowest channel.
MAX_CHUNK_S = DURATION_RANGE_S[1] + 1.0 / min(lo for lo, _ in RATE_RANGE_HZ.values())


def nodes_by_id(session: Session, vehicle_id: str) -> dict[str, Row]:
    """The vehicle's nodes by id (rows with node_id, sensor, position, sensitivity)."""
    nodes = Node.__table__.c
    rows = session.execute(select(nodes.node_id, nodes.sensor, nodes.position,
                                  nodes.sensitivity).where(nodes.vehicle_id == vehicle_id))
    return {row.node_id: row for row in rows}


def insert_batch(session: Session, row: dict) -> bool:
    """Insert a batch unless its ``batch_id`` exists (the database decides); True if inserted."""
    table = Batch.__table__
    stmt = (dialect_insert(session, Batch).values(**row)
            .on_conflict_do_nothing(index_elements=[table.c.batch_id])
            .returning(table.c.batch_id))
    return session.execute(stmt).first() is not None


def batch_fingerprint(session: Session, batch_id: uuid.UUID) -> str | None:
    batches = Batch.__table__.c
    return session.execute(select(batches.fingerprint)
                           .where(batches.batch_id == batch_id)).scalar_one_or_none()


def highest_other_sequence(session: Session, vehicle_id: str, gateway_id: str,
                           batch_id: uuid.UUID) -> int | None:
    """The highest sequence stored for this gateway other than ``batch_id``'s (None if none)."""
    batches = Batch.__table__.c
    return session.execute(
        select(func.max(batches.sequence))
        .where(batches.vehicle_id == vehicle_id, batches.gateway_id == gateway_id,
               batches.batch_id != batch_id)).scalar_one()


def record_sequence(session: Session, batch_id: uuid.UUID, late: bool, gap_before: int) -> None:
    session.execute(update(Batch.__table__).where(Batch.batch_id == batch_id)
                    .values(late=late, gap_before=gap_before))


def insert_chunks(session: Session, rows: list[dict]) -> None:
    """All channels of a batch in one statement."""
    session.execute(insert(Chunk.__table__), rows)


def missing_sequences(session: Session, vehicle_id: str, gateway_id: str) -> list[tuple[int, int]]:
    """Runs of sequence numbers not stored, as inclusive (first, last) pairs, in order."""
    previous = func.lag(Batch.sequence).over(order_by=Batch.sequence)
    steps = (select(Batch.sequence.label("seq"), previous.label("prev"))
             .where(Batch.vehicle_id == vehicle_id, Batch.gateway_id == gateway_id).subquery())
    rows = session.execute(select(steps.c.prev, steps.c.seq)
                           .where(steps.c.seq - steps.c.prev > 1).order_by(steps.c.seq))
    return [(prev + 1, seq - 1) for prev, seq in rows]


@dataclass(frozen=True)
class ChannelSegment:
    """Contiguous samples of one chunk: sample k at ``started_at + k / sample_rate_hz``.

    ``samples``: (n,) float32 in ``unit`` (the stored unit of the sensor).
    """

    batch_id: uuid.UUID
    started_at: dt.datetime
    sample_rate_hz: float
    unit: str
    samples: np.ndarray

    @property
    def ended_at(self) -> dt.datetime:
        return self.started_at + dt.timedelta(seconds=self.samples.size / self.sample_rate_hz)


def read_channel(session: Session, vehicle_id: str, sensor: str, position: str | None,
                 start: dt.datetime, end: dt.datetime) -> list[ChannelSegment]:
    """A vehicle's channel over [start, end): the overlapping chunks, clipped, in time order.

    ``position`` is None for speed. Uses the (vehicle, sensor, position,
    started_at) index over a window widened by the longest chunk duration.
    """
    where_position = Chunk.position.is_(None) if position is None else Chunk.position == position
    rows = session.execute(
        select(Chunk.batch_id, Chunk.started_at, Chunk.sample_rate_hz, Chunk.unit, Chunk.samples)
        .where(Chunk.vehicle_id == vehicle_id, Chunk.sensor == sensor, where_position,
               Chunk.started_at >= start - dt.timedelta(seconds=MAX_CHUNK_S),
               Chunk.started_at < end, Chunk.ended_at > start)
        .order_by(Chunk.started_at))
    segments = []
    for batch_id, started_at, rate_hz, unit, blob in rows:
        samples = np.frombuffer(blob, dtype=SAMPLE_DTYPE)
        first = max(0, math.ceil((start - started_at).total_seconds() * rate_hz - 1e-9))
        stop = min(samples.size, math.ceil((end - started_at).total_seconds() * rate_hz - 1e-9))
        if stop > first:
            segments.append(ChannelSegment(
                batch_id, started_at + dt.timedelta(seconds=first / rate_hz), rate_hz, unit,
                samples[first:stop]))
    return segments
