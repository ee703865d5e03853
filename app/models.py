"""SQL tables of the service (SQLAlchemy 2 typed models).

The metadata carries a naming convention so that constraint and index names
are the same on SQLite and PostgreSQL and migrations can address them.

Tables of the ingestion path: ``vehicles``, ``nodes`` (sensor calibration),
``credentials`` (hashed device tokens and API keys; a revoked one is deleted),
``auth_generation`` (raised by every change to an upload right), ``batches`` (one row per
uploaded batch, unique ``batch_id``), ``chunks`` (one row per channel per
batch, samples as little-endian float32 bytes in SI-ish stored units) and
``analysis_work`` (one row per vehicle with data not yet analysed). The
analysis tables of later issues (windows, baselines, faults) key on
``vehicles.vehicle_id`` and ``position`` the same way.
"""

from __future__ import annotations

import datetime as dt
import uuid

from sqlalchemy import (
    JSON,
    BigInteger,
    CheckConstraint,
    DateTime,
    Float,
    ForeignKey,
    ForeignKeyConstraint,
    Index,
    Integer,
    LargeBinary,
    MetaData,
    String,
    TypeDecorator,
    UniqueConstraint,
    Uuid,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column

NAMING_CONVENTION = {
    "ix": "ix_%(table_name)s_%(column_0_N_name)s",
    "uq": "uq_%(table_name)s_%(column_0_N_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_N_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}

ID_LENGTH = 64


class UTCDateTime(TypeDecorator):
    """A timezone-aware UTC timestamp on both databases.

    SQLite keeps no zone: values are stored as naive UTC and read back as aware UTC.
    """

    impl = DateTime(timezone=True)
    cache_ok = True

    def process_bind_param(self, value, dialect):
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("naive datetime given; the service stores aware UTC times")
        value = value.astimezone(dt.UTC)
        return value.replace(tzinfo=None) if dialect.name == "sqlite" else value

    def process_result_value(self, value, dialect):
        if value is None:
            return None
        return value.replace(tzinfo=dt.UTC) if value.tzinfo is None \
            else value.astimezone(dt.UTC)


def utcnow() -> dt.datetime:
    return dt.datetime.now(dt.UTC)


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING_CONVENTION)


class Vehicle(Base):
    """A registered car: its model profile and parameter overrides (spec names, SI units)."""

    __tablename__ = "vehicles"

    vehicle_id: Mapped[str] = mapped_column(String(ID_LENGTH), primary_key=True)
    profile: Mapped[str] = mapped_column(String(ID_LENGTH))
    parameters: Mapped[dict] = mapped_column(JSON, default=dict)
    registered_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    #: Set once the car is out of service: its uploads are refused, its data kept and readable.
    decommissioned_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    #: When a change of the profile or overrides last moved the parameters in force, and the
    #: data time the analysis had reached then (app.vehicles.reference): windows analysed
    #: before are relative to the parameters before, as for a calibration's ``created_at`` and
    #: ``applies_from``.
    reference_changed_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    reference_applies_from: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)


class VehicleCalibration(Base):
    """A calibrated profile version of a vehicle (:mod:`detectors.calibration`), ``version``
    1, 2, ... per vehicle; the latest is in force.

    ``parameters``/``stds``: every calibrated value in force with this version (this one's
    fitted values over the earlier versions' still in force), in the override form of
    ``load_profile(profile, overrides)``, SI units; ``report``: this version's whole result per
    parameter (fitted or prior, reference, std and its parts, the class's range) and its
    warnings. ``data_from``/``data_until``: the span of the ``windows`` pooled; ``applies_from``:
    the data time the analysis had reached (its windows from there on, and every window
    analysed after ``created_at``, are relative to this version). ``retires``: set on a version
    that retires the one before it instead of fitting (no windows, no span, the values in force
    before the retired version)."""

    __tablename__ = "vehicle_calibrations"

    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"), primary_key=True)
    version: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    data_from: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    data_until: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    windows: Mapped[int] = mapped_column(Integer)
    retires: Mapped[int | None] = mapped_column(Integer)
    positions: Mapped[list] = mapped_column(JSON)
    applies_from: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    parameters: Mapped[dict] = mapped_column(JSON)
    stds: Mapped[dict] = mapped_column(JSON)
    report: Mapped[dict] = mapped_column(JSON)
    created_by: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


