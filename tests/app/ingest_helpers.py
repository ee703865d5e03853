"""Helpers of the service tests: the contract's example vehicle, batches, uploads."""

from __future__ import annotations

import datetime as dt
import gzip
import json
import re
import uuid

import numpy as np

ADMIN_TOKEN = "admin-token-for-tests-0123456789"
FIRST_STARTED_AT = dt.datetime(2026, 12, 12, 10, 15, 30, tzinfo=dt.UTC)
ADMIN = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
#: The contract's example registration (sensitivities in pC/(m/s^2) and pC per 0.1 MPa).
ZAFIRA = {
    "vehicle_id": "zafira-001",
    "profile": "vauxhall-zafira-2001",
    "nodes": [
        {"node_id": "vib-fl", "sensor": "accelerometer", "position": "front_left",
         "sensitivity": 3.770},
        {"node_id": "dtps-fl", "sensor": "tyre_pressure", "position": "front_left",
         "sensitivity": 11.43},
        {"node_id": "can", "sensor": "speed"},
    ],
}


def replay_settings(database_url: str):
    """The service's test settings, with an upload rate a replayed drive stays within."""
    from app.core.config import Settings

    return Settings(database_url=database_url, admin_token=ADMIN_TOKEN, db_lock_timeout_s=1.0,
                    rate_limit_per_s=1e4, rate_limit_burst=10_000)


def register(client, body: dict) -> str:
    response = client.post("/api/v1/vehicles", json=body, headers=ADMIN)
    assert response.status_code == 201, response.text
    return response.json()["device_token"]


def make_batch(sequence: int = 1, duration_s: float = 1.0, started_at: str | None = None,
               vehicle_id: str = "zafira-001", seed: int = 0) -> dict:
    """A valid batch of the contract's shape: accelerometer and pressure at 1 kHz, speed at 10 Hz.

    By default the batches of a gateway follow each other: sequence s starts (s - 1) durations
    after FIRST_STARTED_AT (the service stores a node's data time once).
    """
    if started_at is None:
        started_at = (FIRST_STARTED_AT + dt.timedelta(seconds=(sequence - 1) * duration_s)
                      ).isoformat(timespec="milliseconds").replace("+00:00", "Z")
    rng = np.random.default_rng(seed)
    n_fast, n_speed = round(1000 * duration_s), round(10 * duration_s)
    return {
        "batch_id": str(uuid.UUID(int=int(rng.integers(2**62)) + sequence)),
        "vehicle_id": vehicle_id, "gateway_id": "gw-0007", "sequence": sequence,
        "started_at": started_at,
        "channels": [
            {"node_id": "vib-fl", "sensor": "accelerometer", "position": "front_left",
             "sample_rate_hz": 1000.0, "unit": "m/s2",
             "samples": rng.normal(0.0, 2.0, n_fast).round(4).tolist()},
            {"node_id": "dtps-fl", "sensor": "tyre_pressure", "position": "front_left",
             "sample_rate_hz": 1000.0, "unit": "kPa",
             "samples": rng.normal(0.0, 0.4, n_fast).round(4).tolist()},
            {"node_id": "can", "sensor": "speed", "sample_rate_hz": 10.0, "unit": "km/h",
             "samples": (42.0 + rng.normal(0.0, 0.2, n_speed)).round(2).tolist()},
        ],
    }


def post_batch(client, token: str | None, body, *, compress: bool = False,
               headers: dict | None = None):
    """POST a batch (dict -> JSON, or bytes as given), optionally gzip-compressed."""
    data = body if isinstance(body, bytes) else json.dumps(body).encode()
    sent = {"Content-Type": "application/json"}
    if token is not None:
        sent["Authorization"] = f"Bearer {token}"
    if compress:
        data = gzip.compress(data)
        sent["Content-Encoding"] = "gzip"
    sent.update(headers or {})
    return client.post("/api/v1/ingest/batches", content=data, headers=sent)


def error_of(response) -> dict:
    """The contract's error body (asserting its shape)."""
    body = response.json()
    assert set(body) == {"error"} and {"code", "message"} <= set(body["error"]), body
    return body["error"]


def upload_all(client, token: str, batches) -> None:
    """POST each batch gzip-compressed, as gateways do, asserting it is stored (201)."""
    for batch in batches:
        response = post_batch(client, token, batch, compress=True)
        assert response.status_code == 201, response.text


def sign_in(client) -> None:
    """Sign the test client in to the dashboard with the admin token (its cookies kept)."""
    form = client.get("/dashboard/login")
    login_token = re.search(r'name="login_token" value="([^"]+)"', form.text).group(1)
    signed_in = client.post("/dashboard/login", follow_redirects=False,
                            data={"login_token": login_token, "api_key": ADMIN_TOKEN})
    assert signed_in.status_code == 303, signed_in.text
