"""Who is calling and what they may do.

A token is 32 random bytes (URL-safe base64) with a prefix telling its kind
(``rwd_`` device, ``rwk_`` API key). Only its SHA-256 is stored: with 256
bits of entropy a fast hash is as safe as a slow one and keeps the check to
one indexed lookup per request.

Roles: ``device`` uploads its own vehicle's batches and reads nothing;
``reader`` reads; ``admin`` does everything a reader does and registers
vehicles. A missing or unknown token is 401, a known one without the right 403;
a device token of a decommissioned vehicle is 403 (a 4xx other than 429, on which
the gateway contract says to stop retrying).

Lifecycle: :func:`revoke` deletes the credential (its hash is gone, so nothing can
match it again, and dashboard sessions signed in with it end at once);
:func:`rotate` deletes it and issues a new token with the same role, vehicle and
label in the same transaction. There is no grace period: a secret is rotated
because it may have leaked, and a grace would keep the leaked one working. A
planned hand-over to a new token issues the second one first and revokes the old
one once the gateway or script uses the new one.

:class:`TokenCache` keeps what a token was found to be for a few seconds,
so that a device uploading several times a second is looked up once per TTL.
Every change that withdraws a right raises the database's
``auth_generation`` (:func:`withdraw_cached_rights`); the cache reads it at most
every ``check_interval_s`` and empties itself when it moved, so a revocation
reaches every worker process within that interval.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import secrets
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Generic, Literal, TypeVar

from sqlalchemy import Row
from sqlalchemy.orm import Session

from app.auth import repository
from app.auth.schemas import CredentialIssued, CredentialOut
from app.core.errors import Forbidden, NotFound, Unauthorized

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


def issue(session: Session, role: Role, vehicle_id: str | None = None,
          label: str | None = None) -> CredentialIssued:
    """Create a credential; the answer holds its token (the only time it exists in clear)."""
    token = _PREFIX[role] + secrets.token_urlsafe(32)
    stored = repository.insert_credential(session, hash_token(token), role, vehicle_id, label)
    return CredentialIssued(**_shown(stored).model_dump(), token=token)


def issue_token(session: Session, role: Role, vehicle_id: str | None = None,
                label: str | None = None) -> str:
    """Create a credential and return only its token."""
    return issue(session, role, vehicle_id, label).token


def list_credentials(session: Session, role: Role | None = None,
                     vehicle_id: str | None = None) -> list[CredentialOut]:
    return [_shown(row) for row in repository.list_credentials(session, role=role,
                                                               vehicle_id=vehicle_id)]


def revoke(session: Session, credential_id: int) -> CredentialOut:
    """Delete a credential; :class:`NotFound` if there is none with this id."""
    deleted = repository.delete_credential(session, credential_id)
    if deleted is None:
        raise NotFound(f"no credential {credential_id}", field="credential_id")
    withdraw_cached_rights(session)
    return _shown(deleted)


def rotate(session: Session, credential_id: int) -> CredentialIssued:
    """Replace a credential by a new token of the same role, vehicle and label (no grace)."""
    old = revoke(session, credential_id)
    return issue(session, old.role, old.vehicle_id, old.label)


def withdraw_cached_rights(session: Session) -> None:
    """Tell every process's :class:`TokenCache` (at its next check) that what it holds may be
    out of date; call it in the transaction that withdraws or changes a right."""
    repository.raise_generation(session)


def read_generation(session: Session) -> int:
    """The database's auth generation, for :meth:`TokenCache.observe`."""
    return repository.read_generation(session)


def _shown(row: Row) -> CredentialOut:
    return CredentialOut(credential_id=row.id, role=row.role, vehicle_id=row.vehicle_id,
                         label=row.label, created_at=row.created_at)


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
    credential_id, role, vehicle_id, decommissioned_at = found
    if decommissioned_at is not None:
        raise Forbidden(f"vehicle {vehicle_id!r} was decommissioned at "
                        f"{decommissioned_at.isoformat()}; it uploads no more data")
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

    Staleness bound: every change made through the service that withdraws a right raises the
    database's auth generation in its own transaction. A caller asks :meth:`check_due` before
    using the cache and, when it is due, reads the generation and hands it to
    :meth:`observe`, which empties the cache if the generation moved. A request served
    ``check_interval_s`` or more after such a change therefore either reads the generation
    itself or relies on a read that started after the change committed: the change holds on
    every process within ``check_interval_s``. Each lookup is stored with the generation read
    in its own transaction, before the credential (:meth:`put`); one read under an older
    generation than the cache has seen is dropped, so a lookup racing a revocation cannot
    put the revoked credential back. Edits behind the service's back (SQL that deletes a
    credential without raising the generation) hold within ``ttl_s``. Unknown tokens are not
    cached (a credential just created elsewhere works at once). Keys are hashes: the cache
    holds no token in clear. At most ``max_entries`` entries (expired ones are dropped first,
    then all).
    """

    ttl_s: float = 5.0
    check_interval_s: float = 0.5
    max_entries: int = 10_000
    clock: Callable[[], float] = time.monotonic
    _entries: dict[str, tuple[float, T]] = field(default_factory=dict, repr=False)
    _generation: int = -1
    _checked_at_s: float = -math.inf

    def check_due(self) -> bool:
        """Whether the generation was last read (from the start of that read) too long ago."""
        return self.clock() >= self._checked_at_s + self.check_interval_s

    def observe(self, generation: int, read_started_s: float) -> None:
        """Take the generation read by a read that started at ``read_started_s`` (this clock)."""
        self._advance(generation)
        self._checked_at_s = max(self._checked_at_s, read_started_s)

    def get(self, token: str) -> T | None:
        """The value cached for ``token`` if it is younger than ``ttl_s``, else None."""
        entry = self._entries.get(hash_token(token))
        if entry is None or entry[0] <= self.clock():
            return None
        return entry[1]

    def put(self, token: str, value: T, generation: int) -> None:
        """Cache ``value``, read under ``generation``, unless the cache has seen a newer one."""
        if generation < self._generation:
            return
        self._advance(generation)
        now = self.clock()
        if len(self._entries) >= self.max_entries:
            self._entries = {k: e for k, e in self._entries.items() if e[0] > now}
            if len(self._entries) >= self.max_entries:
                self._entries.clear()
        self._entries[hash_token(token)] = (now + self.ttl_s, value)

    def _advance(self, generation: int) -> None:
        if generation > self._generation:
            self._entries.clear()
            self._generation = generation
