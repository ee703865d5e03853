"""Batch upload against the contract's response table, on SQLite and PostgreSQL."""

from __future__ import annotations

import copy
import datetime as dt
import json

import numpy as np
import pytest
from ingest_helpers import ADMIN, ZAFIRA, error_of, make_batch, post_batch, register

from app.ingest.repository import read_channel
from app.models import AnalysisWork, Batch

T0 = dt.datetime(2026, 12, 12, 10, 15, 30, tzinfo=dt.UTC)
G_MS2 = 9.80665  # standard gravity (CGPM 1901), m/s^2


def stored_count(client) -> int:
    return client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).json()["batches"]["count"]


def channel(database, sensor, position, start=T0, end=T0 + dt.timedelta(seconds=60)):
    with database.read() as session:
        segments = read_channel(session, "zafira-001", sensor, position, start, end)
    return segments


def test_stored_batch_reads_back_as_sent(client, device_token, batch, database):
    response = post_batch(client, device_token, batch)
    assert response.status_code == 201, response.text
    assert response.json() == {"batch_id": batch["batch_id"], "status": "stored",
                               "samples": 1000 + 1000 + 10}
    (accel,) = channel(database, "accelerometer", "front_left")
    assert accel.started_at == T0 and accel.sample_rate_hz == 1000.0 and accel.unit == "m/s2"
    np.testing.assert_array_equal(accel.samples,
                                  np.float32(batch["channels"][0]["samples"]))
    (speed,) = channel(database, "speed", None)
    assert speed.unit == "km/h" and speed.samples.size == 10


