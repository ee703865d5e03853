"""Hostile input against the real app: bombs, deep or huge JSON, enormous numbers, wrong media
types, path traversal, SQL metacharacters and NUL in ids, slow clients, token handling."""

from __future__ import annotations

import copy
import gzip
import hmac
import json
import socket
import threading
import time
import tracemalloc
import zlib

import httpx
import pytest
from ingest_helpers import ADMIN, ADMIN_TOKEN, ZAFIRA, error_of, make_batch, post_batch, register
from sqlalchemy import select, text
from test_server import serving

from app.api import body as body_module
from app.auth import service as auth_service
from app.auth.service import hash_token
from app.core.config import CONTRACT_MAX_BODY_BYTES
from app.ingest.repository import missing_sequences
from app.models import Batch, Chunk, Credential

SQLITE_ONLY = pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
#: Strings that break naively built SQL, LIKE patterns, paths and JSON.
EVIL = ["x'; DROP TABLE batches; --", 'gw" OR "1"="1', "a\\b%_c", "../../etc/passwd",
        "%2e%2e%2f", "ü🚗\u2028"]


def _gzip_bomb(inflated_bytes: int) -> bytes:
    """Zeros compressed at level 9 (about 1000:1), built without holding the inflated bytes."""
    deflate, block = zlib.compressobj(9, zlib.DEFLATED, 16 + zlib.MAX_WBITS), bytes(2**20)
    return b"".join([deflate.compress(block) for _ in range(inflated_bytes // 2**20)]
                    + [deflate.flush()])


@SQLITE_ONLY
def test_gzip_bombs_are_413_within_bounded_memory(client, device_token):
    bomb = _gzip_bomb(256 * 2**20)  # 256 MiB inflated from ~250 KiB
    assert len(bomb) < CONTRACT_MAX_BODY_BYTES // 8
    tracemalloc.start()
    response = post_batch(client, device_token, bomb, headers={"Content-Encoding": "gzip"})
    peak_bytes = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert response.status_code == 413 and error_of(response)["code"] == "payload_too_large"
    assert peak_bytes < 4 * CONTRACT_MAX_BODY_BYTES  # the limit, not the bomb, bounds memory
    nested = zlib.compress(_gzip_bomb(16 * 2**20), wbits=16 + zlib.MAX_WBITS)
    response = post_batch(client, device_token, nested, headers={"Content-Encoding": "gzip"})
    assert response.status_code == 415  # one layer inflated: gzip bytes, not JSON


@SQLITE_ONLY
@pytest.mark.parametrize("body, status", [
    (b"[" * 100_000 + b"]" * 100_000, 415),              # nesting past any parser's depth
    (json.dumps({f"k{i}": i for i in range(100_000)}).encode(), 422),  # 100k unknown fields
    (b'{"samples": [' + b"0," * (CONTRACT_MAX_BODY_BYTES // 2) + b"0]}", 413),
], ids=["deep", "wide", "huge"])
def test_deep_wide_and_huge_json(client, device_token, body, status):
    """Each refused with its status, not a crash: the parser's depth limit, the validator
    (naming the first unknown field), the body limit; pytest-timeout bounds a stall."""
    response = post_batch(client, device_token, body)
    assert response.status_code == status, response.text


def _replace_first(body: dict, old: str, new: str) -> bytes:
    encoded = json.dumps(body)
    assert old in encoded
    return encoded.replace(old, new, 1).encode()


@SQLITE_ONLY
@pytest.mark.parametrize("old, new, field", [
    ('"samples": [', '"samples": [1e400, ', "channels[0].samples[0]"),
    ('"samples": [', '"samples": [-1e400, ', "channels[0].samples[0]"),
    ('"samples": [', '"samples": [1' + "0" * 400 + ", ", "channels[0].samples[0]"),
    ('"sample_rate_hz": 1000.0', '"sample_rate_hz": 1e400', "channels[0].sample_rate_hz"),
    ('"sequence": 1', '"sequence": 1' + "0" * 400, "sequence"),
    ('"sequence": 1', '"sequence": -1' + "0" * 400, "sequence"),
], ids=["1e400", "-1e400", "10**400", "rate-1e400", "sequence-10**400", "sequence--10**400"])
def test_enormous_numbers_are_422_naming_the_field(client, device_token, batch, old, new, field):
    response = post_batch(client, device_token, _replace_first(batch, old, new))
    assert response.status_code == 422, response.text
    assert error_of(response)["field"] == field


@SQLITE_ONLY
def test_an_integer_past_pythons_digit_limit_is_refused_not_a_crash(client, device_token, batch):
    response = post_batch(client, device_token,
                          _replace_first(batch, '"samples": [', '"samples": [' + "1" * 5000 + ","))
    assert response.status_code == 415, response.text


@SQLITE_ONLY
@pytest.mark.parametrize("headers", [
    {"Content-Type": "text/plain"}, {"Content-Type": "application/x-www-form-urlencoded"},
    {"Content-Type": "multipart/form-data; boundary=x"}, {"Content-Type": "application/xml"},
    {"Content-Type": "application/json", "Content-Encoding": "br"},
    {"Content-Type": "application/json", "Content-Encoding": "gzip, gzip"},
    {"Content-Type": "application/json", "Content-Encoding": "deflate"},
])
def test_wrong_media_types_are_415_and_store_nothing(client, device_token, batch, headers):
    response = post_batch(client, device_token, batch, headers=headers)
    assert response.status_code == 415 and error_of(response)["code"] == "unsupported_media_type"
    assert client.get("/api/v1/vehicles/zafira-001", headers=ADMIN
                      ).json()["batches"]["count"] == 0


@SQLITE_ONLY
@pytest.mark.parametrize("path", [
    "/api/v1/vehicles/..%2F..%2Fopenapi.json", "/api/v1/vehicles/%2e%2e",
    "/api/v1/vehicles/%2e%2e/%2e%2e/metrics", "/api/v1/vehicles/..%5c..%5cmetrics/health",
    "/api/v1/vehicles/zafira-001%2F..%2F..%2Fmetrics/faults",
])
def test_path_traversal_in_ids_reaches_nothing(client, device_token, path):
    response = client.get(path, headers=ADMIN)
    assert response.status_code == 404, response.text
    assert "ridewatch_http_requests" not in response.text and "openapi" not in response.text


def test_traversal_and_sql_in_a_registered_vehicle_id_are_422(client):
    for vehicle_id in ("../x", "x'; DROP TABLE vehicles; --", "a/b", ".hidden"):
        response = client.post("/api/v1/vehicles", json={**ZAFIRA, "vehicle_id": vehicle_id},
                               headers=ADMIN)
        assert response.status_code == 422 and error_of(response)["field"] == "vehicle_id"


def test_sql_metacharacters_in_every_string_field_are_stored_verbatim(client, database):
    """node_ids and the gateway_id carry SQL, LIKE, path and Unicode metacharacters; they are
    stored and read back byte for byte, and queries keyed on them find exactly them."""
    registration = copy.deepcopy(ZAFIRA)
    for node, evil in zip(registration["nodes"], EVIL):
        node["node_id"] = evil
    token = register(client, registration)
    described = client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).json()
    assert sorted(n["node_id"] for n in described["nodes"]) == sorted(EVIL[:3])
    for sequence, gateway_id in enumerate(EVIL, start=1):
        body = make_batch(sequence=sequence, seed=sequence,
                          started_at=f"2026-12-12T10:15:{sequence:02d}Z")
        body["gateway_id"] = gateway_id
        for channel, node in zip(body["channels"], registration["nodes"]):
            channel["node_id"] = node["node_id"]
        assert post_batch(client, token, body).status_code == 201
    with database.read() as session:
        assert sorted(session.scalars(select(Batch.gateway_id))) == sorted(EVIL)
        assert set(session.scalars(select(Chunk.node_id))) == set(EVIL[:3])
        for gateway_id in EVIL:  # a gateway's sequence query sees its own batch only
            assert missing_sequences(session, "zafira-001", gateway_id) == []
        assert session.execute(text("SELECT count(*) FROM batches")).scalar_one() == len(EVIL)


def test_nul_characters_are_refused_without_a_crash(client, device_token, batch):
    """PostgreSQL cannot store NUL in text: the answer is 422 there (stored on SQLite), never
    500."""
    batch["gateway_id"] = "gw\x00-7"
    assert post_batch(client, device_token, batch).status_code in (201, 422)
    for path in ("/api/v1/vehicles/%00", "/api/v1/vehicles/a%00b/health",
                 "/api/v1/vehicles/a%00b/faults"):
        assert client.get(path, headers=ADMIN).status_code in (404, 422)
    registration = {**ZAFIRA, "vehicle_id": "v2",
                    "nodes": [{**ZAFIRA["nodes"][2], "node_id": "c\x00an"}]}
    assert client.post("/api/v1/vehicles", json=registration, headers=ADMIN
                       ).status_code in (201, 422)


def test_fleet_prefix_is_literal_not_a_like_pattern(client):
    for vehicle_id in ("zafira-001", "zafira_002", "zafira.003"):
        register(client, {**ZAFIRA, "vehicle_id": vehicle_id})
    for prefix, expected in (("zafira_", ["zafira_002"]), ("zafira%", []), ("%", []),
                             ("_", []), ("zafira.", ["zafira.003"])):
        items = client.get("/api/v1/fleet", params={"prefix": prefix}, headers=ADMIN
                           ).json()["items"]
        assert [v["vehicle_id"] for v in items] == expected, prefix


def test_tokens_are_stored_only_as_hashes_and_compared_in_constant_time(client, database,
                                                                        monkeypatch):
    """The database holds SHA-256 digests only; a presented token is hashed and looked up by
    the digest (the comparison an attacker could time is on a hash they cannot steer), and
    the environment's admin token is compared with hmac.compare_digest."""
    token = register(client, ZAFIRA)
    with database.read() as session:
        rows = session.execute(select(Credential.__table__)).all()
    dumped = repr(rows)
    assert token not in dumped and token[4:] not in dumped and ADMIN_TOKEN not in dumped
    assert hash_token(token) in dumped
    compared, compare_digest = [], hmac.compare_digest
    monkeypatch.setattr(auth_service.hmac, "compare_digest",
                        lambda a, b: compared.append((a, b)) or compare_digest(a, b))
    assert client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).status_code == 200
    assert compared and all(len(a) == len(b) == 64 for a, b in compared)  # digests, not tokens
    for wrong in (ADMIN_TOKEN[:-1] + "x", "x" + ADMIN_TOKEN[1:], token[:-1] + "x"):
        response = client.get("/api/v1/vehicles/zafira-001",
                              headers={"Authorization": f"Bearer {wrong}"})
        assert response.status_code == 401


@pytest.mark.slow
@SQLITE_ONLY
def test_slow_clients_neither_block_others_nor_keep_idle_connections(database_url, tmp_path):
    """uvicorn under `ridewatch serve --timeout-keep-alive 1`: connections stuck in their
    headers do not hold up other requests (one event loop, no thread per connection): another
    request is answered while every stalled one is still open and unanswered, so before any
    header timeout could free the service; an idle keep-alive connection is closed by the
    server, not before the timeout. (Requests that never complete are cut off by the header
    and body timeouts: test_http_edge.py.) pytest-timeout bounds a hang."""
    with serving(database_url, "--timeout-keep-alive", "1",
                 log_path=tmp_path / "serve.log") as base:
        port = int(base.rsplit(":", 1)[1])
        slow = [socket.create_connection(("127.0.0.1", port)) for _ in range(20)]
        for s in slow:
            s.sendall(b"POST /api/v1/ingest/batches HTTP/1.1\r\nHost: x\r\nContent-Le")
        assert httpx.get(f"{base}/livez", timeout=None).status_code == 200
        for s in slow:  # nothing sent to them yet: no timeout had fired (a 408 and a close)
            s.setblocking(False)
            with pytest.raises(BlockingIOError):
                s.recv(4096)
        idle = socket.create_connection(("127.0.0.1", port))
        idle.sendall(b"GET /livez HTTP/1.1\r\nHost: x\r\n\r\n")
        answer = b""
        while not answer.endswith(b"}"):  # the whole response, JSON body last
            answer += idle.recv(4096)
        assert answer.startswith(b"HTTP/1.1 200")
        started = time.perf_counter()
        assert idle.recv(4096) == b""  # closed by the server
        assert time.perf_counter() - started > 0.5  # kept alive for (about) its second
        for s in slow + [idle]:
            s.close()


@SQLITE_ONLY
def test_many_empty_gzip_members_are_413_inflated_off_the_event_loop(client, device_token,
                                                                     monkeypatch):
    """2 MB of empty gzip members (they once cost the square of the body, on the event loop):
    refused after the member limit, inflated in a worker thread while the loop serves on."""
    threads, inflate = [], body_module.gunzip_limited

    def spy(*args, **kwargs):
        threads.append(threading.get_ident())
        return inflate(*args, **kwargs)

    monkeypatch.setattr(body_module, "gunzip_limited", spy)
    members = gzip.compress(b"") * 100_000
    response = post_batch(client, device_token, members, headers={"Content-Encoding": "gzip"})
    assert response.status_code == 413 and "members" in error_of(response)["message"]
    assert threads and threads[0] != client.portal.call(threading.get_ident)


@SQLITE_ONLY
@pytest.mark.parametrize("form, status", [
    ("&".join(f"f{i}=x" for i in range(21)), 422),    # more fields than any form holds
    ("api_key=" + "x" * 30_000, 413),                   # over the forms' limit
])
def test_sign_in_forms_over_their_bounds_are_a_clear_4xx(client, form, status):
    response = client.post("/dashboard/login", content=form, follow_redirects=False,
                           headers={"Content-Type": "application/x-www-form-urlencoded"})
    assert response.status_code == status, response.text
    assert error_of(response)["code"] in ("invalid", "payload_too_large")
