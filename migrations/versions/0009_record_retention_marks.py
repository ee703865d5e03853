"""record per vehicle the data time through which retention deleted raw samples

Re-analysis refuses a period whose samples retention deleted. It looked for batches without a
chunk left, which misses a batch that retention deleted in part (an interrupted run, or a
cutoff between the ends of its channels). ``retention_marks`` holds per vehicle the latest data
end retention deleted, written with the deletion; it starts from the batches whose chunks hold
fewer samples than the batch did.

Revision ID: 0009
Revises: 0008
Create Date: 2026-12-17 14:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0009'
down_revision = '0008'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        'retention_marks',
        sa.Column('vehicle_id', sa.String(length=64), nullable=False),
        sa.Column('deleted_through', sa.DateTime(timezone=True), nullable=False),
        sa.Column('updated_at', sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'],
                                name=op.f('fk_retention_marks_vehicle_id_vehicles'),
                                ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('vehicle_id', name=op.f('pk_retention_marks')),
    )
    op.execute("""
        INSERT INTO retention_marks (vehicle_id, deleted_through, updated_at)
        SELECT b.vehicle_id, max(b.ended_at), CURRENT_TIMESTAMP
        FROM batches AS b
        WHERE b.n_samples > coalesce(
            (SELECT sum(c.n_samples) FROM chunks AS c WHERE c.batch_id = b.batch_id), 0)
        GROUP BY b.vehicle_id
    """)


def downgrade() -> None:
    op.drop_table('retention_marks')
