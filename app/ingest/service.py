"""Rules of batch upload: check against the registration, convert, fingerprint, store once.

A batch is checked against the vehicle's registered nodes (node, sensor,
position), its units converted to the stored units (:mod:`app.ingest.units`),
its samples range-checked, and its channels' durations checked: every
channel i lasts d_i = n_i / r_i, the batch 0.5-60 s, and two channels differ
by at most one sample period, |d_i - d_j| <= max(1/r_i, 1/r_j). Its data time
must lie in the :class:`DataTimeWindow` around the server's clock: a gateway
whose clock jumped to 2100 or back to 1970 would otherwise store data that the
analysis, which runs in data time, cannot place among the car's real data.

The content fingerprint is the SHA-256 of the parsed, converted batch
(ids, sequence, start time in microseconds, and per channel in node order
its node, sensor, position, rate, stored unit and float32 samples), so the
same batch sent gzip-compressed, reformatted or in another unit is the same.

Storing (:func:`store_group`) takes several prepared batches into the
caller's one transaction (group commit: one commit for all), as if stored
one after another: insert each batch unless its ``batch_id`` exists (the
database decides). If it existed: the same fingerprint is a duplicate (200),
another is a conflict (409), and nothing of it is written. If new: enqueue
analysis work for the vehicle; refuse it (409, nothing kept) if a channel's
samples overlap samples of that channel stored before (a node's data time is
stored once, whatever the batch_id); record whether the batch is late or
follows a sequence gap, and insert its chunks.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import itertools
import uuid
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
from sqlalchemy import Row
from sqlalchemy.orm import Session

from app.auth.service import Principal
from app.core.errors import Conflict, Forbidden, InvalidInput, RidewatchError
from app.ingest import repository
from app.ingest.repository import SAMPLE_DTYPE
from app.ingest.schemas import CLOCK_JITTER_S, DURATION_RANGE_S, MAX_SAMPLES, RATE_RANGE_HZ, BatchIn
from app.ingest.units import STORED_UNIT, UnitError, factor_to_stored
from app.vehicles.repository import vehicle_exists
from app.work import repository as work

#: Plausible sample ranges in the stored units: +-1000 m/s^2 (about 100 g) at a top
#: mount, +-1000 kPa of pressure fluctuation, 0-400 km/h.
SAMPLE_RANGE = {"accelerometer": (-1000.0, 1000.0), "tyre_pressure": (-1000.0, 1000.0),
                "speed": (0.0, 400.0)}
#: Slack on duration comparisons, s (rounding of n / r).
_DURATION_SLACK_S = 1e-9
_EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.UTC)


@dataclass(frozen=True)
class PreparedChunk:
    node_id: str
    sensor: str
    position: str | None
    sample_rate_hz: float
    samples: np.ndarray  #: (n,) float32 in the stored unit

    @property
    def duration_s(self) -> float:
        return self.samples.size / self.sample_rate_hz


@dataclass(frozen=True)
class PreparedBatch:
    batch: BatchIn
    chunks: tuple[PreparedChunk, ...]
    fingerprint: str

    @property
    def started_at(self) -> dt.datetime:
        return self.batch.started_at.astimezone(dt.UTC)

    @property
    def ended_at(self) -> dt.datetime:
        return self.started_at + dt.timedelta(seconds=max(c.duration_s for c in self.chunks))

    @property
    def n_samples(self) -> int:
        return sum(c.samples.size for c in self.chunks)


@dataclass(frozen=True)
class DataTimeWindow:
    """The data times accepted: a batch starts at or after ``earliest`` and ends by ``latest``."""

    earliest: dt.datetime
    latest: dt.datetime

    @classmethod
    def around(cls, now: dt.datetime, max_ahead_s: float, max_age_days: float
               ) -> DataTimeWindow:
        """``max_age_days`` behind ``now`` (buffered data) to ``max_ahead_s`` ahead (clock skew)."""
        return cls(now - dt.timedelta(days=max_age_days), now + dt.timedelta(seconds=max_ahead_s))


#: No bound on data time: for loaders of recorded data that bypass the upload endpoint.
ANY_DATA_TIME = DataTimeWindow(dt.datetime.min.replace(tzinfo=dt.UTC),
                               dt.datetime.max.replace(tzinfo=dt.UTC))


@dataclass(frozen=True)
class IngestResult:
    batch_id: uuid.UUID
    status: Literal["stored", "duplicate"]
    samples: int


def other_vehicle_error(session: Session, device: Principal, batch: BatchIn) -> RidewatchError:
    """The error for a batch naming a vehicle other than the token's: 403 if it exists, else 422."""
    if vehicle_exists(session, batch.vehicle_id):
        return Forbidden(f"this device token belongs to another vehicle, not "
                         f"{batch.vehicle_id!r}", field="vehicle_id")
    return InvalidInput(f"vehicle_id {batch.vehicle_id!r} is not this token's vehicle "
                        f"({device.vehicle_id!r})", field="vehicle_id")


