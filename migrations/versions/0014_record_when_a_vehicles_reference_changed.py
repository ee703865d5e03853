"""record when a change of registration moved a vehicle's reference

``vehicles.reference_changed_at`` (wall time) and ``reference_applies_from`` (the data time the
analysis had reached) are set when a change of the profile or overrides moves the parameters in
force (``app.vehicles.reference``): a calibration pools only windows analysed since, and the
prognosis trends only from there, as after a calibration. Null until such a change.

Revision ID: 0014
Revises: 0013
Create Date: 2026-12-18 05:00:00
"""

from __future__ import annotations

import sqlalchemy as sa
from alembic import op

revision = '0014'
down_revision = '0013'
branch_labels = None
depends_on = None


def upgrade() -> None:
    # plain ADD/DROP COLUMN: SQLite's batch mode would copy the table, which the report views
    # reference
    op.add_column('vehicles', sa.Column('reference_changed_at', sa.DateTime(timezone=True),
                                        nullable=True))
    op.add_column('vehicles', sa.Column('reference_applies_from', sa.DateTime(timezone=True),
                                        nullable=True))


def downgrade() -> None:
    op.drop_column('vehicles', 'reference_applies_from')
    op.drop_column('vehicles', 'reference_changed_at')
