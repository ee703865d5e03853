"""create re-analysis jobs and their per-vehicle tasks

A job's results are windows and faults under the job's own version; the vehicles' active
version is their ``detector_states.detector_version`` (no new column needed for it).

Revision ID: 0004
Revises: 0003
Create Date: 2026-12-13 14:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0004'
down_revision = '0003'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('reanalysis_jobs',
    sa.Column('job_id', sa.Integer(), autoincrement=True, nullable=False),
    sa.Column('status', sa.String(length=8), nullable=False),
    sa.Column('version', sa.String(length=32), nullable=True),
    sa.Column('vehicles', sa.JSON(), nullable=True),
    sa.Column('since', sa.DateTime(timezone=True), nullable=True),
    sa.Column('until', sa.DateTime(timezone=True), nullable=True),
    sa.Column('rebaseline', sa.Boolean(), nullable=False),
    sa.Column('requested_by', sa.String(length=200), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('started_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('finished_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('error', sa.String(length=2000), nullable=True),
    sa.Column('summary', sa.JSON(), nullable=True),
    sa.CheckConstraint("status IN ('queued', 'running', 'done', 'failed')", name=op.f('ck_reanalysis_jobs_status')),
    sa.PrimaryKeyConstraint('job_id', name=op.f('pk_reanalysis_jobs')),
    sa.UniqueConstraint('version', name=op.f('uq_reanalysis_jobs_version'))
    )
    op.create_table('reanalysis_tasks',
    sa.Column('job_id', sa.Integer(), nullable=False),
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('status', sa.String(length=8), nullable=False),
    sa.Column('state', sa.JSON(), nullable=True),
    sa.Column('warm_start', sa.JSON(), nullable=True),
    sa.Column('analyzed_through', sa.DateTime(timezone=True), nullable=True),
    sa.Column('chunks', sa.Integer(), nullable=False),
    sa.Column('windows_total', sa.Integer(), nullable=False),
    sa.Column('windows', sa.Integer(), nullable=False),
    sa.Column('opened', sa.Integer(), nullable=False),
    sa.Column('resolved', sa.Integer(), nullable=False),
    sa.Column('cpu_s', sa.Float(), nullable=False),
    sa.Column('updated_at', sa.DateTime(timezone=True), nullable=False),
    sa.CheckConstraint("status IN ('pending', 'done')", name=op.f('ck_reanalysis_tasks_status')),
    sa.ForeignKeyConstraint(['job_id'], ['reanalysis_jobs.job_id'], name=op.f('fk_reanalysis_tasks_job_id_reanalysis_jobs'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'], name=op.f('fk_reanalysis_tasks_vehicle_id_vehicles'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('job_id', 'vehicle_id', name=op.f('pk_reanalysis_tasks'))
    )


def downgrade() -> None:
    op.drop_table('reanalysis_tasks')
    op.drop_table('reanalysis_jobs')
