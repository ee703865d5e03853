"""SQL of the dashboard: fleet overview, faults across the fleet, fault actions, trends, coverage.

The read queries are built as statements (``*_statement``), which the service executes and the
benchmark EXPLAINs.

Aggregation happens in SQL. Time buckets are integer arithmetic on epoch seconds
(:class:`epoch_s`, one expression per dialect), so the same statement groups by hour, day or
week on SQLite and PostgreSQL: ``bucket = origin + (t - origin) / width * width`` (integer
division; ``origin`` a Monday so that weeks start on Mondays).
"""

from __future__ import annotations

import datetime as dt
import uuid
from collections.abc import Sequence

from sqlalchemy import (
    BigInteger,
    ColumnElement,
    Select,
    and_,
    case,
    func,
    literal,
    or_,
    select,
    update,
)
from sqlalchemy.ext.compiler import compiles
from sqlalchemy.orm import Session
from sqlalchemy.sql.functions import FunctionElement

from app.analysis.repository import OPEN_STATUSES
from app.dashboard.models import FaultAction
from app.dashboard.schemas import TREND_QUANTITIES
from app.models import (
    AnalysisWindow,
    Batch,
    Credential,
    DetectorStateRecord,
    Fault,
    Vehicle,
    utcnow,
)
from detectors.vocabulary import FAULT_KIND_NAMES

#: Status precedence, also the "status" sort order (most urgent first).
STATUS_RANK = {"fault": 0, "no_recent_data": 1, "learning": 2, "ok": 3}
#: 1970-01-05T00:00Z, a Monday: the origin of the buckets, s since the epoch.
BUCKET_ORIGIN_S = 4 * 86400


class epoch_s(FunctionElement):
    """Whole seconds since 1970-01-01T00:00Z of a stored UTC timestamp (floor)."""

    type = BigInteger()
    inherit_cache = True


@compiles(epoch_s, "sqlite")
def _epoch_s_sqlite(element, compiler, **kw):
    return f"CAST(strftime('%s', {compiler.process(element.clauses, **kw)}) AS INTEGER)"


@compiles(epoch_s, "postgresql")
def _epoch_s_postgresql(element, compiler, **kw):
    return f"CAST(floor(extract(epoch FROM {compiler.process(element.clauses, **kw)})) AS BIGINT)"


def bucket_s(column, width_s: int) -> ColumnElement[int]:
    """Start of the ``width_s`` bucket holding ``column``, s since the epoch."""
    return (literal(BUCKET_ORIGIN_S) + (epoch_s(column) - BUCKET_ORIGIN_S) // width_s * width_s
            ).cast(BigInteger)


def _of_active_version(version_column, vehicle_column) -> ColumnElement[bool]:
    """Rows of their vehicle's active version (its detector state's; app.jobs switches it)."""
    active = (select(DetectorStateRecord.detector_version)
              .where(DetectorStateRecord.vehicle_id == vehicle_column).scalar_subquery())
    return version_column == active


# --- fleet overview --------------------------------------------------------------------------

def _fleet_subquery(now: dt.datetime, stale_after_s: float):
    """One row per vehicle: its counts, times and status (the status a CASE on the row)."""
    open_counts = (select(Fault.vehicle_id, func.count().label("n"),
                          *[func.sum(case((Fault.kind == k, 1), else_=0)).label(k)
                            for k in FAULT_KIND_NAMES])
                   .where(Fault.status.in_(OPEN_STATUSES),
                          _of_active_version(Fault.detector_version, Fault.vehicle_id))
                   .group_by(Fault.vehicle_id)
                   .subquery("open_counts"))
    last_data = (select(func.max(Batch.ended_at)).where(Batch.vehicle_id == Vehicle.vehicle_id)
                 .correlate(Vehicle).scalar_subquery())
    last_received = (select(Batch.received_at).where(Batch.vehicle_id == Vehicle.vehicle_id)
                     .order_by(Batch.ended_at.desc()).limit(1)
                     .correlate(Vehicle).scalar_subquery())
    inner = (select(Vehicle.vehicle_id, Vehicle.profile,
                    last_data.label("last_data_at"), last_received.label("last_received_at"),
                    DetectorStateRecord.analyzed_through,
                    func.coalesce(DetectorStateRecord.baseline_status, "learning")
                    .label("baseline_status"),
                    func.coalesce(open_counts.c.n, 0).label("open_faults"),
                    *[func.coalesce(open_counts.c[k], 0).label(k) for k in FAULT_KIND_NAMES])
             .outerjoin(DetectorStateRecord,
                        DetectorStateRecord.vehicle_id == Vehicle.vehicle_id)
             .outerjoin(open_counts, open_counts.c.vehicle_id == Vehicle.vehicle_id)
             .subquery("fleet_inner"))
    stale_before = now - dt.timedelta(seconds=stale_after_s)
    status = case((inner.c.open_faults > 0, "fault"),
                  (or_(inner.c.last_data_at.is_(None), inner.c.last_data_at < stale_before),
                   "no_recent_data"),
                  (inner.c.baseline_status != "ready", "learning"), else_="ok")
    return select(inner, status.label("status")).subquery("fleet")


