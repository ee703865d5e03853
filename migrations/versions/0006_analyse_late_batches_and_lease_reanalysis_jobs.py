"""analyse late batches; lease re-analysis jobs

The ledger's ``late`` status meant "arrived late, left for re-analysis", and retention deleted
such samples unused. It now means "arrived late, analysed in a run of its own". The rows of the
old meaning are taken out of the ledger and their vehicles' data queued for the worker (from
the earliest such batch), which analyses them as late batches.

Re-analysis jobs get a lease: ``runner`` and ``heartbeat_at``, renewed while the job runs, so a
job whose process died is seen as such and taken over.

Revision ID: 0006
Revises: 0005
Create Date: 2026-12-17 13:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0006'
down_revision = '0005'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.execute("""
        INSERT INTO analysis_work (vehicle_id, pending_from, pending_until, pending_batches,
                                   version, enqueued_at)
        SELECT b.vehicle_id, min(b.started_at), max(b.ended_at), count(*), 1, CURRENT_TIMESTAMP
        FROM analysed_batches AS ab JOIN batches AS b ON b.batch_id = ab.batch_id
        WHERE ab.status = 'late'
        GROUP BY b.vehicle_id
        ON CONFLICT (vehicle_id) DO UPDATE SET
            pending_from = CASE WHEN excluded.pending_from < analysis_work.pending_from
                                THEN excluded.pending_from ELSE analysis_work.pending_from END,
            pending_until = CASE WHEN excluded.pending_until > analysis_work.pending_until
                                 THEN excluded.pending_until ELSE analysis_work.pending_until END,
            pending_batches = analysis_work.pending_batches + excluded.pending_batches,
            version = analysis_work.version + 1
    """)
    op.execute("DELETE FROM analysed_batches WHERE status = 'late'")
    with op.batch_alter_table('reanalysis_jobs') as batch_op:
        batch_op.add_column(sa.Column('runner', sa.String(length=200), nullable=True))
        batch_op.add_column(sa.Column('heartbeat_at', sa.DateTime(timezone=True), nullable=True))


def downgrade() -> None:
    with op.batch_alter_table('reanalysis_jobs') as batch_op:
        batch_op.drop_column('heartbeat_at')
        batch_op.drop_column('runner')