def prepare(batch: BatchIn, nodes: dict[str, Row], window: DataTimeWindow) -> PreparedBatch:
    """Check a batch against the vehicle's nodes and the data-time window and convert it; pure,
    raises InvalidInput."""
    total = sum(c.samples.size for c in batch.channels)
    if total > MAX_SAMPLES:
        raise InvalidInput(f"{total} samples in all; at most {MAX_SAMPLES}", field="channels")
    first_channel: dict[str, int] = {}
    for i, channel in enumerate(batch.channels):
        if first_channel.setdefault(channel.node_id, i) != i:
            raise InvalidInput(f"node {channel.node_id!r} already sends "
                               f"channels[{first_channel[channel.node_id]}]",
                               field=f"channels[{i}].node_id")
    chunks = tuple(_prepare_channel(i, channel, nodes) for i, channel in
                   enumerate(batch.channels))
    _check_durations(chunks)
    prepared = PreparedBatch(batch, chunks, _fingerprint(batch, chunks))
    _check_data_time(prepared, window)
    return prepared


def store_group(session: Session, group: Sequence[PreparedBatch]
                ) -> list[IngestResult | Conflict]:
    """Store prepared batches in the session's transaction; the outcome of each, in order.

    The batches are stored as if one after another in the order of (vehicle,
    gateway, sequence, batch_id). Locks are taken in one global order: first
    every batch row in batch_id order (one multi-row insert), then each
    vehicle's work-queue row in vehicle order, then the sequence records and
    chunks, which touch only the group's own new rows. Groups committed
    concurrently, by one process or several, therefore cannot deadlock. The
    work upsert (a row lock on PostgreSQL) comes before the overlap and
    sequence reads, so concurrent groups with batches of one vehicle see each
    other's chunks and sequences. Seven statements per group at most (six
    without a duplicate), whatever its batches, vehicles and gateways, and nine
    when a batch overlaps stored samples (its row deleted, its count taken back
    from the work row): each is a round trip to PostgreSQL.
    """
    ordered = sorted(group, key=lambda p: (p.batch.vehicle_id, p.batch.gateway_id,
                                           p.batch.sequence, p.batch.batch_id))
    first = {}  # batch_id -> its first copy in the order: the one that may be inserted
    for prepared in ordered:
        first.setdefault(prepared.batch.batch_id, prepared)
    inserted = repository.insert_batches(session, [
        _batch_row(p) for p in sorted(first.values(), key=lambda p: p.batch.batch_id)])
    stored = [p for batch_id, p in first.items() if batch_id in inserted]
    fingerprints = {p.batch.batch_id: p.fingerprint for p in stored}
    if len(inserted) < len(first):
        fingerprints |= repository.batch_fingerprints(session, first.keys() - inserted)
    outcomes = {id(p): _outcome(p, stored=p is first[p.batch.batch_id] and
                                p.batch.batch_id in inserted,
                                stored_fingerprint=fingerprints.get(p.batch.batch_id))
                for p in ordered}
    if not stored:
        return [outcomes[id(p)] for p in group]
    work.enqueue_all(session, _new_data(stored))
    refused = _overlap_conflicts(session, stored)
    if refused:
        repository.delete_batches(session, refused)
        work.enqueue_all(session, _new_data([p for p in stored if p.batch.batch_id in refused],
                                            sign=-1))
        stored = [p for p in stored if p.batch.batch_id not in refused]
        outcomes |= {id(p): refused[p.batch.batch_id] for p in ordered
                     if p.batch.batch_id in refused}
        if not stored:
            return [outcomes[id(p)] for p in group]
    by_gateway = [list(b) for _, b in itertools.groupby(
        stored, key=lambda p: (p.batch.vehicle_id, p.batch.gateway_id))]
    highest = repository.highest_sequences(
        session, [(b[0].batch.vehicle_id, b[0].batch.gateway_id) for b in by_gateway],
        excluding=[p.batch.batch_id for p in stored])
    sequence_rows = [row for batches, before in zip(by_gateway, highest)
                     for row in _sequence_records(before, batches)]
    if sequence_rows:
        repository.record_sequences(session, sequence_rows)
    repository.insert_chunks(session, [_chunk_row(p, c) for p in stored for c in p.chunks])
    return [outcomes[id(p)] for p in group]