def _sort_key(fleet, sort: str) -> ColumnElement:
    if sort == "status":
        return case(*[(fleet.c.status == s, r) for s, r in STATUS_RANK.items()])
    if sort == "last_data_at":
        return func.coalesce(epoch_s(fleet.c.last_data_at), -1)
    return fleet.c[sort]


def fleet_statement(now: dt.datetime, stale_after_s: float, status: str | None,
                    prefix: str | None, sort: str, descending: bool, limit: int,
                    after: tuple[object, str] | None) -> Select:
    """Vehicles with status, counts and times, ordered by (sort key, vehicle_id), keyset-paged.

    ``after``: (sort key, vehicle_id) of the previous page's last row. Rows carry ``sort_key``.
    """
    f = _fleet_subquery(now, stale_after_s)
    key = _sort_key(f, sort).label("sort_key")
    where = []
    if status is not None:
        where.append(f.c.status == status)
    if prefix:
        where.append(f.c.vehicle_id.startswith(prefix, autoescape=True))
    if after is not None:
        value, vehicle_id = after
        beyond = (lambda a, b: a < b) if descending else (lambda a, b: a > b)
        if sort == "vehicle_id":
            where.append(beyond(f.c.vehicle_id, vehicle_id))
        else:
            where.append(or_(beyond(key, value), and_(key == value,
                                                      beyond(f.c.vehicle_id, vehicle_id))))
    order = [key.desc(), f.c.vehicle_id.desc()] if descending else [key, f.c.vehicle_id]
    return select(f, key).where(*where).order_by(*order).limit(limit)


def fleet_status_counts(session: Session, now: dt.datetime, stale_after_s: float) -> dict[str, int]:
    f = _fleet_subquery(now, stale_after_s)
    rows = session.execute(select(f.c.status, func.count()).group_by(f.c.status))
    return {s: 0 for s in STATUS_RANK} | {s: n for s, n in rows}


# --- faults across the fleet -----------------------------------------------------------------

def faults_statement(*, vehicle_id: str | None, status: str | Sequence[str] | None,
                     kind: str | None,
                     position: str | None, detected_from: dt.datetime | None,
                     detected_to: dt.datetime | None, limit: int,
                     after: tuple[dt.datetime, uuid.UUID] | None) -> Select:
    """Newest first by (detected_at, fault_id); ``detected_from`` inclusive, ``detected_to`` not;
    ``status`` one or several.

    Only each vehicle's active version: a re-analysis's new faults replace the old ones at its
    switch-over (older versions stay in the table until pruned)."""
    where = [_of_active_version(Fault.detector_version, Fault.vehicle_id)]
    if status is not None:
        where.append(Fault.status.in_([status] if isinstance(status, str) else status))
    for column, value in ((Fault.vehicle_id, vehicle_id), (Fault.kind, kind),
                          (Fault.position, position)):
        if value is not None:
            where.append(column == value)
    if detected_from is not None:
        where.append(Fault.detected_at >= detected_from)
    if detected_to is not None:
        where.append(Fault.detected_at < detected_to)
    if after is not None:
        at, fault_id = after
        where.append(or_(Fault.detected_at < at,
                         and_(Fault.detected_at == at, Fault.fault_id < fault_id)))
    return (select(Fault).where(*where)
            .order_by(Fault.detected_at.desc(), Fault.fault_id.desc()).limit(limit))


def get_fault(session: Session, fault_id: uuid.UUID) -> Fault | None:
    return session.get(Fault, fault_id)


