"""`ridewatch simulate drive|worker|demo --json` on real databases, SQLite and PostgreSQL, the
service under uvicorn on loopback: the JSON's figures are what the database holds and what the
API reads back."""

from __future__ import annotations

import json

import pytest
from fastapi.testclient import TestClient
from ingest_helpers import ADMIN, ADMIN_TOKEN
from sqlalchemy import func, select

from app.core.config import Settings
from app.main import create_app
from app.models import AnalysisWindow, Batch
from app.tools.demo import LoopbackServer

VEHICLE = "sim-json-1"


def _count(database, column, vehicle_id: str) -> int:
    with database.read() as session:
        return session.scalar(select(func.count()).select_from(column.class_)
                              .where(column == vehicle_id))


@pytest.mark.slow
def test_simulate_drive_and_worker_answer_json(cli, database, settings):
    """Two minutes at 100 Hz (the smallest rate the contract takes) in 10 s batches: the
    batches the JSON says are stored are the batches table's rows, the token it prints
    authenticates, and the worker's windows are the windows table's rows."""
    with LoopbackServer(create_app(settings)) as server:
        status, out, err = cli("simulate", "drive", "--url", server.url, "--register",
                               ADMIN_TOKEN, "--vehicle-id", VEHICLE, "--minutes", "2",
                               "--rate-hz", "100", "--start", "2026-12-12T10:00:00Z", "--json")
        assert status == 0, err
        [line] = out.splitlines()
        drive = json.loads(line)
        assert (drive["vehicle_id"], drive["minutes"], drive["rate_hz"]) == (VEHICLE, 2.0, 100.0)
        assert drive["stored"] == _count(database, Batch.vehicle_id, VEHICLE) == 12
        assert drive["duplicate"] == drive["retries"] == 0 and drive["retry_causes"] == {}
        status, out, _ = cli("simulate", "drive", "--url", server.url, "--token",
                             drive["device_token"], "--vehicle-id", VEHICLE, "--minutes", "2",
                             "--rate-hz", "100", "--start", "2026-12-12T10:00:00Z", "--json")
        again = json.loads(out)  # the same batches again: the service's duplicates
        assert (again["stored"], again["duplicate"], again["device_token"]) == (0, 12, None)
    status, out, _ = cli("worker", "--until-idle", "--json")
    worker = json.loads(out)
    assert status == 0 and worker["steps"] >= 1
    assert worker["windows"] == _count(database, AnalysisWindow.vehicle_id, VEHICLE) > 0


@pytest.mark.slow
@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_demo_json_is_what_the_api_reads_back(cli, database_url, tmp_path):
    """The shortest demo (11 min at 100 Hz, no figure work beyond one PNG): the health and the
    faults in its JSON are the API's for the vehicle, read afterwards from the same database;
    the progress is on stderr, nothing but the JSON on stdout."""
    figure = tmp_path / "tf.png"
    status, out, err = cli("demo", "--minutes", "11", "--rate-hz", "100", "--database",
                           database_url, "--figure", str(figure), "--json")
    assert status == 0, err
    result = json.loads(out)
    assert "simulating 11 min of driving" in err and "wall time" in err
    vehicle = result["vehicle_id"]
    with TestClient(create_app(Settings(database_url=database_url,
                                        admin_token=ADMIN_TOKEN))) as client:
        health = client.get(f"/api/v1/vehicles/{vehicle}/health", headers=ADMIN).json()
        faults = client.get(f"/api/v1/vehicles/{vehicle}/faults", headers=ADMIN).json()["items"]
    assert result["health"] == health and result["faults"] == faults
    assert health["baseline"]["status"] == "ready"
    assert result["figure"] == str(figure.resolve()) and figure.stat().st_size > 0
    trend = result["trend"]
    assert trend and [p["drive_min"] for p in trend] == sorted(p["drive_min"] for p in trend)
    last = health["corners"]["front_left"]["peaks"]["wheel_hop"]["frequency_hz"]
    assert (trend[-1]["wheel_hop_frequency_hz"], trend[-1]["wheel_hop_frequency_std_hz"]) == (
        last["value"], last["std"])
    assert result["timings_s"]["total"] >= result["timings_s"]["simulate"] > 0