def _new_data(batches: list[PreparedBatch], sign: int = 1) -> list[work.NewData]:
    """Each vehicle's data time and count of ``batches`` (in vehicle order) for its work row;
    ``sign`` -1 takes back batches counted and then refused."""
    by_vehicle = [list(b) for _, b in itertools.groupby(batches, key=lambda p: p.batch.vehicle_id)]
    return [work.NewData(b[0].batch.vehicle_id, min(p.started_at for p in b),
                         max(p.ended_at for p in b), sign * len(b)) for b in by_vehicle]


def _overlap_conflicts(session: Session, stored: list[PreparedBatch]) -> dict[uuid.UUID, Conflict]:
    """The new batches (in store order) with a channel whose samples overlap samples of that
    channel already stored, or stored by an earlier batch of the group: the conflict of each.

    A node's data time is stored once: a batch re-sent under a new batch_id (a gateway that lost
    its record of the first) would otherwise be stored and analysed twice. Batches carrying
    other nodes for the same seconds (a car with more channels than a batch holds) do not
    overlap; neither do consecutive batches within the clocks' jitter and one sample period
    (repository.ChannelSpan).
    """
    probes = [(p, i, repository.ChannelSpan(p.batch.vehicle_id, c.sensor, c.position,
                                            p.started_at, _chunk_end(p, c),
                                            CLOCK_JITTER_S + 1.0 / c.sample_rate_hz))
              for p in stored for i, c in enumerate(p.chunks)]
    refused: dict[uuid.UUID, Conflict] = {}
    for k, batch_id, started_at, ended_at in repository.overlapping_chunks(
            session, [span for _, _, span in probes]):
        prepared, i, span = probes[k]
        refused.setdefault(prepared.batch.batch_id,
                           _overlap_conflict(prepared, i, span, batch_id, started_at, ended_at))
    taken: dict[tuple, list[tuple[uuid.UUID, dt.datetime, dt.datetime]]] = {}
    for prepared, i, span in probes:
        if prepared.batch.batch_id in refused:
            continue
        channel = (span.vehicle_id, span.sensor, span.position)
        tolerance = dt.timedelta(seconds=span.tolerance_s)
        for batch_id, started_at, ended_at in taken.get(channel, ()):
            if started_at < span.ended_at - tolerance and ended_at > span.started_at + tolerance:
                refused[prepared.batch.batch_id] = _overlap_conflict(
                    prepared, i, span, batch_id, started_at, ended_at)
                break
        else:
            taken.setdefault(channel, []).append((prepared.batch.batch_id, span.started_at,
                                                  span.ended_at))
    return refused