def set_fault_status(session: Session, fault_id: uuid.UUID, from_statuses: Sequence[str],
                     values: dict) -> bool:
    """Move a fault on if its status is one of ``from_statuses`` (the database decides)."""
    result = session.execute(update(Fault).where(Fault.fault_id == fault_id,
                                                 Fault.status.in_(from_statuses))
                             .values(updated_at=utcnow(), **values))
    return result.rowcount == 1


def record_action(session: Session, fault_id: uuid.UUID, action: str, actor: str,
                  note: str | None, at: dt.datetime) -> None:
    session.add(FaultAction(fault_id=fault_id, action=action, actor=actor, note=note, at=at))
    session.flush()


def fault_actions(session: Session, fault_id: uuid.UUID) -> list[FaultAction]:
    return list(session.scalars(select(FaultAction).where(FaultAction.fault_id == fault_id)
                                .order_by(FaultAction.at, FaultAction.id)))


def credential_label(session: Session, credential_id: int) -> str | None:
    return session.execute(select(Credential.label).where(Credential.id == credential_id)
                           ).scalar_one_or_none()


# --- trends and coverage ---------------------------------------------------------------------

def trend_statement(vehicle_id: str, position: str, detector_version: str, width_s: int,
                    since: dt.datetime, until: dt.datetime) -> Select:
    """Per bucket: windows, usable windows, mean and mean std of each quantity (usable only:
    unusable windows carry NULLs, which AVG skips). Served by the windows' unique key."""
    w = AnalysisWindow
    bucket = bucket_s(w.started_at, width_s).label("bucket_s")
    means = [func.avg(getattr(w, q)).label(q) for q in TREND_QUANTITIES]
    stds = [func.avg(getattr(w, f"{q}_std")).label(f"{q}_std") for q in TREND_QUANTITIES]
    return (select(bucket, func.count().label("windows"),
               func.sum(case((w.usable.is_(True), 1), else_=0)).label("usable_windows"),
               *means, *stds)
        .where(w.vehicle_id == vehicle_id, w.position == position,
               w.started_at >= since, w.started_at < until,
               w.detector_version == detector_version)
            .group_by(bucket).order_by(bucket))


def coverage_statement(vehicle_id: str, since: dt.datetime, until: dt.datetime) -> Select:
    """Per UTC day of data: batches, samples, sequence gaps, late batches, first/last data time."""
    day = bucket_s(Batch.started_at, 86400).label("day_s")
    return (select(day, func.count().label("batches"),
               func.coalesce(func.sum(Batch.n_samples), 0).label("samples"),
               func.coalesce(func.sum(Batch.gap_before), 0).label("sequence_gaps"),
               func.sum(case((Batch.gap_before > 0, 1), else_=0)).label("gap_events"),
               func.sum(case((Batch.late.is_(True), 1), else_=0)).label("late_batches"),
               func.min(Batch.started_at).label("first_data_at"),
               func.max(Batch.ended_at).label("last_data_at"))
        .where(Batch.vehicle_id == vehicle_id, Batch.started_at >= since,
               Batch.started_at < until)
            .group_by(day).order_by(day))



# --- windows ---------------------------------------------------------------------------------

def corner_windows_statement(vehicle_id: str, position: str, detector_version: str,
                             since: dt.datetime, until: dt.datetime, limit: int) -> Select:
    """A corner's windows of the version starting in [since, until), newest first (the
    windows' unique key)."""
    w = AnalysisWindow
    return (select(w).where(w.vehicle_id == vehicle_id, w.position == position,
                            w.detector_version == detector_version, w.started_at >= since,
                            w.started_at < until)
            .order_by(w.started_at.desc()).limit(limit))


def get_window(session: Session, vehicle_id: str, position: str, started_at: dt.datetime,
               detector_version: str) -> AnalysisWindow | None:
    return session.scalars(select(AnalysisWindow).where(
        AnalysisWindow.vehicle_id == vehicle_id, AnalysisWindow.position == position,
        AnalysisWindow.started_at == started_at,
        AnalysisWindow.detector_version == detector_version)).first()


def window_extent_statement(vehicle_id: str, position: str, detector_version: str,
                            since: dt.datetime, until: dt.datetime) -> Select:
    """(first, last) start of the corner's windows of the version in [since, until)."""
    w = AnalysisWindow
    return select(func.min(w.started_at), func.max(w.started_at)).where(
        w.vehicle_id == vehicle_id, w.position == position,
        w.detector_version == detector_version, w.started_at >= since, w.started_at < until)