def test_units_convert_to_stored_units(client, device_token, database):
    """References: 1 g = 9.80665 m/s^2; 1 bar = 100 kPa; 1 m/s = 3.6 km/h; a charge of
    S pC is 1 m/s^2 for an accelerometer of S pC/(m/s^2) and 0.1 MPa = 100 kPa for a
    pressure sensor of S pC per 0.1 MPa."""
    a_ms2 = np.linspace(-20.0, 20.0, 1000)
    p_kpa = np.linspace(-5.0, 5.0, 1000)
    v_kmh = np.linspace(30.0, 50.0, 10)
    s_acc, s_p = ZAFIRA["nodes"][0]["sensitivity"], ZAFIRA["nodes"][1]["sensitivity"]
    sent = {"g": a_ms2 / G_MS2, "bar": p_kpa / 100.0, "m/s": v_kmh / 3.6}
    charge = {"accelerometer": a_ms2 * s_acc, "tyre_pressure": p_kpa / 100.0 * s_p}
    first = make_batch(sequence=1)
    for ch, unit in zip(first["channels"], ("g", "bar", "m/s")):
        ch["unit"], ch["samples"] = unit, sent[unit].tolist()
    second = make_batch(sequence=2, started_at="2026-12-12T10:15:31Z", seed=1)
    for ch in second["channels"][:2]:
        ch["unit"], ch["samples"] = "pC", charge[ch["sensor"]].tolist()
    for body in (first, second):
        assert post_batch(client, device_token, body).status_code == 201
    accel = channel(database, "accelerometer", "front_left")
    pressure = channel(database, "tyre_pressure", "front_left")
    for segments, expected in ((accel, a_ms2), (pressure, p_kpa)):
        assert len(segments) == 2
        for segment in segments:
            np.testing.assert_allclose(segment.samples, expected, rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(channel(database, "speed", None)[0].samples, v_kmh, rtol=1e-6)


def test_charge_without_sensitivity_is_refused(client):
    token = register(client, {"vehicle_id": "bare-1", "nodes": [
        {"node_id": "vib", "sensor": "accelerometer", "position": "rear_left"}]})
    body = make_batch(vehicle_id="bare-1")
    body["channels"] = [dict(body["channels"][0], node_id="vib", position="rear_left",
                             unit="pC")]
    response = post_batch(client, token, body)
    assert response.status_code == 422 and error_of(response)["field"] == "channels[0].unit"


def test_retry_gzip_or_reformatted_is_a_duplicate(client, device_token, batch, database):
    assert post_batch(client, device_token, batch).status_code == 201
    reformatted = json.dumps(dict(reversed(list(batch.items()))), indent=2).encode()
    for body, compress in ((batch, True), (reformatted, False), (reformatted, True)):
        response = post_batch(client, device_token, body, compress=compress)
        assert response.status_code == 200, response.text
        assert response.json() == {"batch_id": batch["batch_id"], "status": "duplicate"}
    assert stored_count(client) == 1
    with database.read() as session:
        assert session.get(AnalysisWork, "zafira-001").pending_batches == 1


def test_same_batch_id_other_content_is_409(client, device_token, batch):
    assert post_batch(client, device_token, batch).status_code == 201
    changed = copy.deepcopy(batch)
    changed["channels"][0]["samples"][10] += 0.5
    response = post_batch(client, device_token, changed)
    assert response.status_code == 409
    assert error_of(response)["code"] == "conflict"
    assert stored_count(client) == 1


@pytest.fixture
def other_token(client) -> str:
    """Device token of a second vehicle, astra-002."""
    return register(client, {**ZAFIRA, "vehicle_id": "astra-002"})


@pytest.fixture
def reader_key(client, database) -> str:
    from app.auth.service import issue_token
    with database.write() as session:
        return issue_token(session, "reader")


def test_auth_matrix_on_upload(client, device_token, other_token, reader_key, batch):
    cases = [(None, 401), ("rwd_not-a-token", 401), (other_token, 403), (reader_key, 403),
             ("admin-token-for-tests-0123456789", 403)]
    for token, status in cases:
        response = post_batch(client, token, batch)
        assert response.status_code == status, (token, response.text)
        assert error_of(response)["code"] == {401: "unauthorized", 403: "forbidden"}[status]
    assert stored_count(client) == 0
    assert post_batch(client, device_token, batch).status_code == 201


def test_auth_matrix_on_operator_routes(client, device_token, reader_key):
    url = "/api/v1/vehicles/zafira-001"
    assert client.get(url).status_code == 401
    assert client.get(url, headers={"Authorization": "Bearer nope"}).status_code == 401
    assert client.get(url, headers={"Authorization": f"Bearer {device_token}"}).status_code == 403
    assert client.get(url, headers={"Authorization": f"Bearer {reader_key}"}).status_code == 200
    body = {**ZAFIRA, "vehicle_id": "new-1"}
    for token, status in ((reader_key, 403), (device_token, 403), (None, 401)):
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        response = client.post("/api/v1/vehicles", json=body, headers=headers)
        assert response.status_code == status
        error_of(response)


def test_vehicle_id_not_registered_is_422(client, device_token, batch):
    batch["vehicle_id"] = "no-such-car"
    response = post_batch(client, device_token, batch)
    assert response.status_code == 422 and error_of(response)["field"] == "vehicle_id"


def _set(path, value):
    def mutate(body):
        target = body
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value
    return mutate


def _drop(*path):
    def mutate(body):
        target = body
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]
    return mutate


def _sample(ch, k, value):
    def mutate(body):
        body["channels"][ch]["samples"][k] = value
    return mutate


def _resample(ch, rate_hz):
    def mutate(body):
        body["channels"][ch]["sample_rate_hz"] = rate_hz
    return mutate


def _truncate(ch, n):
    def mutate(body):
        del body["channels"][ch]["samples"][-n:]
    return mutate


def _duplicate_channel(body):
    body["channels"].append(copy.deepcopy(body["channels"][0]))


