"""SQL of credentials."""

from __future__ import annotations

from sqlalchemy import insert, select
from sqlalchemy.orm import Session

from app.models import Credential


def insert_credential(session: Session, token_hash: str, role: str,
                      vehicle_id: str | None = None, label: str | None = None) -> int:
    """Store a credential's hash; returns its id."""
    return session.execute(
        insert(Credential.__table__).values(token_hash=token_hash, role=role, vehicle_id=vehicle_id,
                                  label=label).returning(Credential.__table__.c.id)).scalar_one()


def find_by_hash(session: Session, token_hash: str) -> tuple[int, str, str | None] | None:
    """(id, role, vehicle_id) of the credential with this hash, or None."""
    credentials = Credential.__table__.c
    row = session.execute(
        select(credentials.id, credentials.role, credentials.vehicle_id)
        .where(credentials.token_hash == token_hash)).first()
    return None if row is None else (row.id, row.role, row.vehicle_id)
