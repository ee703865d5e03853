"""Vehicle registration and lifecycle (admin API), on SQLite and PostgreSQL."""

from __future__ import annotations

import copy
import datetime as dt
import json

import numpy as np
import pytest
from ingest_helpers import ADMIN, ZAFIRA, error_of, make_batch, post_batch, register
from test_ingest_auth_cache import _cached_on_test_clock

from app.ingest.repository import read_channel
from model.parameters import load_profile


def test_register_returns_a_working_device_token_once(client):
    response = client.post("/api/v1/vehicles", json={**ZAFIRA, "parameters": {"k_f": 30000.0}},
                           headers=ADMIN)
    assert response.status_code == 201
    created = response.json()
    assert set(created) == {"vehicle_id", "device_token"}
    assert post_batch(client, created["device_token"], make_batch()).status_code == 201
    vehicle = client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).json()
    assert vehicle["profile"] == "vauxhall-zafira-2001"
    assert vehicle["parameters"] == {"k_f": 30000.0}
    assert load_profile(vehicle["profile"], vehicle["parameters"]).k[:2] == (30000.0, 30000.0)
    assert {n["node_id"]: n["sensitivity"] for n in vehicle["nodes"]} == {
        "vib-fl": 3.77, "dtps-fl": 11.43, "can": None}
    assert "device_token" not in str(vehicle) and created["device_token"] not in str(vehicle)


def test_registering_twice_is_409(client):
    assert client.post("/api/v1/vehicles", json=ZAFIRA, headers=ADMIN).status_code == 201
    response = client.post("/api/v1/vehicles", json=ZAFIRA, headers=ADMIN)
    assert response.status_code == 409 and error_of(response)["field"] == "vehicle_id"


def _with(**changes):
    body = copy.deepcopy(ZAFIRA)
    body.update(changes)
    return body


def _node(i, **changes):
    body = copy.deepcopy(ZAFIRA)
    body["nodes"][i].update(changes)
    return body


@pytest.mark.parametrize("body, field", [
    (_with(profile="trabant-601"), "profile"),
    (_with(parameters={"k_f": -5.0}), "parameters.k_f"),
    (_with(parameters={"warp_factor": 9.0}), "parameters.warp_factor"),
    (_with(parameters={"m_s": "heavy"}), "parameters.m_s"),
    (_with(vehicle_id="has space"), "vehicle_id"),
    (_with(nodes=[]), "nodes"),
    (_node(0, sensor="lidar"), "nodes[0].sensor"),
    (_node(0, sensitivity=-1.0), "nodes[0].sensitivity"),
    (_node(1, node_id="vib-fl"), "nodes[1].node_id"),
    (_node(1, sensor="accelerometer"), "nodes[1].position"),
    (_node(2, position="front_left"), "nodes[2].position"),
    (_node(0, position=None), "nodes[0].position"),
    (_node(2, colour="red"), "nodes[2].colour"),
    (_node(0, node_id="vib\x00fl"), "nodes[0].node_id"),  # PostgreSQL cannot store NUL
    (_node(1, node_id="dtps\nfl"), "nodes[1].node_id"),
    (_node(2, node_id="can\x9b"), "nodes[2].node_id"),  # C1 control (CSI)
])
def test_invalid_registration_is_422_naming_the_field(client, body, field):
    response = client.post("/api/v1/vehicles", json=body, headers=ADMIN)
    assert response.status_code == 422, response.text
    assert error_of(response)["field"] == field
    assert client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).status_code == 404


def test_unknown_vehicle_is_404(client):
    response = client.get("/api/v1/vehicles/nope", headers=ADMIN)
    assert response.status_code == 404 and error_of(response)["code"] == "not_found"


@pytest.mark.parametrize("content_type, content", [
    ("text/plain", json.dumps(ZAFIRA)),
    (None, json.dumps(ZAFIRA)),
    ("application/x-www-form-urlencoded", "vehicle_id=zafira-001"),
    ("application/json", "{\"vehicle_id\": "),
    ("application/json", "[" * 20_000 + "]" * 20_000),  # nested past the parser's depth
], ids=["text", "missing", "form", "truncated", "deep"])
def test_registration_body_not_json_is_415(client, content_type, content):
    headers = {**ADMIN, **({"Content-Type": content_type} if content_type else {})}
    response = client.post("/api/v1/vehicles", content=content, headers=headers)
    assert response.status_code == 415, response.text
    assert error_of(response)["code"] == "unsupported_media_type"
    assert client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).status_code == 404


def test_json_with_charset_registers(client):
    response = client.post("/api/v1/vehicles", content=json.dumps(ZAFIRA),
                           headers={**ADMIN, "Content-Type": "application/json; charset=utf-8"})
    assert response.status_code == 201, response.text


@pytest.mark.parametrize("field, value", [
    ("vehicle_id", "zafira\x00001"), ("gateway_id", "gw\x00"), ("gateway_id", "gw\x7f"),
    ("channels[0].node_id", "vib-fl\r"),
])
def test_control_characters_in_batch_identifiers_are_422_naming_the_field(
        client, device_token, field, value):
    batch = make_batch()
    if field.startswith("channels"):
        batch["channels"][0]["node_id"] = value
    else:
        batch[field] = value
    response = post_batch(client, device_token, batch)
    assert response.status_code == 422, response.text
    assert error_of(response)["field"] == field
    stats = client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).json()["batches"]
    assert stats["count"] == 0


