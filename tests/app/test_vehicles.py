"""Vehicle registration (admin API), on SQLite and PostgreSQL."""

from __future__ import annotations

import copy

import pytest
from ingest_helpers import ADMIN, ZAFIRA, error_of, make_batch, post_batch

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
])
def test_invalid_registration_is_422_naming_the_field(client, body, field):
    response = client.post("/api/v1/vehicles", json=body, headers=ADMIN)
    assert response.status_code == 422, response.text
    assert error_of(response)["field"] == field
    assert client.get("/api/v1/vehicles/zafira-001", headers=ADMIN).status_code == 404


def test_unknown_vehicle_is_404(client):
    response = client.get("/api/v1/vehicles/nope", headers=ADMIN)
    assert response.status_code == 404 and error_of(response)["code"] == "not_found"