class Node(Base):
    """A sensor node of a vehicle and its calibration.

    ``sensitivity`` is pC/(m/s^2) for accelerometers and pC per 0.1 MPa for
    tyre-pressure sensors (null: samples in pC cannot be converted).
    ``position`` is null for the speed node.
    """

    __tablename__ = "nodes"
    __table_args__ = (
        UniqueConstraint("vehicle_id", "sensor", "position"),
        CheckConstraint("sensor IN ('accelerometer', 'tyre_pressure', 'speed')", name="sensor"),
        CheckConstraint("(sensor = 'speed') = (position IS NULL)", name="position"),
    )

    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"), primary_key=True)
    node_id: Mapped[str] = mapped_column(String(ID_LENGTH), primary_key=True)
    sensor: Mapped[str] = mapped_column(String(16))
    position: Mapped[str | None] = mapped_column(String(16))
    sensitivity: Mapped[float | None] = mapped_column(Float)


class Credential(Base):
    """A device token (bound to one vehicle) or an API key (reader/admin), stored as a hash.

    ``token_hash`` is the SHA-256 hex digest of the token; tokens are 256-bit
    random strings, so a fast hash cannot be inverted by guessing. Ids are never
    reused (AUTOINCREMENT on SQLite, a sequence on PostgreSQL): a revoked key's id
    in a script or an audit line cannot come to mean another key.
    """

    __tablename__ = "credentials"
    __table_args__ = (
        CheckConstraint("role IN ('device', 'reader', 'admin')", name="role"),
        CheckConstraint("(role = 'device') = (vehicle_id IS NOT NULL)", name="device_vehicle"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    token_hash: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[str] = mapped_column(String(8))
    vehicle_id: Mapped[str | None] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"), index=True)
    label: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


class AuthGeneration(Base):
    """One row: a counter raised in the transaction of every change that withdraws or alters an
    upload right (a credential revoked or rotated, a vehicle decommissioned or its nodes changed).

    Each process caches what device tokens were found to be (:class:`app.auth.service.TokenCache`);
    it reads this counter at most every ``RIDEWATCH_CREDENTIAL_CHECK_INTERVAL_S`` and drops its
    cache when the counter moved, so such a change reaches every worker within that interval.
    """

    __tablename__ = "auth_generation"
    __table_args__ = (CheckConstraint("id = 1", name="single_row"),)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=False)
    generation: Mapped[int] = mapped_column(BigInteger, default=0)
    changed_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


class Batch(Base):
    """One uploaded batch. ``batch_id`` is the idempotency key: the database decides duplicates.

    ``fingerprint`` is the SHA-256 of the parsed, converted content. ``late``
    says a ``sequence`` of the same gateway at or above its own (a higher one, or
    the same under another batch_id) was already stored when it arrived; ``gap_before``
    counts the sequence numbers skipped between the highest stored one and this batch at its
    arrival (0 when none).
    """

    __tablename__ = "batches"
    __table_args__ = (
        Index(None, "vehicle_id", "gateway_id", "sequence"),
        Index(None, "vehicle_id", "started_at"),
    )

    batch_id: Mapped[uuid.UUID] = mapped_column(Uuid, primary_key=True)
    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"))
    gateway_id: Mapped[str] = mapped_column(String(ID_LENGTH))
    sequence: Mapped[int] = mapped_column(BigInteger)
    started_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    ended_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    n_samples: Mapped[int] = mapped_column(Integer)
    fingerprint: Mapped[str] = mapped_column(String(64))
    late: Mapped[bool] = mapped_column(default=False)
    gap_before: Mapped[int] = mapped_column(BigInteger, default=0)
    received_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


class Chunk(Base):
    """One channel of one batch: ``n_samples`` float32 samples in the stored unit.

    Stored units: accelerometer ``m/s2``, tyre pressure ``kPa`` (fluctuation
    about the mean), speed ``km/h``. Sample k is at ``started_at + k /
    sample_rate_hz``; ``ended_at = started_at + n_samples / sample_rate_hz``.
    The index on (vehicle, sensor, position, started_at) serves time-range reads.
    On PostgreSQL ``samples`` is stored EXTERNAL (migration 0005): out of line,
    with no compression attempt (float32 noise does not compress).
    """

    __tablename__ = "chunks"
    __table_args__ = (
        UniqueConstraint("batch_id", "node_id"),
        ForeignKeyConstraint(["vehicle_id", "node_id"], ["nodes.vehicle_id", "nodes.node_id"],
                             ondelete="CASCADE"),
        Index(None, "vehicle_id", "sensor", "position", "started_at"),
    )

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"),
                                    primary_key=True, autoincrement=True)
    batch_id: Mapped[uuid.UUID] = mapped_column(
        ForeignKey("batches.batch_id", ondelete="CASCADE"))
    vehicle_id: Mapped[str] = mapped_column(String(ID_LENGTH))
    node_id: Mapped[str] = mapped_column(String(ID_LENGTH))
    sensor: Mapped[str] = mapped_column(String(16))
    position: Mapped[str | None] = mapped_column(String(16))
    sample_rate_hz: Mapped[float] = mapped_column(Float)
    unit: Mapped[str] = mapped_column(String(8))
    started_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    ended_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    n_samples: Mapped[int] = mapped_column(Integer)
    samples: Mapped[bytes] = mapped_column(LargeBinary)


