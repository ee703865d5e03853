"""add vehicles.decommissioned_at and the auth_generation counter; credential ids not reused

A decommissioned vehicle keeps its rows (its data stays readable); its
uploads are refused. ``auth_generation`` is a single row whose counter every
revocation, rotation, decommissioning and node change raises in its own
transaction; each process's cache of device tokens reads it to learn that
what it holds may be out of date. Revocation deletes credentials, so on SQLite
the table is rebuilt with AUTOINCREMENT, which never hands out a deleted id
again (PostgreSQL's sequence already does not).

Revision ID: 0007
Revises: 0006
Create Date: 2026-12-14 09:00:00
"""

from __future__ import annotations

import datetime as dt

import sqlalchemy as sa
from alembic import op

revision = '0007'
down_revision = '0006'
branch_labels = None
depends_on = None


def upgrade() -> None:
    op.add_column('vehicles', sa.Column('decommissioned_at', sa.DateTime(timezone=True),
                                        nullable=True))
    table = op.create_table(
        'auth_generation',
        sa.Column('id', sa.Integer(), autoincrement=False, nullable=False),
        sa.Column('generation', sa.BigInteger(), nullable=False),
        sa.Column('changed_at', sa.DateTime(timezone=True), nullable=False),
        sa.CheckConstraint('id = 1', name=op.f('ck_auth_generation_single_row')),
        sa.PrimaryKeyConstraint('id', name=op.f('pk_auth_generation')),
    )
    now = dt.datetime.now(dt.timezone.utc)
    if op.get_bind().dialect.name == "sqlite":  # stored naive UTC, as app.models.UTCDateTime does
        now = now.replace(tzinfo=None)
    op.bulk_insert(table, [{"id": 1, "generation": 0, "changed_at": now}])
    _rebuild_credentials_on_sqlite(autoincrement=True)


def downgrade() -> None:
    _rebuild_credentials_on_sqlite(autoincrement=False)
    op.drop_table('auth_generation')
    op.drop_column('vehicles', 'decommissioned_at')  # native on SQLite 3.35+: views stay


def _rebuild_credentials_on_sqlite(autoincrement: bool) -> None:
    if op.get_bind().dialect.name == "sqlite":
        with op.batch_alter_table('credentials', recreate='always',
                                  table_kwargs={'sqlite_autoincrement': autoincrement}):
            pass
