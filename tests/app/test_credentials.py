"""Credentials API (admin): list, create, revoke, rotate; on SQLite and PostgreSQL, and across
two `ridewatch serve` processes on one database."""

from __future__ import annotations

import time

import httpx
import pytest
from ingest_helpers import ADMIN, ZAFIRA, error_of, make_batch, post_batch
from test_server import serving, upload


def _bearer(token: str) -> dict:
    return {"Authorization": f"Bearer {token}"}


def _create_key(client, role: str, label: str | None = None) -> dict:
    response = client.post("/api/v1/credentials", json={"role": role, "label": label},
                           headers=ADMIN)
    assert response.status_code == 201, response.text
    return response.json()


def _listed(client, **params) -> list[dict]:
    response = client.get("/api/v1/credentials", params=params, headers=ADMIN)
    assert response.status_code == 200, response.text
    return response.json()["items"]


def test_list_shows_every_credential_without_a_secret(client, device_token):
    key = _create_key(client, "reader", "ops screen")
    items = _listed(client)
    assert [(i["role"], i["vehicle_id"], i["label"]) for i in items] == [
        ("device", "zafira-001", "device token of zafira-001"), ("reader", None, "ops screen")]
    assert items[1]["credential_id"] == key["credential_id"]
    assert set(items[1]) == {"credential_id", "role", "vehicle_id", "label", "created_at"}
    text = str(items)
    assert device_token not in text and key["token"] not in text and "hash" not in text
    assert [i["role"] for i in _listed(client, role="reader")] == ["reader"]
    assert [i["role"] for i in _listed(client, vehicle_id="zafira-001")] == ["device"]


def test_a_revoked_api_key_is_refused_at_once(client):
    key = _create_key(client, "reader")
    assert client.get("/api/v1/vehicles/zafira-001", headers=_bearer(key["token"])
                      ).status_code == 404  # known key, unknown vehicle
    revoked = client.delete(f"/api/v1/credentials/{key['credential_id']}", headers=ADMIN)
    assert revoked.status_code == 200 and revoked.json()["role"] == "reader"
    refused = client.get("/api/v1/vehicles/zafira-001", headers=_bearer(key["token"]))
    assert refused.status_code == 401 and error_of(refused)["code"] == "unauthorized"
    assert _listed(client) == []
    again = client.delete(f"/api/v1/credentials/{key['credential_id']}", headers=ADMIN)
    assert again.status_code == 404 and error_of(again)["field"] == "credential_id"


def test_rotation_returns_a_new_secret_once_and_the_old_one_stops(client, device_token):
    key = _create_key(client, "admin", "workshop")
    rotated = client.post(f"/api/v1/credentials/{key['credential_id']}/rotate", headers=ADMIN)
    assert rotated.status_code == 201
    new = rotated.json()
    assert (new["role"], new["label"]) == ("admin", "workshop")
    assert new["token"] != key["token"] and new["credential_id"] != key["credential_id"]
    assert client.get("/api/v1/credentials", headers=_bearer(key["token"])).status_code == 401
    assert client.get("/api/v1/credentials", headers=_bearer(new["token"])).status_code == 200
    assert new["token"] not in str(_listed(client))
    device = _listed(client, vehicle_id="zafira-001")[0]
    rotated = client.post(f"/api/v1/credentials/{device['credential_id']}/rotate", headers=ADMIN)
    new_device = rotated.json()
    assert (new_device["role"], new_device["vehicle_id"]) == ("device", "zafira-001")
    assert post_batch(client, new_device["token"], make_batch()).status_code == 201
    assert post_batch(client, device_token, make_batch(sequence=2, seed=2)).status_code == 401
    unknown = client.post("/api/v1/credentials/999999/rotate", headers=ADMIN)
    assert unknown.status_code == 404


