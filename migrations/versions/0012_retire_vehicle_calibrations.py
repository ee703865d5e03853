"""let a calibration version retire the one before it

A version of ``vehicle_calibrations`` may now retire the version in force instead of fitting
(``app.vehicles.calibrations.retire``): ``retires`` names the retired version, and such a row
pools no windows, so its ``data_from``/``data_until`` are null. Nothing is deleted: the retired
version stays readable, and the values in force are again those before it.

Revision ID: 0012
Revises: 0011
Create Date: 2026-12-18 03:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0012'
down_revision = '0011'
branch_labels = None
depends_on = None


def upgrade() -> None:
    with op.batch_alter_table('vehicle_calibrations') as batch_op:
        batch_op.add_column(sa.Column('retires', sa.Integer(), nullable=True))
        batch_op.alter_column('data_from', existing_type=sa.DateTime(timezone=True),
                              nullable=True)
        batch_op.alter_column('data_until', existing_type=sa.DateTime(timezone=True),
                              nullable=True)


def downgrade() -> None:
    retiring = op.get_bind().execute(sa.text(
        "SELECT count(*) FROM vehicle_calibrations WHERE retires IS NOT NULL")).scalar()
    if retiring:
        raise RuntimeError(f"{retiring} calibration versions retire others; the schema before "
                           "0012 cannot hold them, and they are not deleted")
    with op.batch_alter_table('vehicle_calibrations') as batch_op:
        batch_op.alter_column('data_until', existing_type=sa.DateTime(timezone=True),
                              nullable=False)
        batch_op.alter_column('data_from', existing_type=sa.DateTime(timezone=True),
                              nullable=False)
        batch_op.drop_column('retires')
