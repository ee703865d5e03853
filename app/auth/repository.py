"""SQL of credentials and of the counter that tells caches a right was withdrawn."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import Row, delete, insert, select, update
from sqlalchemy.orm import Session

from app.models import AuthGeneration, Credential, Vehicle, utcnow


def insert_credential(session: Session, token_hash: str, role: str,
                      vehicle_id: str | None = None, label: str | None = None) -> Row:
    """Store a credential's hash; returns it as listed (without the hash)."""
    c = Credential.__table__.c
    return session.execute(
        insert(Credential.__table__).values(token_hash=token_hash, role=role, vehicle_id=vehicle_id,
                                            label=label)
        .returning(*_listed(c))).one()


def find_by_hash(session: Session, token_hash: str
                 ) -> tuple[int, str, str | None, dt.datetime | None] | None:
    """(id, role, vehicle_id, the vehicle's decommissioned_at) of the credential with this hash,
    or None."""
    credentials = Credential.__table__.c
    row = session.execute(
        select(credentials.id, credentials.role, credentials.vehicle_id,
               Vehicle.decommissioned_at)
        .outerjoin(Vehicle, Vehicle.vehicle_id == credentials.vehicle_id)
        .where(credentials.token_hash == token_hash)).first()
    return None if row is None else (row.id, row.role, row.vehicle_id, row.decommissioned_at)


def list_credentials(session: Session, role: str | None = None,
                     vehicle_id: str | None = None) -> list[Row]:
    """Id, role, vehicle, label and creation time of the stored credentials (never the hash)."""
    c = Credential.__table__.c
    query = select(*_listed(c)).order_by(c.id)
    if role is not None:
        query = query.where(c.role == role)
    if vehicle_id is not None:
        query = query.where(c.vehicle_id == vehicle_id)
    return list(session.execute(query))


def delete_credential(session: Session, credential_id: int) -> Row | None:
    """Delete a credential; its id, role, vehicle, label and creation time, or None if absent.

    One statement decides: of two concurrent deletions (or rotations) of one credential, the
    second finds nothing.
    """
    c = Credential.__table__.c
    return session.execute(delete(Credential.__table__).where(c.id == credential_id)
                           .returning(*_listed(c))).first()


def read_generation(session: Session) -> int:
    return session.execute(select(AuthGeneration.generation)
                           .where(AuthGeneration.id == 1)).scalar_one()


def raise_generation(session: Session) -> None:
    """Raise the counter (row-locked on PostgreSQL until the transaction ends)."""
    session.execute(update(AuthGeneration).where(AuthGeneration.id == 1)
                    .values(generation=AuthGeneration.generation + 1, changed_at=utcnow()))


def _listed(columns) -> tuple:
    """The columns a credential is shown by: all but its hash."""
    return columns.id, columns.role, columns.vehicle_id, columns.label, columns.created_at
