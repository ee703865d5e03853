"""Who is calling and what they may do.

A token is 32 random bytes (URL-safe base64) with a prefix telling its kind
(``rwd_`` device, ``rwk_`` API key). Only its SHA-256 is stored: with 256
bits of entropy a fast hash is as safe as a slow one and keeps the check to
one indexed lookup per request.

Roles: ``device`` uploads its own vehicle's batches and reads nothing;
``reader`` reads; ``admin`` does everything a reader does and registers
vehicles. A missing or unknown token is 401, a known one without the right 403.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
from dataclasses import dataclass
from typing import Literal

from sqlalchemy.orm import Session

from app.auth import repository
from app.core.errors import Forbidden, Unauthorized

Role = Literal["device", "reader", "admin"]
API_KEY_ROLES: tuple[Role, ...] = ("reader", "admin")
_PREFIX = {"device": "rwd_", "reader": "rwk_", "admin": "rwk_"}


@dataclass(frozen=True)
class Principal:
    """An authenticated caller. ``credential_id`` is None for the environment's admin token."""

    role: Role
    credential_id: int | None = None
    vehicle_id: str | None = None

    @property
    def key(self) -> str:
        """A stable identity for per-caller limits."""
        return f"{self.role}:{self.credential_id}"


def hash_token(token: str) -> str:
    """SHA-256 hex digest of a token: what the database stores."""
    return hashlib.sha256(token.encode()).hexdigest()


def issue_token(session: Session, role: Role, vehicle_id: str | None = None,
                label: str | None = None) -> str:
    """Create a credential and return its token (the only time it exists in clear)."""
    token = _PREFIX[role] + secrets.token_urlsafe(32)
    repository.insert_credential(session, hash_token(token), role, vehicle_id, label)
    return token


def authenticate(session: Session, token: str | None, admin_token_hash: str | None) -> Principal:
    """The principal of a bearer token; :class:`Unauthorized` if missing or unknown."""
    if not token:
        raise Unauthorized("missing bearer token (Authorization: Bearer <token>)")
    digest = hash_token(token)
    if admin_token_hash is not None and hmac.compare_digest(digest, admin_token_hash):
        return Principal("admin")
    found = repository.find_by_hash(session, digest)
    if found is None:
        raise Unauthorized("unknown token")
    credential_id, role, vehicle_id = found
    return Principal(role, credential_id, vehicle_id)


def require_role(principal: Principal, needed: Role) -> Principal:
    """The principal if its role covers ``needed``, else :class:`Forbidden`."""
    allowed = {"device": ("device",), "reader": ("reader", "admin"), "admin": ("admin",)}[needed]
    if principal.role not in allowed:
        raise Forbidden(f"this action needs the {needed!r} role; the token is a "
                        f"{principal.role!r} credential")
    return principal
