"""The request middleware: a request id in and out, one JSON log line and the metrics per request.

A pure ASGI middleware (no body buffering). The id is the caller's ``X-Request-ID`` if it is a
short, plain token (letters, digits, ``._:-``, at most :data:`MAX_REQUEST_ID_CHARS`) that holds
no credential (neither one of our token prefixes, nor the environment's admin token, nor the
random part of the request's own bearer token), else a new random one: a gateway that sends its
token there by mistake must not have it written to the log. The id is sent back in
``X-Request-ID`` and set in :data:`app.ops.logging.REQUEST_ID` for every line logged while the
request is served. The request line holds the method, the route's path template (never the raw
path, which may hold ids, nor the query string or headers, which may hold credentials), the
status and ``duration_ms``.

An answer sent before the request's body has fully arrived (401 before reading, 413 on a
declared length, 408) carries ``Connection: close``, so that uvicorn closes the connection
rather than read and discard the rest of a body that may be a gigabyte long.
"""

from __future__ import annotations

import logging
import re
import time
import uuid

from pydantic import SecretStr
from starlette.datastructures import Headers, MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.api.body import has_body
from app.api.errors import ERROR_CODE_STATE
from app.ops.logging import REQUEST_ID
from app.ops.metrics import Metrics

log = logging.getLogger("ridewatch.request")
REQUEST_ID_HEADER = "x-request-id"
#: Longest caller-chosen request id kept (a UUID is 36).
MAX_REQUEST_ID_CHARS = 64
_PLAIN_ID = re.compile(rf"[A-Za-z0-9._:-]{{1,{MAX_REQUEST_ID_CHARS}}}")
#: How every token the service issues begins (``rwd_`` device, ``rwk_`` API key).
_TOKEN_PREFIX = re.compile(r"(?i)rw[dk]_")


def request_id_of(scope: Scope, admin_token: SecretStr | None = None) -> str:
    """The caller's request id if plain and not credential-shaped, else a new one (32 hex)."""
    headers = Headers(scope=scope)
    text = headers.get(REQUEST_ID_HEADER, "")
    if _PLAIN_ID.fullmatch(text) and not _TOKEN_PREFIX.search(text) and not any(
            secret in text for secret in _secrets_of(headers, admin_token)):
        return text
    return uuid.uuid4().hex


def _secrets_of(headers: Headers, admin_token: SecretStr | None) -> list[str]:
    """The admin token and the request's own bearer credential (its random part)."""
    scheme, _, presented = headers.get("authorization", "").partition(" ")
    presented = presented.strip() if scheme.lower() == "bearer" else ""
    random_part = presented[4:] if _TOKEN_PREFIX.match(presented) else presented
    return [s for s in (admin_token.get_secret_value() if admin_token else "", random_part) if s]


def route_template(scope: Scope) -> str:
    """The matched route's path template, ``unmatched`` if none matched."""
    return getattr(scope.get("route"), "path", None) or "unmatched"


class RequestMiddleware:
    def __init__(self, app: ASGIApp, metrics: Metrics, admin_token: SecretStr | None = None):
        self.app = app
        self.metrics = metrics
        self.admin_token = admin_token

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        request_id = request_id_of(scope, self.admin_token)
        context = REQUEST_ID.set(request_id)
        started = time.perf_counter()
        status = 500  # unless a response starts: the app raised
        body_pending = has_body(Headers(scope=scope))

        async def receive_tracked() -> Message:
            nonlocal body_pending
            message = await receive()
            if message["type"] != "http.request" or not message.get("more_body", False):
                body_pending = False
            return message

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                headers = MutableHeaders(scope=message)
                headers["X-Request-ID"] = request_id
                if body_pending:
                    headers["Connection"] = "close"
            await send(message)

        try:
            await self.app(scope, receive_tracked, send_with_id)
        finally:
            duration_s = time.perf_counter() - started
            route = route_template(scope)
            self.metrics.observe(scope["method"], route, status, duration_s,
                                 scope.get("state", {}).get(ERROR_CODE_STATE))
            log.info("request", extra={"fields": {
                "method": scope["method"], "path": route, "status": status,
                "duration_ms": round(1e3 * duration_s, 3)}})
            REQUEST_ID.reset(context)
