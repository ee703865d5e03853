"""uvicorn's httptools protocol with a deadline and a size limit on each request head.

uvicorn closes idle keep-alive connections (``--timeout-keep-alive``) but waits for ever on a
request head that never completes, and httptools buffers a head of any size: a few clients
that open connections and send half a header hold them for good, and with
``--limit-concurrency N`` the N-th such client locks every other caller out (503). This
protocol, which ``ridewatch serve`` runs instead of uvicorn's own (``http=``), adds:

* ``RIDEWATCH_HEADER_TIMEOUT_S``: a connection must complete a request head that long after it
  opens, and each further request's head that long after its first byte (the time between
  requests is the keep-alive timeout's); otherwise 408 and close. The clock is not reset by
  data, so a client dribbling a byte at a time is cut off too.
* ``RIDEWATCH_MAX_HEADER_BYTES``: a head larger than that (request line and headers) is 431
  and close; an incomplete head is measured by the bytes received, so httptools never buffers
  more than that plus one read.

A body is the app's to time (:func:`app.api.body.read_body`, ``RIDEWATCH_BODY_TIMEOUT_S``).
The refusals carry the contract's error body.
"""

from __future__ import annotations

import asyncio
from http import HTTPStatus
from typing import Any

import orjson
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from app.core.config import get_settings
from app.core.errors import HeadersTooLarge, RequestTimeout, RidewatchError

#: What ``ridewatch serve`` passes to uvicorn as ``http``.
PROTOCOL_PATH = f"{__name__}:GuardedHttpToolsProtocol"
#: uvicorn's C HTTP parser (the one this protocol extends) and event loop (uvicorn[standard]),
#: named so that a missing one fails rather than falling back.
UVICORN_HTTP, UVICORN_LOOP = "httptools", "uvloop"


class GuardedHttpToolsProtocol(HttpToolsProtocol):
    """:class:`HttpToolsProtocol` with a head deadline and a head size limit (module doc)."""

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        settings = get_settings()
        self.header_timeout_s = settings.header_timeout_s
        self.max_header_bytes = settings.max_header_bytes
        self._head_timer: asyncio.TimerHandle | None = None
        self._in_head = True  # the bytes arriving now belong to a request head
        self._head_bytes = 0

    def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
        super().connection_made(transport)
        self._start_head_timer()

    def connection_lost(self, exc: Exception | None) -> None:
        self._cancel_head_timer()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self.transport.is_closing():  # refused: the rest is not read
            return
        if self._in_head:
            self._head_bytes += len(data)
        super().data_received(data)
        if self._in_head and self._head_bytes > self.max_header_bytes:
            self._refuse(HeadersTooLarge(self._too_large()))

    def on_message_begin(self) -> None:
        super().on_message_begin()
        if self._head_timer is None:
            self._start_head_timer()

    def on_headers_complete(self) -> None:
        self._in_head = False
        self._cancel_head_timer()
        head_bytes = len(self.url) + sum(len(n) + len(v) + 4 for n, v in self.headers)
        if head_bytes > self.max_header_bytes:
            error = HeadersTooLarge(self._too_large())
            self._refuse(error)
            raise error  # stops the parser (uvicorn's 400 for it is skipped: already closing)
        super().on_headers_complete()

    def on_message_complete(self) -> None:
        super().on_message_complete()
        self._in_head, self._head_bytes = True, 0

    def send_400_response(self, msg: str) -> None:
        if not self.transport.is_closing():
            super().send_400_response(msg)

    def _start_head_timer(self) -> None:
        self._cancel_head_timer()
        self._head_timer = self.loop.call_later(self.header_timeout_s, self._head_timed_out)

    def _cancel_head_timer(self) -> None:
        if self._head_timer is not None:
            self._head_timer.cancel()
            self._head_timer = None

    def _head_timed_out(self) -> None:
        self._head_timer = None
        self._refuse(RequestTimeout(f"the request head did not arrive within "
                                    f"{self.header_timeout_s:g} s"))

    def _too_large(self) -> str:
        return f"the request head is over the limit of {self.max_header_bytes} bytes"

    def _refuse(self, error: RidewatchError) -> None:
        """Answer ``error`` in the contract's body and close, without involving the app."""
        if self.transport.is_closing():
            return
        body = orjson.dumps({"error": {"code": error.code, "message": error.message}})
        status = HTTPStatus(error.status_code)
        self.transport.write(
            f"HTTP/1.1 {status.value} {status.phrase}\r\ncontent-type: application/json\r\n"
            f"content-length: {len(body)}\r\nconnection: close\r\n\r\n".encode() + body)
        self.transport.close()