class AnalysisWork(Base):
    """A vehicle with stored data not yet analysed: the analysis worker's queue, one row per
    vehicle.

    Ingestion upserts the row in the batch's own transaction, widening
    [``pending_from``, ``pending_until``) to the batch's data time and bumping
    ``version``. A worker claims a row (``claimed_by``/``claimed_at``), analyses,
    and completes it: the row is deleted only if ``version`` is still the one it
    claimed, otherwise released so the newer data is picked up again. A claim
    older than the worker's stale limit may be taken over.
    """

    __tablename__ = "analysis_work"

    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"), primary_key=True)
    pending_from: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    pending_until: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    pending_batches: Mapped[int] = mapped_column(Integer)
    version: Mapped[int] = mapped_column(BigInteger)
    enqueued_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, index=True)
    claimed_by: Mapped[str | None] = mapped_column(String(200))
    claimed_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)


# --- analysis: windows, detector state, faults, the batch ledger ---------------------------

class AnalysisWindow(Base):
    """One analysis window at one corner: data times [started_at, ended_at), what was identified.

    Ratios are to the profile's nominal values (``*_std`` their standard deviations); peaks
    are the corner's body (~1 Hz) and wheel-hop (~8-9 Hz) transfer-function peaks.
    ``identification`` holds the detector's whole result (theta, covariance, estimates).
    The unique key (vehicle, position, window start, detector_version) lets re-analysis upsert;
    the same key serves "latest window of a corner" and per-corner trends.
    """

    __tablename__ = "analysis_windows"
    __table_args__ = (
        UniqueConstraint("vehicle_id", "position", "started_at", "detector_version"),
        #: a vehicle's latest windows of one detector version at every corner (calibrations)
        Index(None, "vehicle_id", "detector_version", "started_at"),
    )

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"),
                                    primary_key=True, autoincrement=True)
    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"))
    position: Mapped[str] = mapped_column(String(16))
    started_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    ended_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    detector_version: Mapped[str] = mapped_column(String(32))
    usable: Mapped[bool]
    reason: Mapped[str] = mapped_column(String(32))
    moving_s: Mapped[float | None] = mapped_column(Float)
    mean_speed_kmh: Mapped[float | None] = mapped_column(Float)
    wheel_hop_frequency_hz: Mapped[float | None] = mapped_column(Float)
    wheel_hop_frequency_hz_std: Mapped[float | None] = mapped_column(Float)
    wheel_hop_damping_ratio: Mapped[float | None] = mapped_column(Float)
    wheel_hop_damping_ratio_std: Mapped[float | None] = mapped_column(Float)
    body_frequency_hz: Mapped[float | None] = mapped_column(Float)
    body_frequency_hz_std: Mapped[float | None] = mapped_column(Float)
    body_damping_ratio: Mapped[float | None] = mapped_column(Float)
    body_damping_ratio_std: Mapped[float | None] = mapped_column(Float)
    tyre_stiffness_ratio: Mapped[float | None] = mapped_column(Float)
    tyre_stiffness_ratio_std: Mapped[float | None] = mapped_column(Float)
    damper_ratio: Mapped[float | None] = mapped_column(Float)
    damper_ratio_std: Mapped[float | None] = mapped_column(Float)
    spring_ratio: Mapped[float | None] = mapped_column(Float)
    spring_ratio_std: Mapped[float | None] = mapped_column(Float)
    sprung_mass_ratio: Mapped[float | None] = mapped_column(Float)
    road_gd_n0_m3: Mapped[float | None] = mapped_column(Float)
    identification: Mapped[dict | None] = mapped_column(JSON)
    analysed_by: Mapped[str] = mapped_column(String(200))
    analysed_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


