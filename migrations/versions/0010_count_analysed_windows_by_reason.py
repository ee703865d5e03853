"""count each vehicle's analysed windows by reason

``analysis_window_counts`` holds per vehicle and reason how many windows the analysis has
judged (``ok``) or set aside (the reason), raised in the transaction that writes them; the
metrics read it at scrape time without counting the windows table. It starts from the windows
stored so far.

Revision ID: 0010
Revises: 0009
Create Date: 2026-12-17 16:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0010'
down_revision = '0009'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        'analysis_window_counts',
        sa.Column('vehicle_id', sa.String(length=64), nullable=False),
        sa.Column('reason', sa.String(length=32), nullable=False),
        sa.Column('windows', sa.BigInteger(), nullable=False),
        sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'],
                                name=op.f('fk_analysis_window_counts_vehicle_id_vehicles'),
                                ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('vehicle_id', 'reason', name=op.f('pk_analysis_window_counts')),
    )
    op.execute("""
        INSERT INTO analysis_window_counts (vehicle_id, reason, windows)
        SELECT vehicle_id, reason, count(*) FROM analysis_windows GROUP BY vehicle_id, reason
    """)


def downgrade() -> None:
    op.drop_table('analysis_window_counts')