def test_printable_unicode_identifiers_are_accepted(client, device_token):
    batch = make_batch()
    batch["gateway_id"] = "gw-München-7"
    assert post_batch(client, device_token, batch).status_code == 201


def test_admin_lists_vehicles_decommissioned_ones_included(client, device_token):
    register(client, {**ZAFIRA, "vehicle_id": "astra-002"})
    assert client.post("/api/v1/vehicles/astra-002/decommission", headers=ADMIN).status_code == 200
    items = client.get("/api/v1/vehicles", headers=ADMIN).json()["items"]
    assert [(v["vehicle_id"], v["decommissioned_at"] is None) for v in items] == [
        ("astra-002", False), ("zafira-001", True)]


def test_recalibration_applies_to_the_next_uploads_after_the_check_interval(
        client, device_token, database):
    """The accelerometer's sensitivity doubled: 7.54 pC is 1 m/s^2, no longer 2. The app had the
    old nodes cached; the change reaches its cache at the next generation check."""
    cache, clock = _cached_on_test_clock(client, device_token)
    changed = client.patch("/api/v1/vehicles/zafira-001", headers=ADMIN, json={
        "parameters": {"k_f": 31000.0}, "nodes": [{"node_id": "vib-fl", "sensitivity": 7.54}]})
    assert changed.status_code == 200, changed.text
    vehicle = changed.json()
    assert vehicle["parameters"] == {"k_f": 31000.0} and vehicle["profile"] == ZAFIRA["profile"]
    assert {n["node_id"]: n["sensitivity"] for n in vehicle["nodes"]}["vib-fl"] == 7.54
    clock.now_s += cache.check_interval_s
    batch = make_batch(sequence=2, started_at="2026-12-12T10:20:00.000Z")
    batch["channels"][0].update(unit="pC", samples=[7.54] * 1000)
    assert post_batch(client, device_token, batch).status_code == 201
    with database.read() as session:
        (segment,) = read_channel(session, "zafira-001", "accelerometer", "front_left",
                                  dt.datetime(2026, 12, 12, 10, 20, tzinfo=dt.UTC),
                                  dt.datetime(2026, 12, 12, 10, 21, tzinfo=dt.UTC))
    np.testing.assert_allclose(segment.samples, 1.0, rtol=1e-6)


@pytest.mark.parametrize("body, field", [
    ({"nodes": [{"node_id": "vib-rr", "sensitivity": 3.0}]}, "nodes[0].node_id"),
    ({"nodes": [{"node_id": "can", "sensitivity": 3.0}]}, "nodes[0].sensitivity"),
    ({"nodes": [{"node_id": "vib-fl", "sensitivity": 0}]}, "nodes[0].sensitivity"),
    ({"parameters": {"k_f": -5.0}}, "parameters.k_f"),
    ({"profile": "trabant-601"}, "profile"),
    ({"vehicle_id": "other"}, "vehicle_id"),
])
def test_invalid_update_is_422_naming_the_field_and_changes_nothing(client, device_token,
                                                                    body, field):
    before = client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).json()
    response = client.patch("/api/v1/vehicles/zafira-001", json=body, headers=ADMIN)
    assert response.status_code == 422, response.text
    assert error_of(response)["field"] == field
    assert client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).json() == before


def test_a_decommissioned_vehicle_uploads_no_more_and_its_data_stays_readable(
        client, device_token):
    """403: a 4xx other than 429, on which the gateway contract says to stop retrying."""
    cache, clock = _cached_on_test_clock(client, device_token)
    done = client.post("/api/v1/vehicles/zafira-001/decommission", headers=ADMIN)
    assert done.status_code == 200 and done.json()["decommissioned_at"] is not None
    clock.now_s += cache.check_interval_s
    refused = post_batch(client, device_token, make_batch(sequence=2, seed=2))
    assert refused.status_code == 403, refused.text
    assert error_of(refused)["code"] == "forbidden"
    assert "decommissioned" in error_of(refused)["message"]
    vehicle = client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).json()
    assert vehicle["batches"]["count"] == 1
    assert vehicle["decommissioned_at"] == done.json()["decommissioned_at"]
    assert client.get("/api/v1/vehicles/zafira-001/health", headers=ADMIN).status_code == 200
    again = client.post("/api/v1/vehicles/zafira-001/decommission", headers=ADMIN)
    assert again.json()["decommissioned_at"] == done.json()["decommissioned_at"]
    for response in (client.patch("/api/v1/vehicles/zafira-001", json={"parameters": {}},
                                  headers=ADMIN),
                     client.post("/api/v1/vehicles/zafira-001/device-tokens", headers=ADMIN),
                     client.post("/api/v1/vehicles", json=ZAFIRA, headers=ADMIN)):
        assert response.status_code == 409 and error_of(response)["field"] == "vehicle_id"
    assert client.post("/api/v1/vehicles/nope/decommission", headers=ADMIN).status_code == 404