class AnalysisWindowCount(Base):
    """How many windows the online analysis has analysed for each vehicle, by ``reason``
    (``ok`` for usable ones).

    A counter: raised for every window a worker step analyses (new data and late data; not a
    re-analysis, which writes the history again under its own version), in the transaction
    that writes the window, so it never counts one that was rolled back. One row per vehicle and
    reason: a worker holds the vehicle's claim while it writes, so two workers never wait on
    one row. ``/metrics`` sums it by reason (``ridewatch_analysis_windows_total``).
    """

    __tablename__ = "analysis_window_counts"

    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"), primary_key=True)
    reason: Mapped[str] = mapped_column(String(32), primary_key=True)
    windows: Mapped[int] = mapped_column(BigInteger)


class DetectorStateRecord(Base):
    """A vehicle's detector state (``DetectorState.to_dict()``) and how far its data is analysed.

    ``analyzed_through``: the data time up to which every stored batch has been analysed
    (null before any analysis). ``warm_start``: the latest usable identification per corner.
    ``revision`` rises with every write; a worker's result is stored only if the revision is
    still the one it read (a claim taken over, or a baseline reset, makes it stale).
    """

    __tablename__ = "detector_states"

    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"), primary_key=True)
    detector_version: Mapped[str] = mapped_column(String(32))
    state: Mapped[dict] = mapped_column(JSON)
    warm_start: Mapped[dict] = mapped_column(JSON, default=dict)
    analyzed_through: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    baseline_status: Mapped[str] = mapped_column(String(8))
    baseline_progress_s: Mapped[float] = mapped_column(Float)
    revision: Mapped[int] = mapped_column(BigInteger)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


class Fault(Base):
    """A fault at a corner. ``detected_at``/``evidence_from``/``resolved_at`` are data times.

    ``fault_key`` is the detector's stable key of the fault; (vehicle, key, version) is unique.
    ``resolution``: ``returned_to_baseline``, ``baseline_reset``, ``operator`` or ``maintenance``
    once resolved. The index on (vehicle, status, detected_at) serves the newest-first listing
    with a status filter. ``reference``: the vehicle's parameters (every field of
    ``model.parameters.VehicleParameters``, SI) that the evidence's ratios were relative to when
    the analysis last wrote them (a calibration, its retirement or a changed registration moves
    the reference later; null for faults stored before migration 0013).
    """

    __tablename__ = "faults"
    __table_args__ = (
        UniqueConstraint("vehicle_id", "fault_key", "detector_version"),
        CheckConstraint("status IN ('open', 'acknowledged', 'resolved')", name="status"),
        Index(None, "vehicle_id", "detected_at"),
        Index(None, "vehicle_id", "status", "detected_at"),
    )

    fault_id: Mapped[uuid.UUID] = mapped_column(Uuid, primary_key=True)
    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"))
    fault_key: Mapped[str] = mapped_column(String(128))
    kind: Mapped[str] = mapped_column(String(32))
    position: Mapped[str] = mapped_column(String(16))
    status: Mapped[str] = mapped_column(String(16))
    detected_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    evidence_from: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    resolved_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    resolution: Mapped[str | None] = mapped_column(String(32))
    estimate: Mapped[dict] = mapped_column(JSON)
    evidence: Mapped[dict] = mapped_column(JSON)
    reference: Mapped[dict | None] = mapped_column(JSON)
    detector_version: Mapped[str] = mapped_column(String(32))
    acknowledged_by: Mapped[str | None] = mapped_column(String(200))
    acknowledged_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


