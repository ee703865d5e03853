"""create analysis tables: windows, detector states, faults, the batch ledger

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-13 02:25:10.354295
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0002'
down_revision = '0001'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('analysis_windows',
    sa.Column('id', sa.BigInteger().with_variant(sa.Integer(), 'sqlite'), autoincrement=True, nullable=False),
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('position', sa.String(length=16), nullable=False),
    sa.Column('started_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('ended_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('detector_version', sa.String(length=32), nullable=False),
    sa.Column('usable', sa.Boolean(), nullable=False),
    sa.Column('reason', sa.String(length=32), nullable=False),
    sa.Column('moving_s', sa.Float(), nullable=True),
    sa.Column('mean_speed_kmh', sa.Float(), nullable=True),
    sa.Column('wheel_hop_frequency_hz', sa.Float(), nullable=True),
    sa.Column('wheel_hop_frequency_hz_std', sa.Float(), nullable=True),
    sa.Column('wheel_hop_damping_ratio', sa.Float(), nullable=True),
    sa.Column('wheel_hop_damping_ratio_std', sa.Float(), nullable=True),
    sa.Column('body_frequency_hz', sa.Float(), nullable=True),
    sa.Column('body_frequency_hz_std', sa.Float(), nullable=True),
    sa.Column('body_damping_ratio', sa.Float(), nullable=True),
    sa.Column('body_damping_ratio_std', sa.Float(), nullable=True),
    sa.Column('tyre_stiffness_ratio', sa.Float(), nullable=True),
    sa.Column('tyre_stiffness_ratio_std', sa.Float(), nullable=True),
    sa.Column('damper_ratio', sa.Float(), nullable=True),
    sa.Column('damper_ratio_std', sa.Float(), nullable=True),
    sa.Column('spring_ratio', sa.Float(), nullable=True),
    sa.Column('spring_ratio_std', sa.Float(), nullable=True),
    sa.Column('sprung_mass_ratio', sa.Float(), nullable=True),
    sa.Column('road_gd_n0_m3', sa.Float(), nullable=True),
    sa.Column('identification', sa.JSON(), nullable=True),
    sa.Column('analysed_by', sa.String(length=200), nullable=False),
    sa.Column('analysed_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'], name=op.f('fk_analysis_windows_vehicle_id_vehicles'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_analysis_windows')),
    sa.UniqueConstraint('vehicle_id', 'position', 'started_at', 'detector_version', name=op.f('uq_analysis_windows_vehicle_id_position_started_at_detector_version'))
    )
    op.create_table('detector_states',
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('detector_version', sa.String(length=32), nullable=False),
    sa.Column('state', sa.JSON(), nullable=False),
    sa.Column('warm_start', sa.JSON(), nullable=False),
    sa.Column('analyzed_through', sa.DateTime(timezone=True), nullable=True),
    sa.Column('baseline_status', sa.String(length=8), nullable=False),
    sa.Column('baseline_progress_s', sa.Float(), nullable=False),
    sa.Column('revision', sa.BigInteger(), nullable=False),
    sa.Column('updated_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'], name=op.f('fk_detector_states_vehicle_id_vehicles'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('vehicle_id', name=op.f('pk_detector_states'))
    )
    op.create_table('faults',
    sa.Column('fault_id', sa.Uuid(), nullable=False),
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('fault_key', sa.String(length=128), nullable=False),
    sa.Column('kind', sa.String(length=32), nullable=False),
    sa.Column('position', sa.String(length=16), nullable=False),
    sa.Column('status', sa.String(length=16), nullable=False),
    sa.Column('detected_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('evidence_from', sa.DateTime(timezone=True), nullable=False),
    sa.Column('resolved_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('resolution', sa.String(length=32), nullable=True),
    sa.Column('estimate', sa.JSON(), nullable=False),
    sa.Column('evidence', sa.JSON(), nullable=False),
    sa.Column('detector_version', sa.String(length=32), nullable=False),
    sa.Column('acknowledged_by', sa.String(length=200), nullable=True),
    sa.Column('acknowledged_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('updated_at', sa.DateTime(timezone=True), nullable=False),
    sa.CheckConstraint("status IN ('open', 'acknowledged', 'resolved')", name=op.f('ck_faults_status')),
    sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'], name=op.f('fk_faults_vehicle_id_vehicles'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('fault_id', name=op.f('pk_faults')),
    sa.UniqueConstraint('vehicle_id', 'fault_key', 'detector_version', name=op.f('uq_faults_vehicle_id_fault_key_detector_version'))
    )
    op.create_index(op.f('ix_faults_vehicle_id_detected_at'), 'faults', ['vehicle_id', 'detected_at'], unique=False)
    op.create_index(op.f('ix_faults_vehicle_id_status_detected_at'), 'faults', ['vehicle_id', 'status', 'detected_at'], unique=False)

    op.create_table('analysed_batches',
    sa.Column('batch_id', sa.Uuid(), nullable=False),
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('status', sa.String(length=8), nullable=False),
    sa.Column('recorded_at', sa.DateTime(timezone=True), nullable=False),
    sa.CheckConstraint("status IN ('analysed', 'late')", name=op.f('ck_analysed_batches_status')),
    sa.ForeignKeyConstraint(['batch_id'], ['batches.batch_id'], name=op.f('fk_analysed_batches_batch_id_batches'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'], name=op.f('fk_analysed_batches_vehicle_id_vehicles'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('batch_id', name=op.f('pk_analysed_batches'))
    )
    op.create_index(op.f('ix_analysed_batches_vehicle_id'), 'analysed_batches', ['vehicle_id'], unique=False)



def downgrade() -> None:
    op.drop_index(op.f('ix_analysed_batches_vehicle_id'), table_name='analysed_batches')

    op.drop_table('analysed_batches')
    op.drop_index(op.f('ix_faults_vehicle_id_status_detected_at'), table_name='faults')
    op.drop_index(op.f('ix_faults_vehicle_id_detected_at'), table_name='faults')

    op.drop_table('faults')
    op.drop_table('detector_states')
    op.drop_table('analysis_windows')
