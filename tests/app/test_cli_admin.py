"""`ridewatch keys|vehicles` lifecycle commands on a real database, SQLite and PostgreSQL."""

from __future__ import annotations

import json

from fastapi.testclient import TestClient
from ingest_helpers import make_batch, post_batch

from app.core.config import Settings
from app.main import create_app


def _add_zafira(cli) -> str:
    status, token, _ = cli("vehicles", "add", "zafira-001",
                           "--node", "vib-fl:accelerometer:front_left:3.77",
                           "--node", "dtps-fl:tyre_pressure:front_left:11.43",
                           "--node", "can:speed")
    assert status == 0
    return token.strip()


def _listed(cli, *argv: str) -> list[dict]:
    status, out, _ = cli("keys", "list", "--json", *argv)
    assert status == 0
    return [json.loads(line) for line in out.splitlines()]


def test_keys_list_revoke_and_rotate(cli, database_url):
    device = _add_zafira(cli)
    status, reader, err = cli("keys", "create", "--role", "reader", "--label", "ops")
    reader = reader.strip()
    assert status == 0 and "shown only now" in err and reader not in err
    keys = _listed(cli)
    assert [(k["role"], k["vehicle_id"], k["label"]) for k in keys] == [
        ("device", "zafira-001", "device token of zafira-001"), ("reader", None, "ops")]
    status, table, _ = cli("keys", "list")
    assert status == 0 and device not in table and reader not in table
    assert table.splitlines()[0].split() == ["id", "role", "vehicle", "created", "label"]
    reader_id, device_id = keys[1]["credential_id"], keys[0]["credential_id"]

    status, rotated, err = cli("keys", "rotate", str(device_id))
    rotated = rotated.strip()
    assert status == 0 and rotated.startswith("rwd_") and f"credential {device_id}" in err
    status, out, _ = cli("keys", "revoke", str(reader_id))
    assert status == 0 and out.strip() == f"revoked reader credential {reader_id} (ops)"
    assert [k["role"] for k in _listed(cli)] == ["device"]
    status, _, err = cli("keys", "revoke", str(reader_id))
    assert status == 2 and err.strip() == (
        f"ridewatch keys: error: credential_id: no credential {reader_id}")

    with TestClient(create_app(Settings(database_url=database_url))) as client:
        assert post_batch(client, device, make_batch()).status_code == 401
        assert post_batch(client, rotated, make_batch()).status_code == 201
        assert client.get("/api/v1/vehicles/zafira-001",
                          headers={"Authorization": f"Bearer {reader}"}).status_code == 401


def test_vehicles_list_update_token_and_decommission(cli, database_url):
    device = _add_zafira(cli)
    status, out, _ = cli("vehicles", "update", "zafira-001", "--param", "k_f=31000",
                         "--sensitivity", "vib-fl=7.54")
    vehicle = json.loads(out)
    assert status == 0 and vehicle["parameters"] == {"k_f": 31000.0}
    assert {n["node_id"]: n["sensitivity"] for n in vehicle["nodes"]}["vib-fl"] == 7.54
    status, _, err = cli("vehicles", "update", "zafira-001", "--sensitivity", "can=3")
    assert status == 2 and "nodes[0].sensitivity: speed nodes have no sensitivity" in err
    status, _, err = cli("vehicles", "update", "zafira-001")
    assert status == 2 and "nothing to change" in err
    status, second, _ = cli("vehicles", "token", "zafira-001")
    assert status == 0 and second.strip().startswith("rwd_")
    assert len(_listed(cli, "--vehicle", "zafira-001")) == 2

    status, out, _ = cli("vehicles", "decommission", "zafira-001")
    assert status == 0 and "uploads are refused" in out
    status, out, _ = cli("vehicles", "list", "--json")
    (listed,) = [json.loads(line) for line in out.splitlines()]
    assert listed["vehicle_id"] == "zafira-001" and listed["decommissioned_at"] is not None
    status, _, err = cli("vehicles", "token", "zafira-001")
    assert status == 2 and "decommissioned" in err
    with TestClient(create_app(Settings(database_url=database_url))) as client:
        for token in (device, second.strip()):
            refused = post_batch(client, token, make_batch())
            assert refused.status_code == 403 and "decommissioned" in refused.text