class AnalysedBatch(Base):
    """The ledger of the analysis: a stored batch whose data an analysis has used (a judged
    window of the online worker covered some of it, or a re-analysis switched over read it).
    Retention deletes only samples of batches in it.

    ``analysed``: used by windows analysed in data order; ``late``: used by a late run (data
    behind the cursor, analysed after the data that followed it).
    """

    __tablename__ = "analysed_batches"
    __table_args__ = (
        CheckConstraint("status IN ('analysed', 'late')", name="status"),
    )

    batch_id: Mapped[uuid.UUID] = mapped_column(
        ForeignKey("batches.batch_id", ondelete="CASCADE"), primary_key=True)
    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"), index=True)
    status: Mapped[str] = mapped_column(String(8))
    recorded_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


class RetentionMark(Base):
    """Per vehicle, the latest data end of a chunk that retention deleted: re-analysis of data
    before it would read deleted samples as missing (app.jobs refuses such a period).

    Written in the transaction that deletes the chunks, so no reader sees a deletion without
    its mark, whether the run finished, was interrupted, or deleted part of a batch (its
    channels end up to a sample period apart).
    """

    __tablename__ = "retention_marks"

    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"), primary_key=True)
    deleted_through: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


# --- re-analysis: jobs and their per-vehicle tasks -------------------------------------------

class ReanalysisJob(Base):
    """A batch re-analysis of stored data (``app.jobs``), written under its own ``version``.

    ``version`` (``DETECTOR_VERSION + "+r<job_id>"``) labels the windows and faults it writes;
    when every task is done the job's vehicles switch to it in one transaction (their state rows'
    ``detector_version`` is the active version). ``vehicles``: the vehicle ids asked for (null:
    all); ``since``/``until`` bound the data time re-analysed; ``rebaseline``: learn the baseline
    again from ``since``. ``summary`` once done, ``error`` once failed. ``runner`` holds the
    job while it runs and renews ``heartbeat_at``; a lease older than the stale limit is the
    runner's death (:mod:`app.jobs.service`).
    """

    __tablename__ = "reanalysis_jobs"
    __table_args__ = (
        CheckConstraint("status IN ('queued', 'running', 'done', 'failed')", name="status"),
    )

    job_id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    status: Mapped[str] = mapped_column(String(8))
    version: Mapped[str | None] = mapped_column(String(32), unique=True)
    vehicles: Mapped[list | None] = mapped_column(JSON)
    since: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    until: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    rebaseline: Mapped[bool] = mapped_column(default=False)
    requested_by: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    finished_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    error: Mapped[str | None] = mapped_column(String(2000))
    summary: Mapped[dict | None] = mapped_column(JSON)
    runner: Mapped[str | None] = mapped_column(String(200))
    heartbeat_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)


class ReanalysisTask(Base):
    """One vehicle of a job: its detector state handed from one chunk of windows to the next.

    ``state``/``warm_start``/``analyzed_through`` are where the task stands (null before its first
    chunk); ``chunks`` rises with every chunk stored (a runner's result is stored only if it is
    still the count it read, so two runners never store a chunk twice). ``windows_total`` is
    planned when the job starts; ``windows``, ``opened``, ``resolved`` add up per chunk.
    """

    __tablename__ = "reanalysis_tasks"
    __table_args__ = (
        CheckConstraint("status IN ('pending', 'done')", name="status"),
    )

    job_id: Mapped[int] = mapped_column(
        ForeignKey("reanalysis_jobs.job_id", ondelete="CASCADE"), primary_key=True)
    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"), primary_key=True)
    status: Mapped[str] = mapped_column(String(8), default="pending")
    state: Mapped[dict | None] = mapped_column(JSON)
    warm_start: Mapped[dict | None] = mapped_column(JSON)
    analyzed_through: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    chunks: Mapped[int] = mapped_column(Integer, default=0)
    windows_total: Mapped[int] = mapped_column(Integer, default=0)
    windows: Mapped[int] = mapped_column(Integer, default=0)
    opened: Mapped[int] = mapped_column(Integer, default=0)
    resolved: Mapped[int] = mapped_column(Integer, default=0)
    cpu_s: Mapped[float] = mapped_column(Float, default=0.0)
    updated_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


# --- notifications and maintenance: webhooks, their outbox, silences, maintenance events ------

