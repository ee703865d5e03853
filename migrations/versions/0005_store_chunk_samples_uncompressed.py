"""store chunk samples uncompressed on PostgreSQL (STORAGE EXTERNAL)

Samples are float32 sensor noise: pglz never compresses them by the 25 % it
requires, so every chunk paid a full compression attempt (about 0.3 ms per
40 kB on the ingest path) and was then stored as it was. EXTERNAL stores the
value out of line without trying. Rows already stored are unchanged (they are
uncompressed anyway). SQLite has no such setting.

Revision ID: 0005
Revises: 0004
Create Date: 2026-12-13 05:30:00
"""

from __future__ import annotations

from alembic import op

revision = '0005'
down_revision = '0004'
branch_labels = None
depends_on = None


def upgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("ALTER TABLE chunks ALTER COLUMN samples SET STORAGE EXTERNAL")


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("ALTER TABLE chunks ALTER COLUMN samples SET STORAGE EXTENDED")
