"""SQL of re-analysis: jobs, tasks, the switch of the vehicles' active version, pruning."""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence

from sqlalchemy import and_, delete, func, literal, or_, select, union_all, update
from sqlalchemy.orm import Session

from app.core.db import dialect_insert
from app.models import (
    AnalysedBatch,
    AnalysisWindow,
    Batch,
    DetectorStateRecord,
    Fault,
    ReanalysisJob,
    ReanalysisTask,
    RetentionMark,
    utcnow,
)

UNFINISHED = ("queued", "running", "failed")


def insert_job(session: Session, version_of, **values) -> ReanalysisJob:
    """A new queued job; ``version_of(job_id)`` names its version."""
    job = ReanalysisJob(status="queued", created_at=utcnow(), **values)
    session.add(job)
    session.flush()
    job.version = version_of(job.job_id)
    session.flush()
    return job


def get_job(session: Session, job_id: int) -> ReanalysisJob | None:
    return session.get(ReanalysisJob, job_id)


def unfinished_jobs(session: Session) -> list[ReanalysisJob]:
    return list(session.scalars(select(ReanalysisJob).where(
        ReanalysisJob.status.in_(UNFINISHED)).order_by(ReanalysisJob.job_id)))


def update_job(session: Session, job_id: int, held_by: str | None = None, **values) -> None:
    """Set ``values`` on the job; with ``held_by``, unless another runner holds it running."""
    where = [ReanalysisJob.job_id == job_id]
    if held_by is not None:
        where.append(or_(ReanalysisJob.status != "running", ReanalysisJob.runner == held_by))
    session.execute(update(ReanalysisJob).where(*where).values(**values))


def _lease_expired(stale_before: dt.datetime):
    """The job is running under a lease not renewed since ``stale_before`` (or never)."""
    return and_(ReanalysisJob.status == "running",
                or_(ReanalysisJob.heartbeat_at.is_(None),
                    ReanalysisJob.heartbeat_at < stale_before))


def claim_job(session: Session, job_id: int, runner: str, stale_before: dt.datetime) -> bool:
    """Take the job to run it: queued, failed, or running under an expired lease (its runner
    died). One guarded UPDATE, so two runners never both hold it; False: held by another."""
    now = utcnow()
    j = ReanalysisJob
    row = session.execute(
        update(j).where(j.job_id == job_id,
                        or_(j.status.in_(("queued", "failed")), _lease_expired(stale_before)))
        .values(status="running", runner=runner, heartbeat_at=now, error=None, finished_at=None,
                started_at=func.coalesce(j.started_at, now))
        .returning(j.job_id)).first()
    return row is not None


def renew_lease(session: Session, job_id: int, runner: str) -> bool:
    """Renew the lease if ``runner`` still holds the running job; False: it does not (its lease
    expired and another runner took the job over). The row stays locked (PostgreSQL) or the
    database write-locked (SQLite) to the end of the transaction, so what the runner writes
    in it, the switch-over included, cannot interleave with another runner's claim."""
    row = session.execute(update(ReanalysisJob).where(
        ReanalysisJob.job_id == job_id, ReanalysisJob.runner == runner,
        ReanalysisJob.status == "running").values(heartbeat_at=utcnow())
        .returning(ReanalysisJob.job_id)).first()
    return row is not None


def orphaned_jobs(session: Session, stale_before: dt.datetime) -> list[int]:
    """Running jobs whose lease expired: their runner died."""
    return list(session.scalars(select(ReanalysisJob.job_id).where(_lease_expired(stale_before))
                                .order_by(ReanalysisJob.job_id)))


def vehicles_with_data(session: Session) -> list[str]:
    return list(session.scalars(select(Batch.vehicle_id).distinct().order_by(Batch.vehicle_id)))


def insert_tasks(session: Session, rows: list[dict]) -> None:
    """The job's tasks; one that exists already (a resumed job) is left as it is."""
    if rows:
        table = ReanalysisTask.__table__
        session.execute(dialect_insert(session, ReanalysisTask).on_conflict_do_nothing(
            index_elements=[table.c.job_id, table.c.vehicle_id]), rows)


def get_task(session: Session, job_id: int, vehicle_id: str) -> ReanalysisTask | None:
    return session.get(ReanalysisTask, (job_id, vehicle_id))


def tasks(session: Session, job_id: int) -> list[ReanalysisTask]:
    return list(session.scalars(select(ReanalysisTask).where(ReanalysisTask.job_id == job_id)
                                .order_by(ReanalysisTask.vehicle_id)))


def store_chunk(session: Session, job_id: int, vehicle_id: str, expected_chunks: int,
                values: dict, windows: int, opened: int, resolved: int, cpu_s: float) -> bool:
    """Hand the task's state on by one chunk, if its chunk count is still ``expected_chunks``
    (False: another runner stored this chunk first; nothing written)."""
    t = ReanalysisTask.__table__
    row = session.execute(
        update(t).where(t.c.job_id == job_id, t.c.vehicle_id == vehicle_id,
                        t.c.chunks == expected_chunks)
        .values(chunks=expected_chunks + 1, windows=t.c.windows + windows,
                opened=t.c.opened + opened, resolved=t.c.resolved + resolved,
                cpu_s=t.c.cpu_s + cpu_s, updated_at=utcnow(), **values)
        .returning(t.c.job_id)).first()
    return row is not None


def progress(session: Session, job_id: int) -> tuple[int, int, int, int, float]:
    """(vehicles done, vehicles, windows done, windows planned, CPU s) of a job's tasks."""
    t = ReanalysisTask
    row = session.execute(select(
        func.count().filter(t.status == "done"), func.count(),
        func.coalesce(func.sum(t.windows), 0), func.coalesce(func.sum(t.windows_total), 0),
        func.coalesce(func.sum(t.cpu_s), 0.0)).where(t.job_id == job_id)).one()
    return tuple(row)


