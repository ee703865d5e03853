"""Raw-data retention: delete stored samples (chunks) older than ``RIDEWATCH_RETENTION_DAYS``.

A chunk is deleted when its data ends before the cutoff (now - retention days) and the analysis
has used it: its batch is in the analysis ledger (``analysed_batches``, written in the same
transaction as the windows its data gave, late batches included). Data no analysis has used
(not reached yet, a batch that arrived late and waits for its step, one stamped ahead of the
clock) is kept however old it is. The analysis results (windows, faults, detector state) and
the batch rows (ids, fingerprints, sequence records: what makes a late retry of a deleted batch
still a duplicate, and what the coverage queries count) are kept; only the samples go. Deletes
run in transactions of at most ``chunk_limit`` rows, so uploads are never held up for long;
each records per vehicle the latest data end it deleted (``retention_marks``), the time before
which a re-analysis would read deleted samples, whether the run finishes or is interrupted with
a batch deleted in part (app.jobs refuses such periods).

The database gives the space back lazily: PostgreSQL's autovacuum makes it reusable (``VACUUM
FULL`` returns it to the OS, under an exclusive lock); SQLite reuses the freed pages and
``VACUUM`` shrinks the file.
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict
from sqlalchemy import case, delete, func, select

from app.core.db import Database, dialect_insert
from app.ingest.repository import SAMPLE_DTYPE
from app.models import AnalysedBatch, Chunk, RetentionMark, utcnow

#: Rows deleted per transaction.
CHUNK_LIMIT = 5000


class RetentionSettings(BaseSettings):
    """``RIDEWATCH_RETENTION_DAYS``: how long raw samples are kept (unset: for ever)."""

    model_config = SettingsConfigDict(env_prefix="RIDEWATCH_", extra="ignore")

    retention_days: float | None = Field(
        None, gt=0, description="Days of raw samples kept (by data time); analysis results "
                                "and batch records are kept for ever.")


@dataclass(frozen=True)
class RetentionReport:
    cutoff: dt.datetime
    chunks: int  #: chunks deleted (or that would be, on a dry run)
    samples: int
    dry_run: bool

    @property
    def sample_bytes(self) -> int:
        return self.samples * SAMPLE_DTYPE.itemsize


def _expired(cutoff: dt.datetime):
    """WHERE clause: the chunk ends before the cutoff and an analysis has used its batch."""
    used = select(AnalysedBatch.batch_id).where(AnalysedBatch.batch_id == Chunk.batch_id)
    return (Chunk.ended_at <= cutoff, used.exists())


def _mark(session, rows) -> None:
    """Raise each vehicle's mark to the latest data end among the chunks ``rows`` deletes."""
    through: dict[str, dt.datetime] = {}
    for r in rows:
        through[r.vehicle_id] = max(r.ended_at, through.get(r.vehicle_id, r.ended_at))
    table = RetentionMark.__table__
    stmt = dialect_insert(session, RetentionMark)
    session.execute(stmt.on_conflict_do_update(
        index_elements=[table.c.vehicle_id],
        set_={"deleted_through": case(
            (stmt.excluded.deleted_through > table.c.deleted_through,
             stmt.excluded.deleted_through), else_=table.c.deleted_through),
              "updated_at": stmt.excluded.updated_at}),
        [{"vehicle_id": v, "deleted_through": t, "updated_at": utcnow()}
         for v, t in sorted(through.items())])


def apply_retention(database: Database, days: float, *, dry_run: bool = False,
                    now: dt.datetime | None = None, chunk_limit: int = CHUNK_LIMIT
                    ) -> RetentionReport:
    """Delete (or on a dry run, count) the chunks that retention expires (module docstring)."""
    cutoff = (now or utcnow()) - dt.timedelta(days=days)
    where = _expired(cutoff)
    if dry_run:
        with database.read() as session:
            chunks, samples = session.execute(
                select(func.count(), func.coalesce(func.sum(Chunk.n_samples), 0))
                .where(*where)).one()
        return RetentionReport(cutoff, chunks, samples, dry_run=True)
    chunks = samples = 0
    while True:
        with database.write() as session:
            rows = session.execute(
                select(Chunk.id, Chunk.n_samples, Chunk.vehicle_id, Chunk.ended_at).where(*where)
                .order_by(Chunk.id).limit(chunk_limit)).all()
            if rows:
                _mark(session, rows)
                session.execute(delete(Chunk).where(Chunk.id.in_([r.id for r in rows])))
        chunks += len(rows)
        samples += sum(r.n_samples for r in rows)
        if len(rows) < chunk_limit:
            return RetentionReport(cutoff, chunks, samples, dry_run=False)
