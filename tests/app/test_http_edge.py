"""The HTTP edge of a real `ridewatch serve` process, driven over raw sockets: every body is
read only after its credential, within its route's documented limit; stalled clients are cut
off while others are served; a token sent as a request id never reaches the log."""

from __future__ import annotations

import json
import select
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
        status, body = _chunked_past_the_limit(base, method, path, limit,
                                               _credential(path, device_token))
        assert status == 413, (path, body)


def _chunked_past_the_limit(base: str, method: str, path: str, limit: int,
                            credential: dict[str, str], attempts: int = 3) -> tuple[int, bytes]:
    """(status, body) of a chunked body sent past ``limit`` without its end. The sender stops
    once the answer is in, but a chunk already on its way when the server closes makes the
    server's kernel reset the connection, and ours then drops the answer unread: that race
    (seen once in a CI run, ConnectionResetError) is the client's, so such an attempt is made
    again, up to ``attempts`` times."""
    for _ in range(attempts - 1):
        try:
            return _chunked_once(base, method, path, limit, credential)
        except ConnectionResetError:
            pass
    return _chunked_once(base, method, path, limit, credential)


def _chunked_once(base: str, method: str, path: str, limit: int,
                  credential: dict[str, str]) -> tuple[int, bytes]:
    """One attempt of :func:`_chunked_past_the_limit`."""
    chunk = b"[" + b"0," * 8191
    with _connect(base) as sock:
        sock.sendall(_head(method, path, {"Content-Type": "application/json",
                                          "Transfer-Encoding": "chunked", **credential}))
        for _ in range(limit // len(chunk) + 1):
            if select.select([sock], [], [], 0)[0]:  # stop once the answer is in
                break
            sock.sendall(b"%x\r\n%s\r\n" % (len(chunk), chunk))
        status, _, body = _answer_then_close(sock)  # no terminating chunk was sent
        return status, body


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


@pytest.mark.slow
@SQLITE_ONLY
def test_a_token_sent_as_request_id_never_reaches_the_log(served):
    """A gateway that puts its token (whole, or without its prefix) or the admin token in
    X-Request-ID gets a fresh id; so do ids with a token prefix, too long, or with characters
    outside letters, digits and ``._:-``; a plain one is kept. The log holds no token."""
    base, device_token, log_path = served
    refused = [device_token, ADMIN_TOKEN, f"trace-{ADMIN_TOKEN}", device_token[4:],
               "x.rwk_abc", "a" * 65, "id with spaces", "id/slash"]
    for request_id in refused + ["gw-0007:upload.42"]:
        response = httpx.post(f"{base}/api/v1/ingest/batches", content=json.dumps(make_batch()),
                              headers={"Authorization": f"Bearer {device_token}",
                                       "Content-Type": "application/json",
                                       "X-Request-ID": request_id})
        assert response.status_code in (200, 201)
        answered = response.headers["X-Request-ID"]
        if request_id in refused:
            assert answered != request_id and len(answered) == 32 and int(answered, 16) >= 0
        else:
            assert answered == request_id
    while log_path.read_text().count("/api/v1/ingest/batches") < len(refused) + 1:
        time.sleep(0.05)  # the request lines reach the log (pytest-timeout bounds the wait)
    text = log_path.read_text()
    assert device_token not in text and device_token[4:] not in text and ADMIN_TOKEN not in text
    assert '"request_id": "gw-0007:upload.42"' in text


def _stall(base: str, data: bytes) -> tuple[socket.socket, float]:
    sock = _connect(base)
    sock.sendall(data)
    return sock, time.monotonic()


@pytest.mark.slow
@SQLITE_ONLY
def test_stalled_clients_are_cut_off_after_the_timeouts_and_the_service_goes_on(database_url):
    """`serve --limit-concurrency 20` with 1 s header and body timeouts: 20 clients that stall
    (half a header, a header dribbled a byte at a time, half an upload's body) once held every
    connection slot for good, so everyone else got 503. Each is now answered (408, or 503 with
    Retry-After for an upload's body, which a gateway retries) and disconnected no sooner than
    its timeout, and then others are served. Heads over the size
    limit, complete or not, are 431 and closed."""
    timeout_s = 1.0
    env = {"RIDEWATCH_HEADER_TIMEOUT_S": str(timeout_s), "RIDEWATCH_BODY_TIMEOUT_S": str(timeout_s),
           "RIDEWATCH_MAX_HEADER_BYTES": "4096"}
    with serving(database_url, "--limit-concurrency", "20", extra_env=env) as base:
        token = httpx.post(f"{base}/api/v1/vehicles", json=ZAFIRA, headers=ADMIN
                           ).json()["device_token"]
        body = json.dumps(make_batch()).encode()
        upload_head = _head("POST", "/api/v1/ingest/batches", {
            "Authorization": f"Bearer {token}", "Content-Type": "application/json",
            "Content-Length": str(len(body))})
        stalled = [_stall(base, b"POST /api/v1/ingest/batches HTTP/1.1\r\nHost: x\r\nContent-Le")
                   for _ in range(17)]
        stalled += [_stall(base, upload_head + body[:len(body) // 2]) for _ in range(2)]
        dribbler, dribble_started = _stall(base, b"G")
        for byte in b"ET /livez HTTP/1.1\r\nHost: x\r\n":  # never ends its head
            try:
                dribbler.sendall(bytes([byte]))
            except (BrokenPipeError, ConnectionResetError):
                break  # cut off by the server
            time.sleep(timeout_s / 10)
        slow_bodies = stalled[17:]
        for sock, started in stalled + [(dribbler, dribble_started)]:
            status, _, answer = _answer_then_close(sock)
            # a slow upload body is 503 (the gateway retries it), a slow head 408
            expected = (503, "unavailable") if (sock, started) in slow_bodies else (
                408, "request_timeout")
            assert (status, json.loads(answer)["error"]["code"]) == expected
            assert time.monotonic() - started >= timeout_s
            sock.close()
        assert httpx.get(f"{base}/livez").status_code == 200
        for head in (_head("GET", "/livez", {"X-Filler": "x" * 5000}),  # complete, too large
                     b"GET /livez HTTP/1.1\r\nX-Filler: " + b"x" * 5000):  # never ends
            with _connect(base) as sock:
                sock.sendall(head)
                status, _, answer = _answer_then_close(sock)
                assert status == 431 and json.loads(answer)["error"]["code"] == "headers_too_large"
        assert httpx.get(f"{base}/livez").status_code == 200

