"""SQL of batches, chunks and the sequence record; the time-range read of a channel.

Chunks hold little-endian float32 samples; :func:`read_channel` turns them
back into numpy arrays for the analysis and re-analysis jobs.
"""

from __future__ import annotations

import datetime as dt
import functools
import math
import uuid
from collections.abc import Collection, Sequence
from dataclasses import dataclass

import numpy as np
from sqlalchemy import Row, bindparam, delete, func, insert, literal, select, union_all, update
from sqlalchemy.orm import Session

from app.core.db import dialect_insert
from app.ingest.schemas import DURATION_RANGE_S, RATE_RANGE_HZ
from app.models import Batch, Chunk, Node

SAMPLE_DTYPE = np.dtype("<f4")
#: Longest a chunk can last, s: the longest batch plus one period of the slowest channel.
MAX_CHUNK_S = DURATION_RANGE_S[1] + 1.0 / min(lo for lo, _ in RATE_RANGE_HZ.values())


# Statements are built once and executed with parameters: building an SQLAlchemy
# statement per call costs several times what executing it does.
_NODES = (select(Node.__table__.c.node_id, Node.__table__.c.sensor, Node.__table__.c.position,
                 Node.__table__.c.sensitivity)
          .where(Node.__table__.c.vehicle_id == bindparam("vehicle_id")))
_FINGERPRINTS = (select(Batch.__table__.c.batch_id, Batch.__table__.c.fingerprint)
                 .where(Batch.__table__.c.batch_id.in_(bindparam("batch_ids", expanding=True))))
_RECORD_SEQUENCE = (update(Batch.__table__)
                    .where(Batch.__table__.c.batch_id == bindparam("b_batch_id"))
                    .values(late=bindparam("late"), gap_before=bindparam("gap_before")))
_INSERT_CHUNKS = insert(Chunk.__table__)


@functools.cache
def _insert_batch_statement(dialect: str):
    table = Batch.__table__
    return (dialect_insert(dialect, table).on_conflict_do_nothing(index_elements=[table.c.batch_id])
            .returning(table.c.batch_id))


def nodes_by_id(session: Session, vehicle_id: str) -> dict[str, Row]:
    """The vehicle's nodes by id (rows with node_id, sensor, position, sensitivity)."""
    return {row.node_id: row for row in session.execute(_NODES, {"vehicle_id": vehicle_id})}


def insert_batches(session: Session, rows: list[dict]) -> set[uuid.UUID]:
    """Insert batches unless their ``batch_id`` exists (the database decides); the ids inserted.

    One multi-row ``INSERT ... ON CONFLICT DO NOTHING RETURNING`` (SQLAlchemy's
    insertmanyvalues): one round trip for the group. The rows' ``batch_id`` must be distinct.
    """
    statement = _insert_batch_statement(session.get_bind().dialect.name)
    return set(session.execute(statement, rows).scalars())


def batch_fingerprints(session: Session, batch_ids: Collection[uuid.UUID]) -> dict[uuid.UUID, str]:
    """The stored fingerprints of these batches, by batch_id."""
    return dict(session.execute(_FINGERPRINTS, {"batch_ids": list(batch_ids)}).all())


@functools.cache
def _highest_sequences_statement(n_gateways: int):
    """``SELECT i, (SELECT max(sequence) ... gateway i) UNION ALL ...``: each gateway's highest
    sequence by its own index lookup, all in one statement (one round trip)."""
    batches = Batch.__table__.c
    excluding = bindparam("excluding", expanding=True)

    def highest(i: int):
        return (select(func.max(batches.sequence))
                .where(batches.vehicle_id == bindparam(f"vehicle_{i}"),
                       batches.gateway_id == bindparam(f"gateway_{i}"),
                       batches.batch_id.not_in(excluding)).scalar_subquery())

    return union_all(*(select(literal(i).label("i"), highest(i).label("highest"))
                       for i in range(n_gateways)))


