"""create fault actions, the dashboard's indexes and read-only report views

The ``report_*`` views are for teams that bring their own Grafana: plain columns (no JSON, no
credentials), one row per vehicle, fault, usable window, and vehicle-day of data. They are not
in the models' metadata (autogenerate reflects tables only). A SELECT-only role:
``app.dashboard.grafana.READONLY_ROLE_SQL``.

Revision ID: 0003
Revises: 0002
Create Date: 2026-12-13 12:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0003'
down_revision = '0002'
branch_labels = None
depends_on = None

_WINDOW_COLUMNS = ("vehicle_id, position, started_at, ended_at, detector_version, mean_speed_kmh, "
                   "wheel_hop_frequency_hz, wheel_hop_frequency_hz_std, wheel_hop_damping_ratio, "
                   "body_frequency_hz, body_frequency_hz_std, body_damping_ratio, "
                   "tyre_stiffness_ratio, tyre_stiffness_ratio_std, damper_ratio, "
                   "damper_ratio_std, spring_ratio, spring_ratio_std")


def _views(dialect: str) -> dict[str, str]:
    day = ("CAST(started_at AT TIME ZONE 'UTC' AS DATE)" if dialect == "postgresql"
           else "date(started_at)")
    late = "CAST(late AS INTEGER)" if dialect == "postgresql" else "late"
    return {
        "report_fleet_status": """
            SELECT v.vehicle_id, v.profile, v.registered_at,
                   COALESCE(s.baseline_status, 'learning') AS baseline_status,
                   s.analyzed_through,
                   (SELECT max(b.ended_at) FROM batches b
                     WHERE b.vehicle_id = v.vehicle_id) AS last_data_at,
                   (SELECT count(*) FROM faults f WHERE f.vehicle_id = v.vehicle_id
                       AND f.status IN ('open', 'acknowledged')) AS open_faults
              FROM vehicles v LEFT JOIN detector_states s ON s.vehicle_id = v.vehicle_id""",
        "report_faults": """
            SELECT fault_id, vehicle_id, kind, position, status, detected_at, evidence_from,
                   resolved_at, resolution, detector_version, acknowledged_by, acknowledged_at
              FROM faults""",
        "report_windows": f"""
            SELECT {_WINDOW_COLUMNS} FROM analysis_windows WHERE usable""",
        "report_coverage_daily": f"""
            SELECT vehicle_id, {day} AS day, count(*) AS batches,
                   sum(n_samples) AS samples, sum(gap_before) AS sequence_gaps,
                   sum({late}) AS late_batches,
                   min(started_at) AS first_data_at, max(ended_at) AS last_data_at
              FROM batches GROUP BY vehicle_id, {day}""",
    }


def upgrade() -> None:
    op.create_table('fault_actions',
    sa.Column('id', sa.BigInteger().with_variant(sa.Integer(), 'sqlite'), autoincrement=True, nullable=False),
    sa.Column('fault_id', sa.Uuid(), nullable=False),
    sa.Column('action', sa.String(length=16), nullable=False),
    sa.Column('actor', sa.String(length=200), nullable=False),
    sa.Column('note', sa.Text(), nullable=True),
    sa.Column('at', sa.DateTime(timezone=True), nullable=False),
    sa.CheckConstraint("action IN ('acknowledge', 'resolve')", name=op.f('ck_fault_actions_action')),
    sa.ForeignKeyConstraint(['fault_id'], ['faults.fault_id'], name=op.f('fk_fault_actions_fault_id_faults'), ondelete='CASCADE'),
    sa.PrimaryKeyConstraint('id', name=op.f('pk_fault_actions'))
    )
    op.create_index(op.f('ix_fault_actions_fault_id'), 'fault_actions', ['fault_id'], unique=False)
    op.create_index('ix_faults_detected_at_fault_id', 'faults', ['detected_at', 'fault_id'], unique=False)
    op.create_index('ix_faults_status_detected_at_fault_id', 'faults', ['status', 'detected_at', 'fault_id'], unique=False)
    op.create_index('ix_batches_vehicle_id_ended_at', 'batches', ['vehicle_id', 'ended_at'], unique=False)
    for name, body in _views(op.get_bind().dialect.name).items():
        op.execute(f"CREATE VIEW {name} AS {body}")


def downgrade() -> None:
    for name in _views(op.get_bind().dialect.name):
        op.execute(f"DROP VIEW IF EXISTS {name}")
    op.drop_index('ix_batches_vehicle_id_ended_at', table_name='batches')
    op.drop_index('ix_faults_status_detected_at_fault_id', table_name='faults')
    op.drop_index('ix_faults_detected_at_fault_id', table_name='faults')
    op.drop_index(op.f('ix_fault_actions_fault_id'), table_name='fault_actions')
    op.drop_table('fault_actions')