def switch_state(session: Session, vehicle_id: str, values: dict) -> None:
    """Make ``values`` (with the job's ``detector_version``) the vehicle's detector state.

    Unconditional, and the revision rises: an online worker step computed on the old state
    is dropped (its guarded write finds another revision) and redone on this one.
    """
    table = DetectorStateRecord.__table__
    stmt = dialect_insert(session, DetectorStateRecord).values(
        vehicle_id=vehicle_id, revision=1, updated_at=utcnow(), **values)
    session.execute(stmt.on_conflict_do_update(
        index_elements=[table.c.vehicle_id],
        set_={**{k: stmt.excluded[k] for k in values}, "updated_at": stmt.excluded.updated_at,
              "revision": table.c.revision + 1}))


def carry_acknowledgements(session: Session, vehicle_id: str, old_version: str,
                           new_version: str) -> None:
    """Open faults of the new version that an operator acknowledged under the old one (same
    detector key) stay acknowledged, by the same person at the same time."""
    old = Fault.__table__.alias("old")
    new = Fault.__table__
    same = (select(old.c[c]).where(old.c.vehicle_id == vehicle_id,
                                   old.c.fault_key == new.c.fault_key,
                                   old.c.detector_version == old_version,
                                   old.c.acknowledged_at.is_not(None)).scalar_subquery()
            for c in ("acknowledged_by", "acknowledged_at"))
    by, at = same
    session.execute(update(new).where(
        new.c.vehicle_id == vehicle_id, new.c.detector_version == new_version,
        new.c.status == "open", at.is_not(None))
        .values(status="acknowledged", acknowledged_by=by, acknowledged_at=at))


def expired_through(session: Session, vehicle_id: str, since: dt.datetime | None
                    ) -> dt.datetime | None:
    """The data time through which retention deleted the vehicle's samples (its mark), if a
    period from ``since`` (None: from the first data) starts before it; else None."""
    mark = session.get(RetentionMark, vehicle_id)
    if mark is None or (since is not None and since >= mark.deleted_through):
        return None
    return mark.deleted_through


def data_end(session: Session, vehicle_id: str) -> dt.datetime | None:
    return session.execute(select(func.max(Batch.ended_at))
                           .where(Batch.vehicle_id == vehicle_id)).scalar_one()


def account_batches(session: Session, vehicle_id: str, since: dt.datetime | None,
                    through: dt.datetime, received_by: dt.datetime) -> None:
    """Record in the analysis ledger, as analysed, the vehicle's batches the job read: stored by
    ``received_by`` (the job's start), data in [since, through). Late ones become analysed."""
    where = [Batch.vehicle_id == vehicle_id, Batch.ended_at <= through,
             Batch.received_at <= received_by]
    if since is not None:
        where.append(Batch.started_at >= since)
    read = select(Batch.batch_id).where(*where)
    session.execute(update(AnalysedBatch).where(AnalysedBatch.batch_id.in_(read))
                    .values(status="analysed", recorded_at=utcnow()))
    columns = ["batch_id", "vehicle_id", "status", "recorded_at"]
    session.execute(dialect_insert(session, AnalysedBatch).from_select(
        columns, select(Batch.batch_id, Batch.vehicle_id, literal("analysed"),
                        literal(utcnow(), AnalysedBatch.recorded_at.type)).where(*where))
        .on_conflict_do_nothing(index_elements=[AnalysedBatch.__table__.c.batch_id]))


def _unprunable(vehicle_id_column):
    """Versions kept: the vehicle's active one and those of unfinished jobs."""
    active = (select(DetectorStateRecord.detector_version)
              .where(DetectorStateRecord.vehicle_id == vehicle_id_column).scalar_subquery())
    return active, select(ReanalysisJob.version).where(ReanalysisJob.status.in_(UNFINISHED))


def prune(session: Session, vehicle_ids: Sequence[str] | None) -> tuple[int, int]:
    """Delete the windows and faults of versions no longer active (nor of an unfinished job)
    of vehicles that have an active version; (windows, faults) deleted."""
    counts = []
    for model in (AnalysisWindow, Fault):
        active, running = _unprunable(model.vehicle_id)
        where = [model.detector_version != active, model.detector_version.not_in(running)]
        if vehicle_ids is not None:
            where.append(model.vehicle_id.in_(vehicle_ids))
        counts.append(session.execute(delete(model).where(*where)).rowcount)
    return counts[0], counts[1]


def version_counts(session: Session, vehicle_ids: Sequence[str] | None
                   ) -> list[tuple[str, str, int, int, bool]]:
    """(vehicle, version, windows, faults, active) of every stored version, by vehicle."""
    parts = []
    for model, is_window in ((AnalysisWindow, 1), (Fault, 0)):
        q = select(model.vehicle_id.label("v"), model.detector_version.label("ver"),
                   literal(is_window).label("w"))
        if vehicle_ids is not None:
            q = q.where(model.vehicle_id.in_(vehicle_ids))
        parts.append(q)
    rows = union_all(*parts).subquery()
    active = dict(session.execute(select(DetectorStateRecord.vehicle_id,
                                         DetectorStateRecord.detector_version)).all())
    result = session.execute(
        select(rows.c.v, rows.c.ver, func.sum(rows.c.w), func.count())
        .group_by(rows.c.v, rows.c.ver).order_by(rows.c.v, rows.c.ver))
    return [(v, ver, int(w), int(n - w), active.get(v) == ver) for v, ver, w, n in result]
