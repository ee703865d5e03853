"""store calibrated profile versions per vehicle

``vehicle_calibrations`` holds each calibration of a vehicle (``app.vehicles.calibrations``):
version, the data span and windows pooled, the calibrated values in force in the override form
``load_profile`` takes and their stds, the whole result, who and when. The latest version's
values apply over the registered overrides. An index on ``analysis_windows`` (vehicle,
detector version, start) serves a calibration's read of a vehicle's latest windows at every
corner.

Revision ID: 0011
Revises: 0010
Create Date: 2026-12-17 19:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0011'
down_revision = '0010'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table(
        'vehicle_calibrations',
        sa.Column('vehicle_id', sa.String(length=64), nullable=False),
        sa.Column('version', sa.Integer(), autoincrement=False, nullable=False),
        sa.Column('data_from', sa.DateTime(timezone=True), nullable=False),
        sa.Column('data_until', sa.DateTime(timezone=True), nullable=False),
        sa.Column('windows', sa.Integer(), nullable=False),
        sa.Column('positions', sa.JSON(), nullable=False),
        sa.Column('applies_from', sa.DateTime(timezone=True), nullable=True),
        sa.Column('parameters', sa.JSON(), nullable=False),
        sa.Column('stds', sa.JSON(), nullable=False),
        sa.Column('report', sa.JSON(), nullable=False),
        sa.Column('created_by', sa.String(length=200), nullable=True),
        sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'],
                                name=op.f('fk_vehicle_calibrations_vehicle_id_vehicles'),
                                ondelete='CASCADE'),
        sa.PrimaryKeyConstraint('vehicle_id', 'version', name=op.f('pk_vehicle_calibrations')),
    )
    op.create_index(op.f('ix_analysis_windows_vehicle_id_detector_version_started_at'),
                    'analysis_windows', ['vehicle_id', 'detector_version', 'started_at'],
                    unique=False)


def downgrade() -> None:
    op.drop_index(op.f('ix_analysis_windows_vehicle_id_detector_version_started_at'),
                  table_name='analysis_windows')
    op.drop_table('vehicle_calibrations')