def _overlap_conflict(prepared: PreparedBatch, i: int, span, batch_id: uuid.UUID,
                      started_at: dt.datetime, ended_at: dt.datetime) -> Conflict:
    node = prepared.chunks[i].node_id
    return Conflict(f"node {node!r} has samples for {_rfc3339(max(span.started_at, started_at))} "
                    f"to {_rfc3339(min(span.ended_at, ended_at))} stored already (batch "
                    f"{batch_id}); a node's data time is stored once",
                    field=f"channels[{i}].samples")


def _chunk_end(prepared: PreparedBatch, chunk: PreparedChunk) -> dt.datetime:
    return prepared.started_at + dt.timedelta(seconds=chunk.duration_s)


def _outcome(prepared: PreparedBatch, stored: bool, stored_fingerprint: str | None
             ) -> IngestResult | Conflict:
    """Stored; else a duplicate if the stored batch of its id has its fingerprint; else a
    conflict."""
    batch = prepared.batch
    if stored:
        return IngestResult(batch.batch_id, "stored", prepared.n_samples)
    if stored_fingerprint != prepared.fingerprint:
        return Conflict(f"batch {batch.batch_id} is already stored with different content",
                        field="batch_id")
    return IngestResult(batch.batch_id, "duplicate", prepared.n_samples)


def _sequence_records(highest: int | None, batches: list[PreparedBatch]) -> list[dict]:
    """Late and gap records of one gateway's new batches (in sequence order), stored one by one:
    each follows the highest sequence stored before it (``highest``, that before the group,
    and its predecessors in the group)."""
    rows = []
    for prepared in batches:
        sequence = prepared.batch.sequence
        if highest is not None and sequence != highest + 1:
            late = sequence <= highest
            rows.append({"b_batch_id": prepared.batch.batch_id, "late": late,
                         "gap_before": 0 if late else sequence - highest - 1})
        highest = sequence if highest is None else max(highest, sequence)
    return rows


def _batch_row(prepared: PreparedBatch) -> dict:
    batch = prepared.batch
    return {"batch_id": batch.batch_id, "vehicle_id": batch.vehicle_id,
            "gateway_id": batch.gateway_id, "sequence": batch.sequence,
            "started_at": prepared.started_at, "ended_at": prepared.ended_at,
            "n_samples": prepared.n_samples, "fingerprint": prepared.fingerprint}


def _chunk_row(prepared: PreparedBatch, chunk: PreparedChunk) -> dict:
    return {"batch_id": prepared.batch.batch_id, "vehicle_id": prepared.batch.vehicle_id,
            "node_id": chunk.node_id, "sensor": chunk.sensor, "position": chunk.position,
            "sample_rate_hz": chunk.sample_rate_hz, "unit": STORED_UNIT[chunk.sensor],
            "started_at": prepared.started_at, "ended_at": _chunk_end(prepared, chunk),
            "n_samples": chunk.samples.size, "samples": chunk.samples.tobytes()}


