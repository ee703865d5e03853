"""create webhooks and their delivery outbox, vehicle silences, maintenance events, and the
Grafana annotations view

``webhook_deliveries`` is the outbox the fault changes write in their own transaction; its id
orders a vehicle's notifications. ``report_annotations`` lists maintenance events with the
columns Grafana's SQL annotation queries read (``time``, ``text``, ``tags``).

Revision ID: 0008
Revises: 0007
Create Date: 2026-12-17 13:30:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0008'
down_revision = '0007'
branch_labels = None
depends_on = None

#: Maintenance events for Grafana: ``time``, ``text`` and comma-separated ``tags``.
ANNOTATIONS_VIEW = """
    SELECT at AS time, vehicle_id, position, kind, note,
           kind || COALESCE(' at ' || position, '') || COALESCE(': ' || note, '') AS text,
           'maintenance,' || kind || ',' || vehicle_id AS tags
      FROM maintenance_events"""


def upgrade() -> None:
    op.create_table('webhooks',
    sa.Column('id', sa.Integer(), autoincrement=True, nullable=False),
    sa.Column('url', sa.String(length=2048), nullable=False),
    sa.Column('events', sa.JSON(), nullable=False),
    sa.Column('secret', sa.String(length=256), nullable=False),
    sa.Column('created_by', sa.String(length=200), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_webhooks')),
    sqlite_autoincrement=True
    )
    op.create_table('maintenance_events',
    sa.Column('id', sa.Integer(), autoincrement=True, nullable=False),
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('kind', sa.String(length=32), nullable=False),
    sa.Column('position', sa.String(length=16), nullable=True),
    sa.Column('at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('note', sa.String(length=2000), nullable=True),
    sa.Column('resolved_faults', sa.JSON(), nullable=False),
    sa.Column('recorded_by', sa.String(length=200), nullable=True),
    sa.Column('recorded_at', sa.DateTime(timezone=True), nullable=False),
    sa.CheckConstraint("kind IN ('tyre_inflated', 'tyre_replaced', 'tyres_rotated', "
                       "'damper_replaced', 'spring_replaced', 'other')",
                       name=op.f('ck_maintenance_events_kind')),
    sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'],
                            name=op.f('fk_maintenance_events_vehicle_id_vehicles'),
                            ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_maintenance_events')),
    sqlite_autoincrement=True
    )
    with op.batch_alter_table('maintenance_events', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_maintenance_events_vehicle_id_at'),
                              ['vehicle_id', 'at'], unique=False)

    op.create_table('vehicle_silences',
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('until', sa.DateTime(timezone=True), nullable=False),
    sa.Column('note', sa.String(length=2000), nullable=True),
    sa.Column('set_by', sa.String(length=200), nullable=True),
    sa.Column('set_at', sa.DateTime(timezone=True), nullable=False),
    sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'],
                            name=op.f('fk_vehicle_silences_vehicle_id_vehicles'),
                            ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('vehicle_id', name=op.f('pk_vehicle_silences'))
    )
    op.create_table('webhook_deliveries',
    sa.Column('id', sa.BigInteger().with_variant(sa.Integer(), 'sqlite'), autoincrement=True,
              nullable=False),
    sa.Column('delivery_id', sa.Uuid(), nullable=False),
    sa.Column('webhook_id', sa.Integer(), nullable=False),
    sa.Column('vehicle_id', sa.String(length=64), nullable=False),
    sa.Column('fault_id', sa.Uuid(), nullable=False),
    sa.Column('event', sa.String(length=32), nullable=False),
    sa.Column('payload', sa.JSON(), nullable=False),
    sa.Column('held', sa.Boolean(), nullable=False),
    sa.Column('status', sa.String(length=16), nullable=False),
    sa.Column('attempts', sa.Integer(), nullable=False),
    sa.Column('next_attempt_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('first_attempt_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('last_attempt_at', sa.DateTime(timezone=True), nullable=True),
    sa.Column('last_status_code', sa.Integer(), nullable=True),
    sa.Column('last_error', sa.String(length=500), nullable=True),
    sa.Column('claimed_by', sa.String(length=200), nullable=True),
    sa.Column('lease_until', sa.DateTime(timezone=True), nullable=True),
    sa.Column('created_at', sa.DateTime(timezone=True), nullable=False),
    sa.Column('finished_at', sa.DateTime(timezone=True), nullable=True),
    sa.CheckConstraint("status IN ('pending', 'delivered', 'failed', 'dropped')",
                       name=op.f('ck_webhook_deliveries_status')),
    sa.ForeignKeyConstraint(['vehicle_id'], ['vehicles.vehicle_id'],
                            name=op.f('fk_webhook_deliveries_vehicle_id_vehicles'),
                            ondelete='CASCADE'),
    sa.ForeignKeyConstraint(['webhook_id'], ['webhooks.id'],
                            name=op.f('fk_webhook_deliveries_webhook_id_webhooks'),
                            ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_webhook_deliveries')),
    sa.UniqueConstraint('delivery_id', name=op.f('uq_webhook_deliveries_delivery_id')),
    sqlite_autoincrement=True
    )
    with op.batch_alter_table('webhook_deliveries', schema=None) as batch_op:
        batch_op.create_index(batch_op.f('ix_webhook_deliveries_status_next_attempt_at'),
                              ['status', 'next_attempt_at'], unique=False)
        batch_op.create_index(batch_op.f('ix_webhook_deliveries_webhook_id_vehicle_id_status'),
                              ['webhook_id', 'vehicle_id', 'status'], unique=False)
    op.execute(f"CREATE VIEW report_annotations AS {ANNOTATIONS_VIEW}")



def downgrade() -> None:
    op.execute("DROP VIEW IF EXISTS report_annotations")
    with op.batch_alter_table('webhook_deliveries', schema=None) as batch_op:
        batch_op.drop_index(
            batch_op.f('ix_webhook_deliveries_webhook_id_vehicle_id_status'))
        batch_op.drop_index(batch_op.f('ix_webhook_deliveries_status_next_attempt_at'))

    op.drop_table('webhook_deliveries')
    op.drop_table('vehicle_silences')
    with op.batch_alter_table('maintenance_events', schema=None) as batch_op:
        batch_op.drop_index(batch_op.f('ix_maintenance_events_vehicle_id_at'))

    op.drop_table('maintenance_events')
    op.drop_table('webhooks')
