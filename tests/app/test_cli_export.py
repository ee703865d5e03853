"""`ridewatch export`, `--json` on the commands that print results, and `--version`, on a
real database (SQLite and PostgreSQL): the exported file is the API's, byte for byte."""

from __future__ import annotations

import datetime as dt
import importlib.metadata
import json

import pytest
from fastapi.testclient import TestClient
from ingest_helpers import ADMIN, FIRST_STARTED_AT, make_batch, post_batch
from test_cli_admin import _add_zafira

from app.cli import main
from app.core.config import Settings
from app.main import create_app


def test_version(capsys):
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"ridewatch {importlib.metadata.version('ridewatch')}"


def test_export_writes_the_apis_file_and_says_so_as_json(cli, database_url, tmp_path):
    token = _add_zafira(cli)
    since, until = FIRST_STARTED_AT, FIRST_STARTED_AT + dt.timedelta(seconds=3)
    params = {"from": since.isoformat(), "to": until.isoformat()}
    with TestClient(create_app(Settings(database_url=database_url,
                                        admin_token=ADMIN["Authorization"][7:]))) as client:
        for s in (1, 2):
            assert post_batch(client, token, make_batch(sequence=s, duration_s=2.0)).status_code \
                == 201
        for what, path in (("samples", "samples"), ("windows", "windows"),
                           ("faults", "faults/export")):
            for fmt in ("csv", "parquet"):
                out = tmp_path / f"{what}.{fmt}"
                status, stdout, _ = cli("export", what, "zafira-001", "--from", params["from"],
                                        "--to", params["to"], "--format", fmt, "--out",
                                        str(out), "--json")
                assert status == 0
                summary = json.loads(stdout)
                api = client.get(f"/api/v1/vehicles/zafira-001/{path}",
                                 params={**params, "format": fmt}, headers=ADMIN)
                assert summary["bytes"] == out.stat().st_size == len(api.content)
                if fmt == "csv":
                    assert out.read_bytes() == api.content
    assert out.read_bytes()[:4] == b"PAR1"
    status, _, err = cli("export", "samples", "zafira-001", "--from", params["to"], "--to",
                         params["from"], "--out", str(out))
    assert status == 2 and "from: from must be before to" in err
    status, _, err = cli("export", "samples", "zafira-001", "--from", "yesterday", "--to",
                         params["to"])
    assert status == 2 and "--from" in err


def test_result_commands_answer_json(cli):
    _add_zafira(cli)
    status, out, _ = cli("db", "current", "--json")
    assert status == 0 and json.loads(out)["at_head"] is True
    status, out, _ = cli("keys", "create", "--role", "reader", "--json")
    key = json.loads(out)
    assert key["role"] == "reader" and key["token"].startswith("rwk_")
    status, out, _ = cli("keys", "rotate", str(key["credential_id"]), "--json")
    rotated = json.loads(out)
    assert rotated["credential_id"] != key["credential_id"] and rotated["token"] != key["token"]
    status, out, _ = cli("keys", "revoke", str(rotated["credential_id"]), "--json")
    assert json.loads(out)["credential_id"] == rotated["credential_id"]
    status, out, _ = cli("vehicles", "token", "zafira-001", "--json")
    assert json.loads(out)["vehicle_id"] == "zafira-001"
    status, out, _ = cli("vehicles", "update", "zafira-001", "--param", "k_f=36000", "--json")
    assert json.loads(out)["parameters"] == {"k_f": 36000.0}
    status, out, _ = cli("vehicles", "decommission", "zafira-001", "--json")
    assert json.loads(out)["decommissioned_at"] is not None
