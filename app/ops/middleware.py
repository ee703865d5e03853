"""The request middleware: a request id in and out, one JSON log line and the metrics per request.

A pure ASGI middleware (no body buffering). The id is the caller's ``X-Request-ID`` if it is a
short, plain token (letters, digits, ``._:-``, at most 128), else a new random one; it is sent
back in ``X-Request-ID`` and set in :data:`app.ops.logging.REQUEST_ID` for every line logged
while the request is served. The request line holds the method, the route's path template
(never the raw path, which may hold ids, nor the query string or headers, which may hold
credentials), the status and ``duration_ms``.
"""

from __future__ import annotations

import logging
import re
import time
import uuid

from starlette.datastructures import MutableHeaders
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app.ops.logging import REQUEST_ID
from app.ops.metrics import Metrics

log = logging.getLogger("ridewatch.request")
REQUEST_ID_HEADER = "x-request-id"
_PLAIN_ID = re.compile(r"[A-Za-z0-9._:-]{1,128}")


def request_id_of(scope: Scope) -> str:
    """The caller's request id if plain, else a new one (32 hex digits)."""
    for name, value in scope.get("headers", ()):
        if name == REQUEST_ID_HEADER.encode():
            text = value.decode("latin-1")
            if _PLAIN_ID.fullmatch(text):
                return text
            break
    return uuid.uuid4().hex


def route_template(scope: Scope) -> str:
    """The matched route's path template, ``unmatched`` if none matched."""
    return getattr(scope.get("route"), "path", None) or "unmatched"


class RequestMiddleware:
    def __init__(self, app: ASGIApp, metrics: Metrics):
        self.app = app
        self.metrics = metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        request_id = request_id_of(scope)
        context = REQUEST_ID.set(request_id)
        started = time.perf_counter()
        status = 500  # unless a response starts: the app raised

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = message["status"]
                MutableHeaders(scope=message)["X-Request-ID"] = request_id
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        finally:
            duration_s = time.perf_counter() - started
            route = route_template(scope)
            self.metrics.observe(scope["method"], route, status, duration_s)
            log.info("request", extra={"fields": {
                "method": scope["method"], "path": route, "status": status,
                "duration_ms": round(1e3 * duration_s, 3)}})
            REQUEST_ID.reset(context)
