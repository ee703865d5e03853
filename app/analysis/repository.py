"""SQL of the analysis: detector state, windows, faults, the batch ledger, the read-back queries."""

from __future__ import annotations

import collections
import datetime as dt
import uuid
from collections.abc import Sequence

from sqlalchemy import and_, case, func, or_, select, true, update
from sqlalchemy.orm import Session

from app.analysis.assembly import BatchSpan, WindowSpan
from app.analysis.rows import FaultRow, WindowRow
from app.core.db import dialect_insert
from app.ingest.repository import MAX_CHUNK_S
from app.models import (
    AnalysedBatch,
    AnalysisWindow,
    AnalysisWindowCount,
    Batch,
    Chunk,
    DetectorStateRecord,
    Fault,
    Node,
    utcnow,
)
from detectors.vocabulary import FAULT_PARAMETERS
from detectors.windows import UNJUDGED

OPEN_STATUSES = ("open", "acknowledged")


def get_state(session: Session, vehicle_id: str, lock: bool = False
              ) -> DetectorStateRecord | None:
    """The vehicle's state row; ``lock``: held until commit (PostgreSQL), so that a change
    made from it cannot be overtaken by a worker's step."""
    return session.get(DetectorStateRecord, vehicle_id, with_for_update=lock or None,
                       populate_existing=lock)


def lock_states(session: Session, vehicle_ids: Sequence[str] | None) -> None:
    """Hold the state rows of ``vehicle_ids`` (None: every vehicle's) until commit
    (PostgreSQL; SQLite serialises writers): a change that checks for what another holds them
    to do (a calibration and a re-analysis job, :mod:`app.vehicles.calibrations`) waits for it
    to commit and then sees it."""
    stmt = select(DetectorStateRecord.vehicle_id).with_for_update()
    if vehicle_ids is not None:
        stmt = stmt.where(DetectorStateRecord.vehicle_id.in_(list(vehicle_ids)))
    session.execute(stmt.order_by(DetectorStateRecord.vehicle_id)).all()


def active_version(session: Session, vehicle_id: str) -> str | None:
    """The version the vehicle's results are read and written under: its state row's
    ``detector_version`` (None before any analysis). Re-analysis switches it (app.jobs)."""
    return session.execute(select(DetectorStateRecord.detector_version).where(
        DetectorStateRecord.vehicle_id == vehicle_id)).scalar_one_or_none()


def _of_version(column, version: str | None):
    """``column = version``; no condition when None (a vehicle not analysed yet)."""
    return true() if version is None else column == version


def save_state(session: Session, vehicle_id: str, expected_revision: int | None,
               values: dict) -> bool:
    """Write the vehicle's state if its revision is still ``expected_revision`` (None: no row yet).

    The database decides: an UPDATE guarded by the revision, or an INSERT that conflicts on the
    primary key. False means another writer got there first (nothing written).
    """
    table = DetectorStateRecord.__table__
    if expected_revision is None:
        stmt = (dialect_insert(session, DetectorStateRecord)
                .values(vehicle_id=vehicle_id, revision=1, updated_at=utcnow(), **values)
                .on_conflict_do_nothing(index_elements=[table.c.vehicle_id])
                .returning(table.c.vehicle_id))
    else:
        stmt = (update(table).where(table.c.vehicle_id == vehicle_id,
                                    table.c.revision == expected_revision)
                .values(revision=expected_revision + 1, updated_at=utcnow(), **values)
                .returning(table.c.vehicle_id))
    return session.execute(stmt).first() is not None


def corner_channels(session: Session, vehicle_id: str) -> list[tuple[str, str | None]]:
    """(sensor, position) of the vehicle's registered nodes, speed first."""
    rows = session.execute(select(Node.sensor, Node.position)
                           .where(Node.vehicle_id == vehicle_id)
                           .order_by(Node.position.is_not(None), Node.position, Node.sensor))
    return [tuple(r) for r in rows]


def batch_spans_after(session: Session, vehicle_id: str, cursor: dt.datetime | None,
                      horizon: dt.datetime) -> list[BatchSpan]:
    """The vehicle's batches ending after ``cursor`` (all if None) and starting by ``horizon``,
    by data start.

    ``horizon`` is the server's clock: a batch stamped ahead of it (a gateway clock gone wrong,
    stored before uploads were checked against the clock) waits until the clock reaches it,
    so it can neither end the runs of real data as a final gap nor carry the cursor past them.
    """
    where = [Batch.vehicle_id == vehicle_id, Batch.started_at <= horizon]
    if cursor is not None:
        where += [Batch.started_at >= cursor - dt.timedelta(seconds=MAX_CHUNK_S),
                  Batch.ended_at > cursor]
    rows = session.execute(select(Batch.batch_id, Batch.started_at, Batch.ended_at)
                           .where(*where).order_by(Batch.started_at, Batch.batch_id))
    return [BatchSpan(*r) for r in rows]