class Webhook(Base):
    """A receiver of fault notifications (``app.webhooks``): where, which events, the HMAC key.

    ``secret`` signs every delivery (HMAC-SHA256 of the body), so the service must hold it as
    given: it is never returned by the API. Ids are never reused.
    """

    __tablename__ = "webhooks"
    __table_args__ = ({"sqlite_autoincrement": True},)

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    url: Mapped[str] = mapped_column(String(2048))
    events: Mapped[list] = mapped_column(JSON)
    secret: Mapped[str] = mapped_column(String(256))
    created_by: Mapped[str | None] = mapped_column(String(200))
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


class WebhookDelivery(Base):
    """The outbox: one notification of one fault change to one webhook, written in the
    transaction of the change. ``id`` orders a vehicle's notifications.

    ``payload`` is the body without ``sent_at`` (added at each attempt). ``status``: ``pending``
    until ``delivered``, ``failed`` (retried for ``RIDEWATCH_WEBHOOK_RETRY_FOR_S`` in vain) or
    ``dropped`` (held by a silence for a fault resolved before it ended). ``held``: written while
    the vehicle was silenced. A deliverer claims a row by setting ``claimed_by`` and
    ``lease_until``; a lease that ran out (its deliverer died) may be taken over.
    """

    __tablename__ = "webhook_deliveries"
    __table_args__ = (
        CheckConstraint("status IN ('pending', 'delivered', 'failed', 'dropped')",
                        name="status"),
        Index(None, "status", "next_attempt_at"),
        Index(None, "webhook_id", "vehicle_id", "status"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"),
                                    primary_key=True, autoincrement=True)
    delivery_id: Mapped[uuid.UUID] = mapped_column(Uuid, unique=True)
    webhook_id: Mapped[int] = mapped_column(ForeignKey("webhooks.id", ondelete="CASCADE"))
    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"))
    fault_id: Mapped[uuid.UUID] = mapped_column(Uuid)
    event: Mapped[str] = mapped_column(String(32))
    payload: Mapped[dict] = mapped_column(JSON)
    held: Mapped[bool] = mapped_column(default=False)
    status: Mapped[str] = mapped_column(String(16), default="pending")
    attempts: Mapped[int] = mapped_column(Integer, default=0)
    next_attempt_at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    first_attempt_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    last_attempt_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    last_status_code: Mapped[int | None] = mapped_column(Integer)
    last_error: Mapped[str | None] = mapped_column(String(500))
    claimed_by: Mapped[str | None] = mapped_column(String(200))
    lease_until: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)
    created_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
    finished_at: Mapped[dt.datetime | None] = mapped_column(UTCDateTime)


class VehicleSilence(Base):
    """A vehicle's notifications held until ``until`` (a maintenance window); one row per
    vehicle. Faults are still recorded; what they would notify waits in the outbox."""

    __tablename__ = "vehicle_silences"

    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"), primary_key=True)
    until: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    note: Mapped[str | None] = mapped_column(String(2000))
    set_by: Mapped[str | None] = mapped_column(String(200))
    set_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


class MaintenanceEvent(Base):
    """Work done on a vehicle (``app.maintenance``): a tyre inflated, replaced or the tyres
    rotated, a damper or spring replaced, or other. ``at`` is when (UTC, comparable with data
    times); ``position`` is null for a rotation (every corner) or work on no corner."""

    __tablename__ = "maintenance_events"
    __table_args__ = (
        CheckConstraint("kind IN ('tyre_inflated', 'tyre_replaced', 'tyres_rotated', "
                        "'damper_replaced', 'spring_replaced', 'other')", name="kind"),
        Index(None, "vehicle_id", "at"),
        {"sqlite_autoincrement": True},
    )

    id: Mapped[int] = mapped_column(Integer, primary_key=True, autoincrement=True)
    vehicle_id: Mapped[str] = mapped_column(
        ForeignKey("vehicles.vehicle_id", ondelete="CASCADE"))
    kind: Mapped[str] = mapped_column(String(32))
    position: Mapped[str | None] = mapped_column(String(16))
    at: Mapped[dt.datetime] = mapped_column(UTCDateTime)
    note: Mapped[str | None] = mapped_column(String(2000))
    resolved_faults: Mapped[list] = mapped_column(JSON, default=list)
    recorded_by: Mapped[str | None] = mapped_column(String(200))
    recorded_at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)