def _prepare_channel(i: int, channel, nodes: dict[str, Row]) -> PreparedChunk:
    where = f"channels[{i}]"
    node = nodes.get(channel.node_id)
    if node is None:
        raise InvalidInput(f"node {channel.node_id!r} is not registered to this vehicle",
                           field=f"{where}.node_id")
    if channel.sensor != node.sensor:
        raise InvalidInput(f"node {node.node_id!r} is a {node.sensor} node, not "
                           f"{channel.sensor}", field=f"{where}.sensor")
    if channel.position != node.position:
        raise InvalidInput(f"node {node.node_id!r} is registered at "
                           f"{node.position or 'no position'}, not "
                           f"{channel.position or 'no position'}", field=f"{where}.position")
    low_hz, high_hz = RATE_RANGE_HZ[node.sensor]
    if not low_hz <= channel.sample_rate_hz <= high_hz:
        raise InvalidInput(f"{node.sensor} sample rate must lie in {low_hz:g}-{high_hz:g} Hz",
                           field=f"{where}.sample_rate_hz")
    try:
        factor = factor_to_stored(node.sensor, channel.unit, node.sensitivity)
    except UnitError as exc:
        raise InvalidInput(str(exc), field=f"{where}.unit") from exc
    if channel.samples.size == 0:
        raise InvalidInput("a channel needs at least one sample", field=f"{where}.samples")
    values = channel.samples * factor
    low, high = SAMPLE_RANGE[node.sensor]
    outside = np.flatnonzero((values < low) | (values > high))
    if outside.size:
        k = int(outside[0])
        raise InvalidInput(
            f"{channel.samples[k]:g} {channel.unit} is {values[k]:g} {STORED_UNIT[node.sensor]}, "
            f"outside the plausible {low:g} to {high:g}", field=f"{where}.samples[{k}]")
    return PreparedChunk(node.node_id, node.sensor, node.position, channel.sample_rate_hz,
                         values.astype(SAMPLE_DTYPE))


def _check_durations(chunks: tuple[PreparedChunk, ...]) -> None:
    duration_s = np.array([c.duration_s for c in chunks])
    period_s = np.array([1.0 / c.sample_rate_hz for c in chunks])
    longest = int(np.argmax(duration_s))
    low_s, high_s = DURATION_RANGE_S
    if duration_s[longest] < low_s:
        raise InvalidInput(f"the batch holds {duration_s[longest]:g} s of data; at least "
                           f"{low_s:g} s", field=f"channels[{longest}].samples")
    shortest = int(np.argmin(duration_s))
    if duration_s[shortest] > high_s:
        raise InvalidInput(f"the batch holds {duration_s[shortest]:g} s of data; at most "
                           f"{high_s:g} s", field=f"channels[{shortest}].samples")
    # |d_i - d_j| <= max(T_i, T_j) for every pair.
    excess = (np.abs(duration_s[:, None] - duration_s[None, :])
              - np.maximum(period_s[:, None], period_s[None, :]))
    i, j = np.unravel_index(np.argmax(excess), excess.shape)
    if excess[i, j] > _DURATION_SLACK_S:
        short, long_ = (i, j) if duration_s[i] < duration_s[j] else (j, i)
        raise InvalidInput(
            f"channel {short} lasts {duration_s[short]:g} s and channel {long_} "
            f"{duration_s[long_]:g} s; channels may differ by one sample period at most",
            field=f"channels[{short}].samples")


def _check_data_time(prepared: PreparedBatch, window: DataTimeWindow) -> None:
    if prepared.started_at < window.earliest:
        raise InvalidInput(f"the batch starts at {_rfc3339(prepared.started_at)}, before the "
                           f"oldest data accepted ({_rfc3339(window.earliest)}, by the "
                           "server's clock)", field="started_at")
    if prepared.ended_at > window.latest:
        raise InvalidInput(f"the batch's data ends at {_rfc3339(prepared.ended_at)}, after the "
                           f"latest data time accepted ({_rfc3339(window.latest)}, by the "
                           "server's clock): is the gateway's clock ahead?", field="started_at")


def _rfc3339(t: dt.datetime) -> str:
    return t.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def _fingerprint(batch: BatchIn, chunks: tuple[PreparedChunk, ...]) -> str:
    digest = hashlib.sha256()
    started_us = (batch.started_at - _EPOCH) // dt.timedelta(microseconds=1)
    digest.update(f"v1|{batch.batch_id}|{batch.vehicle_id}|{batch.gateway_id}|"
                  f"{batch.sequence}|{started_us}".encode())
    for c in sorted(chunks, key=lambda c: c.node_id):
        digest.update(f"|{c.node_id}|{c.sensor}|{c.position}|{c.sample_rate_hz!r}|"
                      f"{STORED_UNIT[c.sensor]}|{c.samples.size}|".encode())
        digest.update(c.samples.tobytes())
    return digest.hexdigest()
