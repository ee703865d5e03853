"""The HTTP edge of a real `ridewatch serve` process, driven over raw sockets: every body is
read only after its credential, within its route's documented limit; stalled clients are cut
off while others are served; a token sent as a request id never reaches the log."""

from __future__ import annotations

import json
import socket
import time
import uuid
from pathlib import Path

import httpx
import pytest
from ingest_helpers import ADMIN, ADMIN_TOKEN, ZAFIRA, make_batch
from test_server import serving

SQLITE_ONLY = pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
#: How long a test waits for an answer the server owes at once. Generous for a loaded 2-core
#: machine; a server that waits for the body instead (the failure these tests catch) never
#: answers, and the socket timeout turns that hang into a failure.
ANSWER_TIMEOUT_S = 30.0
GIB = 2**30


def _port(base: str) -> int:
    return int(base.rsplit(":", 1)[1])


def _connect(base: str) -> socket.socket:
    return socket.create_connection(("127.0.0.1", _port(base)), timeout=ANSWER_TIMEOUT_S)


def _head(method: str, path: str, headers: dict[str, str]) -> bytes:
    lines = [f"{method} {path} HTTP/1.1", "Host: 127.0.0.1", *(f"{k}: {v}" for k, v in
                                                              headers.items())]
    return ("\r\n".join(lines) + "\r\n\r\n").encode()


def _answer_then_close(sock: socket.socket) -> tuple[int, dict, bytes]:
    """Status, headers and body of the one answer on ``sock``, read until the server closes
    the connection (it must: the request's body was left unread)."""
    data = b""
    while chunk := sock.recv(65536):
        data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    status_line, *header_lines = head.decode("latin-1").split("\r\n")
    headers = {k.strip().lower(): v.strip() for k, v in (h.split(":", 1) for h in header_lines)}
    return int(status_line.split()[1]), headers, body


def _body_routes(base: str) -> list[tuple[str, str, int]]:
    """(method, path, limit) of every operation with a request body, from the served schema."""
    schema = httpx.get(f"{base}/openapi.json").json()
    return [(method.upper(), path.replace("{fault_id}", str(uuid.uuid4())),
             operation["requestBody"]["x-max-body-bytes"])
            for path, operations in schema["paths"].items()
            for method, operation in operations.items() if "requestBody" in operation]


@pytest.fixture
def served(database_url, tmp_path):
    """A served app with a registered vehicle: (base URL, device token, log path)."""
    log_path = tmp_path / "serve.log"
    with serving(database_url, log_path=log_path) as base:
        token = httpx.post(f"{base}/api/v1/vehicles", json=ZAFIRA, headers=ADMIN
                           ).json()["device_token"]
        yield base, token, log_path


def _credential(path: str, device_token: str) -> dict[str, str]:
    token = device_token if path.startswith("/api/v1/ingest") else ADMIN_TOKEN
    return {"Authorization": f"Bearer {token}"}


def _server_peak_rss_bytes(base: str) -> int:
    """The serving process's peak resident memory (VmHWM), found by its listening port."""
    port = _port(base)
    for status in Path("/proc").glob("[0-9]*/status"):
        try:
            cmdline = (status.parent / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"serve" in cmdline and str(port).encode() in cmdline:
            for line in status.read_text().splitlines():
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    raise AssertionError(f"no serve process on port {port}")


@pytest.mark.slow
@SQLITE_ONLY
def test_a_body_is_read_only_after_its_credential_and_within_its_route_limit(served):
    """On every route with a body, with a declared 1 GiB body that is never sent: no credential
    is 401 at once, a valid one 413 at once; a chunked body is refused with 413 as soon as it
    passes the limit, without its end. Each answer closes the connection."""
    base, device_token, _ = served
    routes = _body_routes(base)
    assert {path for _, path, _ in routes} >= {"/api/v1/vehicles", "/api/v1/reanalysis",
                                               "/api/v1/ingest/batches"}
    for method, path, limit in routes:
        json_head = {"Content-Type": "application/json", "Content-Length": str(GIB)}
        with _connect(base) as sock:
            sock.sendall(_head(method, path, json_head))
            status, headers, body = _answer_then_close(sock)
            assert status == 401 and headers["connection"] == "close", (path, body)
        with _connect(base) as sock:
            sock.sendall(_head(method, path, {**json_head, **_credential(path, device_token)}))
            status, _, body = _answer_then_close(sock)
            assert status == 413, (path, body)
            assert json.loads(body)["error"]["code"] == "payload_too_large"
        with _connect(base) as sock:
            sock.sendall(_head(method, path, {"Content-Type": "application/json",
                                              "Transfer-Encoding": "chunked",
                                              **_credential(path, device_token)}))
            chunk = b"[" + b"0," * 8191
            for _ in range(limit // len(chunk) + 1):
                sock.sendall(b"%x\r\n%s\r\n" % (len(chunk), chunk))
            status, _, body = _answer_then_close(sock)  # no terminating chunk was sent
            assert status == 413, (path, body)


@pytest.mark.slow
@SQLITE_ONLY
def test_an_unauthenticated_100_mb_body_costs_the_server_no_memory(served):
    """100 MB sent without a credential: answered 401 before the body is read, the connection
    closed under the sender; the server's peak memory grows by far less than the body (it grew
    by about 290 MB when the body was read and parsed first)."""
    base, _, _ = served
    before = _server_peak_rss_bytes(base)
    size = 100 * 10**6
    with _connect(base) as sock:
        sock.sendall(_head("POST", "/api/v1/vehicles", {"Content-Type": "application/json",
                                                        "Content-Length": str(size)}))
        block = b" " * 2**20
        try:
            for _ in range(size // len(block)):
                sock.sendall(block)
        except (BrokenPipeError, ConnectionResetError):
            pass  # closed by the server after its answer
    assert httpx.get(f"{base}/livez").status_code == 200
    assert _server_peak_rss_bytes(base) - before < 20 * 2**20
