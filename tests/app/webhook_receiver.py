"""A real HTTP receiver of webhooks on loopback for the tests: a threaded http.server that
records every request and answers the statuses it is told to, then 200."""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import http.server
import json
import threading
from dataclasses import dataclass, field


@dataclass
class Received:
    headers: dict[str, str]
    raw: bytes

    @property
    def body(self) -> dict:
        return json.loads(self.raw)

    def signed_with(self, secret: str) -> bool:
        """Whether X-Ridewatch-Signature is the HMAC-SHA256 of the raw body under ``secret``,
        computed here independently of the service."""
        expected = "sha256=" + hmac.new(secret.encode(), self.raw, hashlib.sha256).hexdigest()
        return hmac.compare_digest(expected, self.headers.get("x-ridewatch-signature", ""))


@dataclass
class Receiver:
    url: str
    answers: list[int] = field(default_factory=list)  #: statuses to answer first, in order
    received: list[Received] = field(default_factory=list)
    answered: list[int] = field(default_factory=list)
    #: when set: the first request waits until it is set (a receiver hung mid-delivery)
    hold_first: threading.Event | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)
    arrived: threading.Condition = field(init=False)

    def __post_init__(self):
        self.arrived = threading.Condition(self.lock)

    def wait_until_received(self, n: int, timeout_s: float) -> None:
        """Until ``n`` requests have arrived, answered or not."""
        with self.arrived:
            assert self.arrived.wait_for(lambda: len(self.received) >= n, timeout_s)

    def wait_for(self, n: int, timeout_s: float) -> list[Received]:
        """The requests once at least ``n`` answered 2xx have arrived (a condition, not a
        sleep; ``timeout_s`` only turns a hang into a failure)."""
        with self.arrived:
            assert self.arrived.wait_for(
                lambda: sum(200 <= s < 300 for s in self.answered) >= n, timeout_s), \
                f"{self.answered} answered"
            return list(self.received)

    def delivered(self) -> list[Received]:
        """The requests answered 2xx, in arrival order."""
        with self.lock:
            return [r for r, s in zip(self.received, self.answered) if 200 <= s < 300]


@contextlib.contextmanager
def receiving(answers: list[int] | None = None, location: str = "http://127.0.0.1:9/elsewhere",
              hold_first: threading.Event | None = None):
    """A receiver on 127.0.0.1 at a free port; ``answers`` and ``hold_first`` as in
    :class:`Receiver`; a 3xx answer points at ``location``."""
    receiver: Receiver

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_POST(self):  # noqa: N802 - http.server's name
            raw = self.rfile.read(int(self.headers.get("content-length", 0)))
            with receiver.arrived:
                status = receiver.answers.pop(0) if receiver.answers else 200
                receiver.received.append(Received({k.lower(): v for k, v in
                                                   self.headers.items()}, raw))
                receiver.answered.append(status)
                receiver.arrived.notify_all()
                first = len(receiver.received) == 1
            if first and receiver.hold_first is not None:
                receiver.hold_first.wait()
            self.send_response(status)
            if 300 <= status < 400:
                self.send_header("Location", location)
            self.send_header("Content-Length", "0")
            self.end_headers()

        def log_message(self, *args):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    receiver = Receiver(f"http://127.0.0.1:{server.server_address[1]}/hooks/ridewatch",
                        list(answers or []), hold_first=hold_first)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield receiver
    finally:
        server.shutdown()
        server.server_close()