def highest_sequences(session: Session, gateways: Sequence[tuple[str, str]],
                      excluding: Collection[uuid.UUID]) -> list[int | None]:
    """The highest sequence stored for each (vehicle_id, gateway_id), batches ``excluding``
    aside (None for a gateway with none), in the order given."""
    parameters = {"excluding": list(excluding)}
    for i, (vehicle_id, gateway_id) in enumerate(gateways):
        parameters |= {f"vehicle_{i}": vehicle_id, f"gateway_{i}": gateway_id}
    rows = session.execute(_highest_sequences_statement(len(gateways)), parameters)
    highest = {i: value for i, value in rows}
    return [highest[i] for i in range(len(gateways))]


def record_sequences(session: Session, rows: list[dict]) -> None:
    """Mark batches late or after a gap: rows of b_batch_id, late, gap_before (executemany)."""
    session.execute(_RECORD_SEQUENCE, rows)


@dataclass(frozen=True)
class ChannelSpan:
    """A channel's data time [started_at, ended_at) in an upload (``position`` None: speed) and
    the overlap it tolerates, s: the clocks' jitter plus one sample period (a batch's channels
    may each end one sample period apart, so consecutive batches share up to one sample
    instant of a slow channel, such as a 1 Hz speed)."""

    vehicle_id: str
    sensor: str
    position: str | None
    started_at: dt.datetime
    ended_at: dt.datetime
    tolerance_s: float


@functools.lru_cache(maxsize=256)
def _overlaps_statement(speed: tuple[bool, ...]):
    """``SELECT i, batch_id, started_at, ended_at ... UNION ALL ...``: the stored chunks of each
    probe's channel overlapping its span by more than the jitter (the bounds come as
    parameters), each by the chunks' (vehicle, sensor, position, started_at) index. Built once
    per pattern of speed probes (``position IS NULL``)."""
    chunks = Chunk.__table__.c

    def probe(i: int, is_speed: bool):
        position = (chunks.position.is_(None) if is_speed
                    else chunks.position == bindparam(f"position_{i}"))
        return (select(literal(i).label("i"), chunks.batch_id, chunks.started_at,
                       chunks.ended_at)
                .where(chunks.vehicle_id == bindparam(f"vehicle_{i}"),
                       chunks.sensor == bindparam(f"sensor_{i}"), position,
                       chunks.started_at >= bindparam(f"index_from_{i}"),
                       chunks.started_at < bindparam(f"before_{i}"),
                       chunks.ended_at > bindparam(f"after_{i}")))

    return union_all(*(probe(i, is_speed) for i, is_speed in enumerate(speed)))


def overlapping_chunks(session: Session, spans: Sequence[ChannelSpan]
                       ) -> list[tuple[int, uuid.UUID, dt.datetime, dt.datetime]]:
    """Stored chunks of the spans' channels that overlap them by more than each span's
    tolerance: rows of (index of the span, batch_id, started_at, ended_at), in one statement."""
    if not spans:
        return []
    parameters = {}
    for i, span in enumerate(spans):
        tolerance = dt.timedelta(seconds=span.tolerance_s)
        parameters |= {f"vehicle_{i}": span.vehicle_id, f"sensor_{i}": span.sensor,
                       f"index_from_{i}": span.started_at - dt.timedelta(seconds=MAX_CHUNK_S),
                       f"before_{i}": span.ended_at - tolerance,
                       f"after_{i}": span.started_at + tolerance}
        if span.position is not None:
            parameters[f"position_{i}"] = span.position
    statement = _overlaps_statement(tuple(span.position is None for span in spans))
    return [tuple(row) for row in session.execute(statement, parameters)]


def delete_batches(session: Session, batch_ids: Collection[uuid.UUID]) -> None:
    """Delete batch rows inserted in this transaction (refused before their chunks went in)."""
    session.execute(delete(Batch.__table__).where(Batch.__table__.c.batch_id.in_(list(batch_ids))))


def insert_chunks(session: Session, rows: list[dict]) -> None:
    """Chunks of one or more batches in one statement (executemany)."""
    session.execute(_INSERT_CHUNKS, rows)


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