INVALID = {
    "missing field": (_drop("sequence"), "sequence"),
    "unknown field": (_set(("firmware",), "1.2"), "firmware"),
    "unknown channel field": (_set(("channels", 0, "colour"), "red"), "channels[0].colour"),
    "node not registered": (_set(("channels", 0, "node_id"), "vib-xx"), "channels[0].node_id"),
    "sensor mismatch": (_set(("channels", 1, "sensor"), "accelerometer"), "channels[1].sensor"),
    "position mismatch": (_set(("channels", 0, "position"), "rear_right"),
                          "channels[0].position"),
    "speed with a position": (_set(("channels", 2, "position"), "front_left"),
                              "channels[2].position"),
    "unit of another sensor": (_set(("channels", 0, "unit"), "kPa"), "channels[0].unit"),
    "unknown unit": (_set(("channels", 1, "unit"), "psi"), "channels[1].unit"),
    "NaN sample": (_sample(1, 407, float("nan")), "channels[1].samples[407]"),
    "infinite sample": (_sample(0, 3, float("inf")), "channels[0].samples[3]"),
    "out-of-range sample": (_sample(0, 12, 5000.0), "channels[0].samples[12]"),
    "negative speed": (_sample(2, 4, -3.0), "channels[2].samples[4]"),
    "string sample": (_sample(2, 5, "42.0"), "channels[2].samples[5]"),
    "boolean sample": (_sample(0, 0, True), "channels[0].samples[0]"),
    "null sample": (_sample(1, 9, None), "channels[1].samples[9]"),
    "samples not an array": (_set(("channels", 0, "samples"), {"a": 1}), "channels[0].samples"),
    "accelerometer rate too low": (_resample(0, 50.0), "channels[0].sample_rate_hz"),
    "speed rate too high": (_resample(2, 200.0), "channels[2].sample_rate_hz"),
    "durations differ": (_truncate(1, 5), "channels[1].samples"),
    "same node twice": (_duplicate_channel, "channels[3].node_id"),
    "negative sequence": (_set(("sequence",), -1), "sequence"),
    "sequence as string": (_set(("sequence",), "12"), "sequence"),
    "started_at without zone": (_set(("started_at",), "2026-12-12T10:15:30"), "started_at"),
    "started_at not a time": (_set(("started_at",), 1765534530), "started_at"),
    "batch_id not a UUID": (_set(("batch_id",), "batch-7"), "batch_id"),
    "no channels": (_set(("channels",), []), "channels"),
    "nine channels": (_set(("channels",), [{}] * 9), "channels"),
}


@pytest.mark.parametrize("case", list(INVALID))
def test_invalid_batch_is_422_naming_the_field(client, device_token, batch, database, case):
    mutate, field = INVALID[case]
    mutate(batch)
    body = json.dumps(batch).encode()  # NaN and Infinity as the standard library writes them
    response = post_batch(client, device_token, body)
    assert response.status_code == 422, response.text
    error = error_of(response)
    assert error["code"] == "invalid" and error["field"] == field, error
    assert stored_count(client) == 0
    with database.read() as session:
        assert session.get(AnalysisWork, "zafira-001") is None


@pytest.mark.parametrize("duration_s, field", [(0.2, "channels[0].samples"),
                                               (61.0, "channels[0].samples")])
def test_batch_duration_out_of_range_is_422(client, device_token, duration_s, field):
    response = post_batch(client, device_token, make_batch(duration_s=duration_s))
    assert response.status_code == 422 and error_of(response)["field"] == field


def test_too_many_samples_in_all_is_422(client, device_token):
    body = make_batch(duration_s=60.0)
    for ch in body["channels"][:2]:
        ch["sample_rate_hz"], ch["samples"] = 5000.0, [0] * 300_000
    response = post_batch(client, device_token, body)
    assert response.status_code == 422 and error_of(response)["field"] == "channels"


