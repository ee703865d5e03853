"""Who is calling and what they may do.

A token is 32 random bytes (URL-safe base64) with a prefix telling its kind
(``rwd_`` device, ``rwk_`` API key). Only its SHA-256 is stored: with 256
bits of entropy a fast hash is as safe as a slow one and keeps the check to
one indexed lookup per request.

Roles: ``device`` uploads its own vehicle's batches and reads nothing;
``reader`` reads; ``admin`` does everything a reader does and registers
vehicles. A missing or unknown token is 401, a known one without the right 403.

:class:`TokenCache` keeps what a token was found to be for a few seconds,
so that a device uploading several times a second is looked up once per TTL.
"""

from __future__ import annotations

import hashlib
import hmac
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, Literal, TypeVar

from sqlalchemy.orm import Session

from app.auth import repository
from app.core.errors import Forbidden, Unauthorized

Role = Literal["device", "reader", "admin"]
API_KEY_ROLES: tuple[Role, ...] = ("reader", "admin")
_PREFIX = {"device": "rwd_", "reader": "rwk_", "admin": "rwk_"}
T = TypeVar("T")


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


@dataclass
class TokenCache(Generic[T]):
    """What known tokens were found to be, by token hash, each for ``ttl_s`` after its lookup.

    Staleness bound: credentials are neither changed nor revoked through the
    service, so an entry can only be out of date if the database is edited
    behind the service's back (a credential deleted, a node changed); each
    process then acts on the old value for at most ``ttl_s``. Unknown tokens
    are not cached (a credential just created elsewhere works at once). Keys
    are hashes: the cache holds no token in clear. At most ``max_entries``
    entries (expired ones are dropped first, then all).
    """

    ttl_s: float = 5.0
    max_entries: int = 10_000
    clock: Callable[[], float] = time.monotonic
    _entries: dict[str, tuple[float, T]] = field(default_factory=dict, repr=False)

    def get(self, token: str) -> T | None:
        """The value cached for ``token`` if it is younger than ``ttl_s``, else None."""
        entry = self._entries.get(hash_token(token))
        if entry is None or entry[0] <= self.clock():
            return None
        return entry[1]

    def put(self, token: str, value: T) -> None:
        now = self.clock()
        if len(self._entries) >= self.max_entries:
            self._entries = {k: e for k, e in self._entries.items() if e[0] > now}
            if len(self._entries) >= self.max_entries:
                self._entries.clear()
        self._entries[hash_token(token)] = (now + self.ttl_s, value)