def unaccounted_batches_before(session: Session, vehicle_id: str, cursor: dt.datetime,
                               since: dt.datetime) -> list[BatchSpan]:
    """Batches with data after ``since`` ending by ``cursor`` and not in the ledger, by data
    start: they arrived after that data time was analysed (late), or no judged window has used
    them yet."""
    rows = session.execute(
        select(Batch.batch_id, Batch.started_at, Batch.ended_at)
        .outerjoin(AnalysedBatch, AnalysedBatch.batch_id == Batch.batch_id)
        .where(Batch.vehicle_id == vehicle_id, Batch.ended_at > since,
               Batch.ended_at <= cursor, AnalysedBatch.batch_id.is_(None))
        .order_by(Batch.started_at, Batch.batch_id))
    return [BatchSpan(*r) for r in rows]


def carried_corners(session: Session, batch_ids: Sequence[uuid.UUID]
                    ) -> dict[uuid.UUID, frozenset[str]]:
    """batch_id -> the corners whose accelerometer or DTPS chunks the batch carries (a
    speed-only batch carries none)."""
    corners: dict[uuid.UUID, set[str]] = {}
    for batch_id, position in session.execute(
            select(Chunk.batch_id, Chunk.position).distinct()
            .where(Chunk.batch_id.in_(list(batch_ids)), Chunk.position.is_not(None))):
        corners.setdefault(batch_id, set()).add(position)
    return {b: frozenset(p) for b, p in corners.items()}


def judged_windows(session: Session, vehicle_id: str, version: str, start: dt.datetime,
                   end: dt.datetime) -> list[WindowSpan]:
    """The vehicle's judged windows of ``version`` (reason not in ``UNJUDGED``) overlapping
    [start, end)."""
    w = AnalysisWindow
    rows = session.execute(
        select(w.position, w.started_at, w.ended_at)
        .where(w.vehicle_id == vehicle_id, w.detector_version == version,
               w.reason.not_in(UNJUDGED), w.started_at < end, w.ended_at > start))
    return [WindowSpan(*r) for r in rows]


def record_batches(session: Session, vehicle_id: str, batch_ids: Sequence[uuid.UUID],
                   status: str) -> None:
    if batch_ids:
        stmt = dialect_insert(session, AnalysedBatch).on_conflict_do_nothing(
            index_elements=[AnalysedBatch.__table__.c.batch_id])
        session.execute(stmt, [{"batch_id": b, "vehicle_id": vehicle_id, "status": status,
                                "recorded_at": utcnow()} for b in batch_ids])


def late_batch_count(session: Session, vehicle_id: str) -> int:
    return session.execute(select(func.count()).select_from(AnalysedBatch).where(
        AnalysedBatch.vehicle_id == vehicle_id, AnalysedBatch.status == "late")).scalar_one()


def upsert_windows(session: Session, rows: Sequence[WindowRow]) -> None:
    """Insert window rows. A judged one replaces a row stored under the same key (late data
    completing a ``dropout`` window; a re-analysis chunk redone); an ``UNJUDGED`` one (data
    missing) never replaces a stored row, which the data it lacked may have judged."""
    table = AnalysisWindow.__table__
    keys = ("vehicle_id", "position", "started_at", "detector_version")
    judged = [r.values() for r in rows if r.judged]
    unjudged = [r.values() for r in rows if not r.judged]
    stmt = dialect_insert(session, AnalysisWindow)
    if judged:
        session.execute(stmt.on_conflict_do_update(
            index_elements=[table.c[k] for k in keys],
            set_={c.name: stmt.excluded[c.name] for c in table.columns
                  if c.name not in keys and c.name != "id"}), judged)
    if unjudged:
        session.execute(stmt.on_conflict_do_nothing(
            index_elements=[table.c[k] for k in keys]), unjudged)


def count_windows(session: Session, rows: Sequence[WindowRow]) -> None:
    """Raise each vehicle's per-reason window counters by ``rows``, the windows the online
    analysis judged in a step (an unjudged one that a stored row pre-empts included: it was
    analysed); a re-analysis, which writes the history again under its own version, counts
    none."""
    counts = collections.Counter((r.vehicle_id, r.reason) for r in rows)
    if not counts:
        return
    stmt = dialect_insert(session, AnalysisWindowCount)
    session.execute(stmt.on_conflict_do_update(
        index_elements=[AnalysisWindowCount.vehicle_id, AnalysisWindowCount.reason],
        set_={"windows": AnalysisWindowCount.windows + stmt.excluded.windows}),
        [{"vehicle_id": vehicle_id, "reason": reason, "windows": n}
         for (vehicle_id, reason), n in sorted(counts.items())])