@pytest.mark.parametrize("headers, body, what", [
    ({"Content-Type": "text/plain"}, None, "content type"),
    ({"Content-Encoding": "br"}, None, "encoding"),
    ({}, b'{"batch_id": ', "not JSON"),
    ({"Content-Encoding": "gzip"}, b"\x1f\x8b\x08\x00garbage", "not gzip"),
])
def test_unsupported_media_is_415(client, device_token, batch, headers, body, what):
    response = post_batch(client, device_token, body or batch, headers=headers)
    assert response.status_code == 415, what
    assert error_of(response)["code"] == "unsupported_media_type"


def test_body_over_limit_is_413_compressed_or_not(client, device_token, settings):
    limit = settings.max_body_bytes
    big = b'{"pad": "' + b"x" * limit + b'"}'
    assert post_batch(client, device_token, big).status_code == 413
    # without Content-Length (chunked), refused while streaming
    response = client.post("/api/v1/ingest/batches", content=iter([big[:limit], big[limit:]]),
                           headers={"Authorization": f"Bearer {device_token}",
                                    "Content-Type": "application/json"})
    assert response.status_code == 413
    # small on the wire, over the limit once inflated
    response = post_batch(client, device_token, big, compress=True)
    assert response.status_code == 413
    assert "decompressed" in error_of(response)["message"]
    assert stored_count(client) == 0


def test_rate_limit_is_429_with_retry_after(database_url, batch):
    from fastapi.testclient import TestClient
    from ingest_helpers import ADMIN_TOKEN

    from app.core.config import Settings
    from app.main import create_app
    settings = Settings(database_url=database_url, admin_token=ADMIN_TOKEN,
                        rate_limit_per_s=0.1, rate_limit_burst=2)
    with TestClient(create_app(settings)) as client:
        token = register(client, ZAFIRA)
        statuses = [post_batch(client, token, make_batch(sequence=s)).status_code
                    for s in (1, 2, 3)]
        assert statuses == [201, 201, 429]
        response = post_batch(client, token, make_batch(sequence=3))
        assert response.status_code == 429 and error_of(response)["code"] == "rate_limited"
        assert 1 <= int(response.headers["Retry-After"]) <= 10


def test_sequence_gaps_and_late_batches_are_recorded(client, device_token, database):
    from app.ingest.repository import missing_sequences
    for seq in (1, 2, 6, 4):
        started = (T0 + dt.timedelta(seconds=seq)).isoformat()
        assert post_batch(client, device_token,
                          make_batch(sequence=seq, started_at=started, seed=seq)
                          ).status_code == 201
    with database.read() as session:
        rows = {b.sequence: (b.late, b.gap_before) for b in session.query(Batch)}
        assert rows == {1: (False, 0), 2: (False, 0), 6: (False, 3), 4: (True, 0)}
        assert missing_sequences(session, "zafira-001", "gw-0007") == [(3, 3), (5, 5)]
        work = session.get(AnalysisWork, "zafira-001")
        assert work.pending_batches == 4
        assert (work.pending_from, work.pending_until) == (T0 + dt.timedelta(seconds=1),
                                                           T0 + dt.timedelta(seconds=7))


def test_read_channel_clips_to_the_time_range(client, device_token, database):
    bodies = [make_batch(sequence=s, started_at=(T0 + dt.timedelta(seconds=s - 1)).isoformat(),
                         seed=s) for s in (1, 2, 3)]
    for body in bodies:
        assert post_batch(client, device_token, body).status_code == 201
    start, end = T0 + dt.timedelta(seconds=0.5), T0 + dt.timedelta(seconds=1.25)
    first, second = channel(database, "accelerometer", "front_left", start, end)
    assert (first.started_at, first.samples.size) == (start, 500)
    assert (second.started_at, second.samples.size) == (T0 + dt.timedelta(seconds=1), 250)
    assert second.ended_at == end
    sent = np.float32(bodies[0]["channels"][0]["samples"] + bodies[1]["channels"][0]["samples"])
    np.testing.assert_array_equal(np.concatenate([first.samples, second.samples]),
                                  sent[500:1250])
    assert channel(database, "accelerometer", "rear_left") == []
