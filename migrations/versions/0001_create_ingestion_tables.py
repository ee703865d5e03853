"""create ingestion tables

Revision ID: 0001
Revises: (none)
Create Date: 2026-12-13 02:02:29.980381
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0001'
down_revision = None
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.create_table('vehicles',
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('profile', sa.String(length=64), nullable=False),
    sa.Column('parameters', sa.JSON(), nullable=False),
    sa.Column('registered_at', sa.DateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('vehicle_id', name=op.f('pk_vehicles'))
    )
    op.create_table('analysis_work',
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('pending_from', sa.DateTime(timezone=True), nullable=False),
    sa.Column('pending_until', sa.DateTime(timezone=True), nullable=False),
    sa.Column('pending_batches', sa.Integer(), nullable=False),
    sa.Column('version', sa.BigInteger(), nullable=False),
    sa.Column('enqueued_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('claimed_by', sa.String(length=200), nullable=True),
    sa.Column('claimed_at', sa.DateTime(timezone=True), nullable=True),
    sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'], name=op.f('fk_analysis_work_vehicle_id_vehicles'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('vehicle_id', name=op.f('pk_analysis_work'))
    )
    op.create_index(op.f('ix_analysis_work_enqueued_at'), 'analysis_work', ['enqueued_at'], unique=False)
    op.create_table('batches',
    sa.Column('batch_id', sa.Uuid(), nullable=False),
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('gateway_id', sa.String(length=64), nullable=False),
    sa.Column('sequence', sa.BigInteger(), nullable=False),
    sa.Column('started_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('ended_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('n_samples', sa.Integer(), nullable=False),
    sa.Column('fingerprint', sa.String(length=64), nullable=False),
    sa.Column('late', sa.Boolean(), nullable=False),
    sa.Column('gap_before', sa.BigInteger(), nullable=False),
    sa.Column('received_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'], name=op.f('fk_batches_vehicle_id_vehicles'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('batch_id', name=op.f('pk_batches'))
    )
    op.create_index(op.f('ix_batches_vehicle_id_gateway_id_sequence'), 'batches', ['vehicle_id', 'gateway_id', 'sequence'], unique=False)
    op.create_index(op.f('ix_batches_vehicle_id_started_at'), 'batches', ['vehicle_id', 'started_at'], unique=False)
    op.create_table('credentials',
    sa.Column('id', sa.Integer(), autoincrement=True, nullable=False),
    sa.Column('token_hash', sa.String(length=64), nullable=False),
    sa.Column('role', sa.String(length=8), nullable=False),
    sa.Column('vehicle_id', sa.String(length=64), nullable=True),
    sa.Column('label', sa.String(length=200), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.CheckConstraint("(role = 'device') = (vehicle_id IS NOT NULL)", name=op.f('ck_credentials_device_vehicle')),
    sa.CheckConstraint("role IN ('device', 'reader', 'admin')", name=op.f('ck_credentials_role')),
    sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'], name=op.f('fk_credentials_vehicle_id_vehicles'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_credentials')),
    sa.UniqueConstraint('token_hash', name=op.f('uq_credentials_token_hash'))
    )
    op.create_index(op.f('ix_credentials_vehicle_id'), 'credentials', ['vehicle_id'], unique=False)
    op.create_table('nodes',
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('node_id', sa.String(length=64), nullable=False),
    sa.Column('sensor', sa.String(length=16), nullable=False),
    sa.Column('position', sa.String(length=16), nullable=True),
    sa.Column('sensitivity', sa.Float(), nullable=True),
    sa.CheckConstraint("(sensor = 'speed') = (position IS NULL)", name=op.f('ck_nodes_position')),
    sa.CheckConstraint("sensor IN ('accelerometer', 'tyre_pressure', 'speed')", name=op.f('ck_nodes_sensor')),
    sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'], name=op.f('fk_nodes_vehicle_id_vehicles'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('vehicle_id', 'node_id', name=op.f('pk_nodes')),
    sa.UniqueConstraint('vehicle_id', 'sensor', 'position', name=op.f('uq_nodes_vehicle_id_sensor_position'))
    )
    op.create_table('chunks',
    sa.Column('id', sa.BigInteger().with_variant(sa.Integer(), 'sqlite'), autoincrement=True, nullable=False),
    sa.Column('batch_id', sa.Uuid(), nullable=False),
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('node_id', sa.String(length=64), nullable=False),
    sa.Column('sensor', sa.String(length=16), nullable=False),
    sa.Column('position', sa.String(length=16), nullable=True),
    sa.Column('sample_rate_hz', sa.Float(), nullable=False),
    sa.Column('unit', sa.String(length=8), nullable=False),
    sa.Column('started_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('ended_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('n_samples', sa.Integer(), nullable=False),
    sa.Column('samples', sa.LargeBinary(), nullable=False),
    sa.ForeignKeyConstraint(['batch_id'], ['batches.batch_id'], name=op.f('fk_chunks_batch_id_batches'), ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['vehicle_id', 'node_id'], ['nodes.vehicle_id', 'nodes.node_id'], name=op.f('fk_chunks_vehicle_id_node_id_nodes'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_chunks')),
    sa.UniqueConstraint('batch_id', 'node_id', name=op.f('uq_chunks_batch_id_node_id'))
    )
    op.create_index(op.f('ix_chunks_vehicle_id_sensor_position_started_at'), 'chunks', ['vehicle_id', 'sensor', 'position', 'started_at'], unique=False)


def downgrade() -> None:
    op.drop_index(op.f('ix_chunks_vehicle_id_sensor_position_started_at'), table_name='chunks')
    op.drop_table('chunks')
    op.drop_table('nodes')
    op.drop_index(op.f('ix_credentials_vehicle_id'), table_name='credentials')
    op.drop_table('credentials')
    op.drop_index(op.f('ix_batches_vehicle_id_started_at'), table_name='batches')
    op.drop_index(op.f('ix_batches_vehicle_id_gateway_id_sequence'), table_name='batches')
    op.drop_table('batches')
    op.drop_index(op.f('ix_analysis_work_enqueued_at'), table_name='analysis_work')
    op.drop_table('analysis_work')
    op.drop_table('vehicles')