def test_a_further_device_token_works_beside_the_first_until_revoked(client, device_token):
    issued = client.post("/api/v1/vehicles/zafira-001/device-tokens", headers=ADMIN)
    assert issued.status_code == 201
    second = issued.json()
    assert post_batch(client, second["token"], make_batch()).status_code == 201
    assert post_batch(client, device_token, make_batch(sequence=2, seed=2)).status_code == 201
    first_id = _listed(client, vehicle_id="zafira-001")[0]["credential_id"]
    assert client.delete(f"/api/v1/credentials/{first_id}", headers=ADMIN).status_code == 200
    assert post_batch(client, second["token"], make_batch(sequence=3, seed=3)).status_code == 201
    assert client.post("/api/v1/vehicles/nope/device-tokens", headers=ADMIN).status_code == 404


@pytest.mark.parametrize("method, path, body", [
    ("GET", "/api/v1/credentials", None),
    ("POST", "/api/v1/credentials", {"role": "admin"}),
    ("DELETE", "/api/v1/credentials/1", None),
    ("POST", "/api/v1/credentials/1/rotate", None),
    ("GET", "/api/v1/vehicles", None),
    ("PATCH", "/api/v1/vehicles/zafira-001", {"parameters": {}}),
    ("POST", "/api/v1/vehicles/zafira-001/decommission", None),
    ("POST", "/api/v1/vehicles/zafira-001/device-tokens", None),
])
def test_lifecycle_routes_are_admin_only(client, device_token, method, path, body):
    reader = _create_key(client, "reader")["token"]
    for token, status in ((None, 401), (reader, 403), (device_token, 403)):
        headers = _bearer(token) if token else {}
        response = client.request(method, path, json=body, headers=headers)
        assert response.status_code == status, (token, response.text)
    assert len(_listed(client)) == 2  # nothing revoked or rotated by the refused calls
    assert client.get("/api/v1/vehicles/zafira-001", headers=ADMIN
                      ).json()["decommissioned_at"] is None


@pytest.mark.parametrize("body, field", [
    ({"role": "device"}, "role"),
    ({"role": "reader", "label": "a\nb"}, "label"),
    ({"role": "reader", "colour": "red"}, "colour"),
])
def test_invalid_api_key_requests_are_422_naming_the_field(client, body, field):
    response = client.post("/api/v1/credentials", json=body, headers=ADMIN)
    assert response.status_code == 422 and error_of(response)["field"] == field
    assert _listed(client) == []


@pytest.mark.slow
def test_revocation_holds_on_another_server_process_within_a_second(database_url, tmp_path):
    """Two `ridewatch serve` processes on one database. The second has the device token
    cached (5 s TTL) when the first revokes it; an upload to the second sent 1 s after the
    revocation committed is refused. Not a deadline on this machine's speed: the servers'
    generation checks are at most 0.5 s apart, so any request that reaches the second server
    1 s after the commit either reads the generation itself or relies on a read started after
    the commit, however slowly either ran. Neither server logs a secret."""
    logs = [tmp_path / "first.log", tmp_path / "second.log"]
    with serving(database_url, log_path=logs[0]) as first, \
            serving(database_url, log_path=logs[1]) as second:
        token = httpx.post(f"{first}/api/v1/vehicles", json=ZAFIRA, headers=ADMIN
                           ).json()["device_token"]
        assert upload(second, token, make_batch(sequence=1)).status_code == 201
        listed = httpx.get(f"{first}/api/v1/credentials", headers=ADMIN).json()["items"]
        revoked = httpx.delete(f"{first}/api/v1/credentials/{listed[0]['credential_id']}",
                               headers=ADMIN)
        assert revoked.status_code == 200
        time.sleep(1.0)
        refused = upload(second, token, make_batch(sequence=2, seed=2))
        assert refused.status_code == 401, refused.text
        assert upload(first, token, make_batch(sequence=3, seed=3)).status_code == 401
    for log in logs:
        assert token[4:] not in log.read_text()