def upsert_faults(session: Session, rows: Sequence[FaultRow]) -> None:
    """Insert faults or update them by (vehicle, key, version): estimate, evidence and its
    reference always; status only on resolution (an acknowledged fault stays acknowledged
    while open)."""
    table = Fault.__table__
    for row in rows:
        stmt = dialect_insert(session, Fault).values(**row.values())
        new = stmt.excluded
        session.execute(stmt.on_conflict_do_update(
            index_elements=[table.c.vehicle_id, table.c.fault_key, table.c.detector_version],
            set_={"estimate": new.estimate, "evidence": new.evidence,
                  "reference": new.reference,
                  "resolved_at": new.resolved_at, "resolution": new.resolution,
                  "updated_at": new.updated_at,
                  "status": case((new.status == "resolved", new.status),
                                 else_=table.c.status)}))


def resolve_open_faults(session: Session, vehicle_id: str, resolved_at: dt.datetime | None,
                        resolution: str) -> list[uuid.UUID]:
    """Resolve the vehicle's open faults; their ids, oldest detection first."""
    rows = session.execute(
        update(Fault).where(Fault.vehicle_id == vehicle_id, Fault.status.in_(OPEN_STATUSES))
        .values(status="resolved", resolved_at=resolved_at, resolution=resolution,
                updated_at=utcnow()).returning(Fault.fault_id, Fault.detected_at))
    return [fault_id for fault_id, _ in sorted(rows, key=lambda r: r[1])]


def faults_by_id(session: Session, fault_ids) -> list[Fault]:
    """The faults as stored now (refreshing any the session holds: they may have just been
    updated by a statement of its own)."""
    return list(session.scalars(select(Fault).where(Fault.fault_id.in_(list(fault_ids)))
                                .execution_options(populate_existing=True)))


def open_faults(session: Session, vehicle_id: str, version: str | None = None) -> list[Fault]:
    return list(session.scalars(select(Fault).where(
        Fault.vehicle_id == vehicle_id, Fault.status.in_(OPEN_STATUSES),
        _of_version(Fault.detector_version, version))
        .order_by(Fault.detected_at.desc())))


def list_faults(session: Session, vehicle_id: str, status: str | None, limit: int,
                after: tuple[dt.datetime, uuid.UUID] | None,
                version: str | None = None) -> list[Fault]:
    """Newest first by (detected_at, fault_id); ``after``: the last item of the previous page;
    ``version``: of that version only (None: any)."""
    where = [Fault.vehicle_id == vehicle_id, _of_version(Fault.detector_version, version)]
    if status is not None:
        where.append(Fault.status == status)
    if after is not None:
        at, fault_id = after
        where.append(or_(Fault.detected_at < at,
                         and_(Fault.detected_at == at, Fault.fault_id < fault_id)))
    return list(session.scalars(select(Fault).where(*where)
                                .order_by(Fault.detected_at.desc(), Fault.fault_id.desc())
                                .limit(limit)))


def latest_window(session: Session, vehicle_id: str, position: str,
                  detector_version: str | None, usable_only: bool) -> AnalysisWindow | None:
    """The corner's latest window of the version (None: any; served by the windows' unique key)."""
    where = [AnalysisWindow.vehicle_id == vehicle_id, AnalysisWindow.position == position,
             _of_version(AnalysisWindow.detector_version, detector_version)]
    if usable_only:
        where.append(AnalysisWindow.usable.is_(True))
    return session.scalars(select(AnalysisWindow).where(*where)
                           .order_by(AnalysisWindow.started_at.desc()).limit(1)).first()


def trend_windows(session: Session, vehicle_id: str, position: str, detector_version: str | None,
                  since: dt.datetime, limit: int) -> list[tuple]:
    """The corner's latest ``limit`` usable windows starting at or after ``since``, newest
    first: rows of ended_at and each fault parameter's ratio column and its std."""
    w = AnalysisWindow
    ratios = [getattr(w, column) for p in FAULT_PARAMETERS
              for column in (p.ratio_column, p.ratio_std_column)]
    return list(session.execute(
        select(w.ended_at, *ratios)
        .where(w.vehicle_id == vehicle_id, w.position == position, w.usable.is_(True),
               _of_version(w.detector_version, detector_version), w.started_at >= since)
        .order_by(w.started_at.desc()).limit(limit)))


def window_starts(session: Session, vehicle_id: str) -> list[tuple[str, dt.datetime, str]]:
    """(position, started_at, analysed_by) of every stored window, in order (tests, re-analysis)."""
    return [tuple(r) for r in session.execute(
        select(AnalysisWindow.position, AnalysisWindow.started_at, AnalysisWindow.analysed_by)
        .where(AnalysisWindow.vehicle_id == vehicle_id)
        .order_by(AnalysisWindow.position, AnalysisWindow.started_at))]

