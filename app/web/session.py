"""Sign-in sessions of the dashboard page: a signed cookie, a per-session CSRF token.

The cookie never holds the API key. It holds ``{role, credential id, key tag, expiry, nonce}``,
signed with HMAC-SHA256 under the server's session secret; the key tag is an HMAC of the key's
stored hash, so a revoked key (row gone) or a rotated ``RIDEWATCH_ADMIN_TOKEN`` ends its
sessions at once. The cookie is ``HttpOnly``, ``SameSite=Strict`` and ``Secure`` when served over
https. Every form carries ``csrf_token`` = HMAC(secret, "csrf:" + nonce), checked on POST; the
sign-in form, before any session, pairs its token with a short-lived cookie of its own.

The secret comes from ``RIDEWATCH_SESSION_SECRET``, required when several workers serve the page
(:func:`require_shared_secret`), so that they share sessions; without it a single process draws
a random one, and sessions end when it restarts.
"""

from __future__ import annotations

import base64
import hashlib
import hmac
import json
import secrets
import time
from dataclasses import dataclass

from pydantic import Field, SecretStr
from pydantic_settings import BaseSettings, SettingsConfigDict
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.auth.service import Principal, hash_token
from app.core.errors import InvalidInput
from app.models import Credential

SESSION_COOKIE = "rw_session"
LOGIN_COOKIE = "rw_login"
SESSION_TTL_S = 8 * 3600
LOGIN_TTL_S = 600


class WebSettings(BaseSettings):
    """The page's own settings (environment variables prefixed ``RIDEWATCH_``)."""

    model_config = SettingsConfigDict(env_prefix="RIDEWATCH_", extra="ignore")

    session_secret: SecretStr | None = Field(
        None, min_length=32, description="Key that signs session cookies (32+ characters).")


def session_secret(settings: WebSettings | None = None) -> bytes:
    settings = settings or WebSettings()
    if settings.session_secret is not None:
        return settings.session_secret.get_secret_value().encode()
    return secrets.token_bytes(32)


def require_shared_secret(workers: int, settings: WebSettings | None = None) -> None:
    """Refuse (:class:`InvalidInput`, one line) several worker processes without
    ``RIDEWATCH_SESSION_SECRET``: each would draw its own secret, and a session signed by one
    would be refused by the others (most sign-ins would fail)."""
    settings = settings or WebSettings()
    if workers > 1 and settings.session_secret is None:
        raise InvalidInput(f"set RIDEWATCH_SESSION_SECRET (32+ characters) to serve with "
                           f"{workers} workers: each would otherwise sign sessions with its own "
                           f"random secret")


def _mac(secret: bytes, message: str) -> str:
    return hmac.new(secret, message.encode(), hashlib.sha256).hexdigest()


def _b64(data: bytes) -> str:
    return base64.urlsafe_b64encode(data).rstrip(b"=").decode()


def _unb64(text: str) -> bytes:
    return base64.urlsafe_b64decode(text + "=" * (-len(text) % 4))


@dataclass(frozen=True)
class WebSession:
    """A verified session: who, and the nonce its CSRF token derives from."""

    principal: Principal
    nonce: str

    def csrf_token(self, secret: bytes) -> str:
        return _mac(secret, f"csrf:{self.nonce}")


def _key_tag(secret: bytes, token_hash: str) -> str:
    return _mac(secret, f"key:{token_hash}")[:32]


def _stored_hash(session: Session, principal: Principal,
                 admin_token_hash: str | None) -> str | None:
    if principal.credential_id is None:
        return admin_token_hash if principal.role == "admin" else None
    return session.execute(select(Credential.token_hash).where(
        Credential.id == principal.credential_id, Credential.role == principal.role)
    ).scalar_one_or_none()


def issue(secret: bytes, principal: Principal, api_key: str, now_s: float | None = None) -> str:
    """The cookie value of a new session for ``principal`` (signed in with ``api_key``)."""
    payload = {"r": principal.role, "c": principal.credential_id,
               "t": _key_tag(secret, hash_token(api_key)),
               "e": int((now_s or time.time()) + SESSION_TTL_S), "n": secrets.token_urlsafe(16)}
    body = _b64(json.dumps(payload, separators=(",", ":")).encode())
    return f"{body}.{_mac(secret, body)}"


def verify(secret: bytes, cookie: str | None, session: Session, admin_token_hash: str | None,
           now_s: float | None = None) -> WebSession | None:
    """The session of a cookie, or None if absent, forged, expired or its key is gone."""
    if not cookie or "." not in cookie:
        return None
    body, mac = cookie.rsplit(".", 1)
    if not hmac.compare_digest(mac, _mac(secret, body)):
        return None
    try:
        p = json.loads(_unb64(body))
        principal = Principal(p["r"], p["c"])
        expires, tag, nonce = int(p["e"]), str(p["t"]), str(p["n"])
    except (ValueError, KeyError, TypeError):
        return None
    if expires < (now_s or time.time()) or principal.role not in ("reader", "admin"):
        return None
    stored = _stored_hash(session, principal, admin_token_hash)
    if stored is None or not hmac.compare_digest(tag, _key_tag(secret, stored)):
        return None
    return WebSession(principal, nonce)


def login_token(secret: bytes, login_nonce: str) -> str:
    """The sign-in form's CSRF token, paired with the ``rw_login`` cookie's nonce."""
    return _mac(secret, f"login:{login_nonce}")


def tokens_match(given: str | None, expected: str) -> bool:
    return given is not None and hmac.compare_digest(given, expected)
