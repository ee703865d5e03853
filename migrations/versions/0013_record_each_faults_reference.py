"""record the reference a fault's evidence is relative to

``faults.reference`` holds the vehicle's parameters that the evidence's ratios were relative
to when the analysis last wrote them; a calibration, its retirement or a
changed registration moves the vehicle's reference later, and the fault detail draws the
fault's transfer functions at the values it was found with. Faults stored before stay null
(read as relative to the reference in force).

Revision ID: 0013
Revises: 0012
Create Date: 2026-12-18 04:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0013'
down_revision = '0012'
branch_labels = None
depends_on = None


def upgrade() -> None:
    # a plain ADD/DROP COLUMN: SQLite's batch mode would copy the table, which the report
    # views reference
    op.add_column('faults', sa.Column('reference', sa.JSON(), nullable=True))


def downgrade() -> None:
    op.drop_column('faults', 'reference')
