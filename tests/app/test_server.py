"""The service as deployed: `ridewatch serve` processes on loopback, on SQLite and PostgreSQL."""

from __future__ import annotations

import contextlib
import datetime as dt
import json
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np
import pytest
from ingest_helpers import ADMIN, ADMIN_TOKEN, ZAFIRA, make_batch

from app.core.db import Database
from app.ingest.repository import read_channel
from app.models import AnalysisWork, Batch, Chunk

RIDEWATCH = str(Path(sys.executable).with_name("ridewatch"))
#: Shared by the workers of a `serve --workers N` (required for N > 1).
SESSION_SECRET = "session-secret-for-tests-0123456789abcdef"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def serving(database_url: str, *args: str, log_path: Path | None = None,
            extra_env: dict | None = None, env: dict | None = None):
    """A `ridewatch serve` process with ``args``; yields its base URL once ready.

    It runs in its own process group, so that every uvicorn worker is SIGKILLed at the end;
    stderr goes to ``log_path`` (a temporary file if None). Its in-process analysis worker is
    off unless ``extra_env`` turns it on (these tests inspect the work queue). ``env``: the
    process's whole environment instead (``database_url`` and the suite's settings unused)."""
    port = free_port()
    if env is None:
        env = {**os.environ, "RIDEWATCH_DATABASE_URL": database_url,
               "RIDEWATCH_ADMIN_TOKEN": ADMIN_TOKEN, "RIDEWATCH_WORKER_IN_PROCESS": "false",
               "RIDEWATCH_SESSION_SECRET": SESSION_SECRET, **(extra_env or {})}
    env = dict(env)
    env.pop("PROMETHEUS_MULTIPROC_DIR", None)
    with contextlib.ExitStack() as stack:
        if log_path is None:
            log_path = Path(stack.enter_context(tempfile.TemporaryDirectory())) / "serve.log"
        with open(log_path, "wb") as log:
            process = subprocess.Popen([RIDEWATCH, "serve", "--port", str(port), *args], env=env,
                                       stdout=log, stderr=log, start_new_session=True)
        base = f"http://127.0.0.1:{port}"
        try:
            while True:  # no wall-clock guess (a loaded machine imports slowly): the process
                # either becomes ready or exits, and pytest-timeout bounds a hang
                with contextlib.suppress(httpx.TransportError):
                    if httpx.get(f"{base}/readyz", timeout=5).status_code == 200:
                        break
                assert process.poll() is None, log_path.read_text()
                time.sleep(0.05)
            yield base
        finally:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


def upload(base: str, token: str, body: dict) -> httpx.Response:
    return httpx.post(f"{base}/api/v1/ingest/batches", content=json.dumps(body),
                      headers={"Authorization": f"Bearer {token}",
                               "Content-Type": "application/json"}, timeout=30)


@pytest.mark.slow
def test_concurrent_duplicates_on_two_workers_store_once(database_url):
    with serving(database_url) as first, serving(database_url) as second:
        token = httpx.post(f"{first}/api/v1/vehicles", json=ZAFIRA, headers=ADMIN
                           ).json()["device_token"]
        rounds, per_round = 4, 8
        for r in range(rounds):
            body = make_batch(sequence=r + 1, seed=r,
                              started_at=f"2026-12-12T10:15:{30 + r}.000Z")
            barrier = threading.Barrier(per_round)
            statuses: list[int] = []

            def send(base, barrier, statuses, body):
                barrier.wait()
                statuses.append(upload(base, token, body).status_code)

            threads = [threading.Thread(target=send, args=((first, second)[i % 2], barrier,
                                                           statuses, body))
                       for i in range(per_round)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            assert sorted(statuses) == [200] * (per_round - 1) + [201], statuses
    db = Database.from_url(database_url)
    with db.read() as session:
        assert session.query(Batch).count() == rounds
        assert session.query(Chunk).count() == 3 * rounds
        assert session.get(AnalysisWork, "zafira-001").pending_batches == rounds
    db.dispose()


@pytest.mark.slow
def test_restart_loses_no_acknowledged_batch(database_url):
    bodies = [make_batch(sequence=s, seed=s, started_at=f"2026-12-12T10:16:{s:02d}.000Z")
              for s in range(5)]
    with serving(database_url) as base:
        token = httpx.post(f"{base}/api/v1/vehicles", json=ZAFIRA, headers=ADMIN
                           ).json()["device_token"]
        acked = [body for body in bodies if upload(base, token, body).status_code == 201]
    # SIGKILL right after the last acknowledgement: no shutdown hook ran
    assert len(acked) == len(bodies)
    with serving(database_url) as base:
        stats = httpx.get(f"{base}/api/v1/vehicles/zafira-001", headers=ADMIN).json()["batches"]
        assert stats["count"] == len(acked) and stats["samples"] == 2010 * len(acked)
        assert all(upload(base, token, body).status_code == 200 for body in acked)
    db = Database.from_url(database_url)
    with db.read() as session:
        segments = read_channel(session, "zafira-001", "tyre_pressure", "front_left",
                                dt.datetime.fromisoformat("2026-12-12T10:16:00Z"),
                                dt.datetime.fromisoformat("2026-12-12T10:17:00Z"))
    db.dispose()
    np.testing.assert_array_equal(
        np.concatenate([s.samples for s in segments]),
        np.float32(np.concatenate([b["channels"][1]["samples"] for b in acked])))
