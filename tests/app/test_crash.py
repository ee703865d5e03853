"""Crash safety: `ridewatch serve` SIGKILLed in the middle of sustained uploads from several
gateways, then restarted: every batch answered 2xx is stored complete, none is partial, and
the gateways' retries (same batch_id) fill in the rest, each stored once."""

from __future__ import annotations

import json
import threading
import time
import uuid

import httpx
import pytest
from ingest_helpers import ADMIN, ZAFIRA, make_batch
from sqlalchemy import func, select
from test_server import serving

from app.core.db import Database
from app.models import Batch, Chunk

GATEWAYS, BATCHES_PER_GATEWAY = 3, 40


def _gateway(g: int, token: str, target: dict, acked: list, stop: threading.Event) -> None:
    """Upload batches in order; on anything but 2xx (or no answer) retry the same batch."""
    for s in range(BATCHES_PER_GATEWAY):
        body = make_batch(sequence=s, seed=100 * g + s,
                          started_at=f"2026-12-12T1{g}:{s // 60:02d}:{s % 60:02d}Z")
        body["gateway_id"] = f"gw-{g}"
        while not stop.is_set():
            try:
                response = httpx.post(f"{target['base']}/api/v1/ingest/batches",
                                      content=json.dumps(body), timeout=10, headers={
                                          "Authorization": f"Bearer {token}",
                                          "Content-Type": "application/json"})
            except httpx.TransportError:
                response = None
            if response is not None and response.status_code in (200, 201):
                acked.append((body["batch_id"], response.status_code))
                break
            assert response is None or response.status_code >= 500, response.text
            time.sleep(0.05)


@pytest.mark.slow
def test_sigkill_during_uploads_loses_no_acknowledged_batch(database_url, tmp_path):
    target, acked, stop = {}, [], threading.Event()
    with serving(database_url, log_path=tmp_path / "first.log") as base:
        target["base"] = base
        token = httpx.post(f"{base}/api/v1/vehicles", json=ZAFIRA, headers=ADMIN
                           ).json()["device_token"]
        threads = [threading.Thread(target=_gateway, args=(g, token, target, acked, stop))
                   for g in range(GATEWAYS)]
        for t in threads:
            t.start()
        while len(acked) < 10:  # pytest-timeout bounds gateways that never get through
            assert any(t.is_alive() for t in threads), "the gateways stopped before 10 acks"
            time.sleep(0.01)
    acked_before_kill = list(acked)  # the server is SIGKILLed here, uploads in flight
    assert 0 < len(acked_before_kill) < GATEWAYS * BATCHES_PER_GATEWAY
    try:
        with serving(database_url, log_path=tmp_path / "second.log") as base:
            target["base"] = base
            for t in threads:
                t.join(60)
    finally:
        stop.set()
    assert not any(t.is_alive() for t in threads)
    assert len({b for b, _ in acked}) == GATEWAYS * BATCHES_PER_GATEWAY  # retries filled in
    database = Database.from_url(database_url)
    with database.read() as session:
        stored = dict(session.execute(select(Batch.batch_id, Batch.n_samples)).all())
        chunks = dict(session.execute(select(Chunk.batch_id, func.count())
                                      .group_by(Chunk.batch_id)).all())
    database.dispose()
    assert set(stored) == {uuid.UUID(b) for b, _ in acked}  # each once (primary key)
    assert all(n == 2010 for n in stored.values())
    assert all(chunks.get(b) == 3 for b in stored)  # none partial
