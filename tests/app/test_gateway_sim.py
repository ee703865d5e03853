"""The gateway simulator's retry rules against a real `ridewatch serve` (SQLite and PostgreSQL).

The contract (gateway-protocol.md): a 2xx means committed, the gateway retries with the same
batch_id on 429, 503, other 5xx and network errors, and never on any other 4xx. Failures are
injected by a transport between the simulator and the live service; what is stored is read
back from the service itself (the coverage endpoint counts batches).
"""

from __future__ import annotations

import datetime as dt

import httpx
import pytest
from ingest_helpers import ADMIN, ADMIN_TOKEN, ZAFIRA, make_batch
from test_server import serving

from app.tools.gateway_sim import (
    DriveSpec,
    FaultEvent,
    GatewayError,
    UploadStats,
    register_vehicle,
    stream_batches,
    upload,
)
from model.parameters import load_profile
from model.sensors import simulate_drive


class Flaky(httpx.HTTPTransport):
    """Plays ``script`` before each request: an int answers that status without reaching the
    service, ``"refused"`` raises a connect error, ``"lost"`` forwards the request but raises a
    read error instead of its answer (committed, the answer lost), None forwards normally.
    Counts the requests it saw."""

    def __init__(self, script: list, retry_after: str | None = "0"):
        super().__init__()
        self.script, self.retry_after, self.requests = list(script), retry_after, 0

    def handle_request(self, request):
        self.requests += 1
        action = self.script.pop(0) if self.script else None
        if isinstance(action, int):
            headers = {"Retry-After": self.retry_after} if self.retry_after else {}
            return httpx.Response(action, json={"error": {"code": "x", "message": "x"}},
                                  headers=headers)
        if action == "refused":
            raise httpx.ConnectError("connection refused", request=request)
        response = super().handle_request(request)
        if action == "lost":
            response.read()
            raise httpx.ReadError("connection reset", request=request)
        return response


def _stored_batches(base: str) -> int:
    days = httpx.get(f"{base}/api/v1/vehicles/{ZAFIRA['vehicle_id']}/coverage", headers=ADMIN,
                     params={"since": "2026-12-01T00:00:00Z"}).json()["days"]
    return sum(d["batches"] for d in days)


def _batch(k: int) -> dict:
    return make_batch(k, started_at=f"2026-12-12T10:{10 + k:02d}:00.000Z", seed=k)


@pytest.mark.slow
def test_retry_rules_against_the_live_service(database_url):
    """One `ridewatch serve` per database: every failure kind once (each case a new batch)."""
    with serving(database_url) as base:
        with httpx.Client(base_url=base) as plain:
            token = register_vehicle(plain, ADMIN_TOKEN, ZAFIRA["vehicle_id"], ZAFIRA["nodes"])
        cases = [([503], {"503"}, "stored"),  # refused before storing
                 (["lost"], {"ReadError"}, "duplicate"),  # stored, answer lost: a duplicate
                 ([429, 502, "refused"], {"429", "502", "ConnectError"}, "stored")]
        for k, (script, causes, status) in enumerate(cases, start=1):
            flaky, waits, stats = Flaky(script), [], UploadStats()
            with httpx.Client(base_url=base, transport=flaky) as client:
                out = upload(client, token, _batch(k), sleep=waits.append, stats=stats)
            assert flaky.requests == len(script) + 1 and len(waits) == len(script)
            assert set(stats.retry_causes) == causes and stats.retries == len(script)
            assert out["status"] == status
            assert _stored_batches(base) == k  # each batch stored exactly once

        waits = []  # Retry-After is honoured; without it the backoff doubles (+-25 % jitter)
        with httpx.Client(base_url=base, transport=Flaky([429], retry_after="3")) as client:
            upload(client, token, _batch(4), sleep=waits.append)
        with httpx.Client(base_url=base, transport=Flaky([500] * 3, retry_after=None)) as client:
            upload(client, token, _batch(5), sleep=waits.append, backoff_s=1.0)
        assert waits[0] == 3.0
        for k, w in enumerate(waits[1:]):
            assert 0.75 * 2**k <= w <= 1.25 * 2**k

        waits, flaky = [], Flaky([])  # other 4xx are final: one request, no wait
        bad = _batch(6)
        bad["channels"][0]["samples"][3] = 1e300  # out of range: 422
        with httpx.Client(base_url=base, transport=flaky) as client:
            with pytest.raises(GatewayError) as err:
                upload(client, token, bad, sleep=waits.append)
            assert err.value.status_code == 422 and flaky.requests == 1
            with pytest.raises(GatewayError) as err:  # unknown token: 401
                upload(client, "rwd_not-a-token", _batch(7), sleep=waits.append)
            assert err.value.status_code == 401 and flaky.requests == 2 and waits == []
        with httpx.Client(base_url=base, transport=Flaky([503] * 3)) as client:
            with pytest.raises(GatewayError, match="no 2xx after 3 attempts"):
                upload(client, token, _batch(8), sleep=waits.append, max_attempts=3)
        assert _stored_batches(base) == 5


def test_batches_follow_the_contract():
    """Contiguous 10 s batches, sequence +1, stable batch_ids, all channels starting together."""
    stream = simulate_drive(load_profile(), 25.0, 50.0, rate_hz=200.0, seed=1)
    t0 = dt.datetime(2026, 12, 12, 10, 0, tzinfo=dt.UTC)
    batches = list(stream_batches(stream, "v", t0, first_sequence=7))
    again = list(stream_batches(stream, "v", t0, first_sequence=7))
    assert [b["sequence"] for b in batches] == [7, 8, 9]
    assert [b["batch_id"] for b in batches] == [b["batch_id"] for b in again]
    assert len({b["batch_id"] for b in batches}) == 3
    assert [b["started_at"] for b in batches] == ["2026-12-12T10:00:00.000Z",
                                                  "2026-12-12T10:00:10.000Z",
                                                  "2026-12-12T10:00:20.000Z"]
    sizes = {c["sensor"]: [len(b["channels"][i]["samples"]) for b in batches]
             for i, c in enumerate(batches[0]["channels"])}
    assert sizes == {"speed": [100, 100, 50], "accelerometer": [2000, 2000, 1000],
                     "tyre_pressure": [2000, 2000, 1000]}


def test_drive_spec_phases_accumulate_payload_and_faults():
    spec = DriveSpec(minutes=20, payloads=((5.0, 100.0), (12.0, 0.0)),
                     faults=(FaultEvent.parse("tyre:35@11"), FaultEvent("damper", 30, 15,
                                                                        "rear_left")))
    phases = spec.phases()
    assert [p.start_s for p in phases] == [0.0, 300.0, 660.0, 720.0, 900.0]
    assert [p.faults.payload_kg for p in phases] == [0.0, 100.0, 100.0, 0.0, 0.0]
    assert phases[2].faults.tyre_pressure_drop_pct == {"front_left": 35.0}
    assert phases[4].faults.damper_scale == {"rear_left": pytest.approx(0.7)}
    assert phases[4].faults.tyre_pressure_drop_pct == {"front_left": 35.0}
    with pytest.raises(ValueError, match="KIND:SIZE@MINUTE"):
        FaultEvent.parse("tyre35")
    with pytest.raises(ValueError, match="known tyre"):
        FaultEvent.parse("brakes:10@1")
