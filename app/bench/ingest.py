"""``ridewatch bench ingest``: sustained batch upload through one uvicorn worker.

Batches as the contract's gateways send them: 10 s x 2 channels x 1 kHz
(accelerometer and tyre pressure, 20000 samples, about 170 kB of JSON). The
same client (a few keep-alive connections, each sending back to back) runs
for a fixed time against

* the service on SQLite (a file, WAL, synchronous=FULL),
* the service on PostgreSQL (a throwaway cluster with durable defaults:
  fsync and synchronous_commit on), when PostgreSQL is installed,
* two bare FastAPI endpoints that only parse the same bodies and discard
  them (:mod:`app.bench.bare_app`): ``bare``, FastAPI's stock
  ``await request.json()`` (the baseline the targets name), and
  ``bare_orjson``, parsing with the service's own parser (the strict one:
  what the service adds beyond parsing).

Figures: samples/s committed (201 answers only, checked against the rows in
the database afterwards), p50/p99 latency, and each service run as ratios of
both baselines' samples/s. Service and baselines run on the same uvicorn
(httptools, uvloop; log level warning: no line per request). Targets:
>= 1.5 million samples/s per worker, >= 0.6 of ``bare``.
"""

from __future__ import annotations

import contextlib
import http.client
import json
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from pathlib import Path

import numpy as np

from app.bench.postgres import ThrowawayPostgres, find_bindir
from app.cli.service_commands import UVICORN_HTTP, UVICORN_LOOP
from app.core import migrations

DURATION_S = 10.0
RATE_HZ = 1000.0
SAMPLES_PER_BATCH = 2 * int(DURATION_S * RATE_HZ)
CONNECTIONS = 4
WARMUP_S = 1.0
MEASURE_S = 8.0
TARGET_SAMPLES_PER_S = 1.5e6
TARGET_RATIO = 0.6
ADMIN_TOKEN = "bench-admin-token-" + "0" * 16
VEHICLE = {"vehicle_id": "bench-001", "nodes": [
    {"node_id": "vib-fl", "sensor": "accelerometer", "position": "front_left",
     "sensitivity": 3.77},
    {"node_id": "dtps-fl", "sensor": "tyre_pressure", "position": "front_left",
     "sensitivity": 11.43}]}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Bodies:
    """Distinct batches (own batch_id, sequence, start time) over a few sample sets."""

    def __init__(self, n_sets: int = 8, seed: int = 0):
        rng = np.random.default_rng(seed)
        n = int(DURATION_S * RATE_HZ)
        self._channels = [json.dumps([
            {"node_id": "vib-fl", "sensor": "accelerometer", "position": "front_left",
             "sample_rate_hz": RATE_HZ, "unit": "m/s2",
             "samples": rng.normal(0.0, 2.0, n).round(4).tolist()},
            {"node_id": "dtps-fl", "sensor": "tyre_pressure", "position": "front_left",
             "sample_rate_hz": RATE_HZ, "unit": "kPa",
             "samples": rng.normal(0.0, 0.4, n).round(4).tolist()}]).encode()
            for _ in range(n_sets)]
        self._lock = threading.Lock()
        self._sequence = 0

    def next(self) -> bytes:
        with self._lock:
            self._sequence += 1
            sequence = self._sequence
        started = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(1.8e9 + DURATION_S * sequence))
        head = (f'{{"batch_id": "{uuid.uuid4()}", "vehicle_id": "{VEHICLE["vehicle_id"]}", '
                f'"gateway_id": "gw-bench", "sequence": {sequence}, '
                f'"started_at": "{started}.000Z", "channels": ').encode()
        return head + self._channels[sequence % len(self._channels)] + b"}"


def _drive(port: int, path: str, token: str | None, bodies: _Bodies) -> dict:
    """CONNECTIONS keep-alive clients for WARMUP_S + MEASURE_S; figures over the measured part."""
    headers = {"Content-Type": "application/json"}
    if token:
        headers["Authorization"] = f"Bearer {token}"
    start = time.perf_counter()
    measure_from, stop_at = start + WARMUP_S, start + WARMUP_S + MEASURE_S
    latencies_s: list[float] = []
    statuses: dict[int, int] = {}
    lock = threading.Lock()

    def client() -> None:
        connection = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
        while True:
            body = bodies.next()
            sent = time.perf_counter()
            if sent >= stop_at:
                break
            connection.request("POST", path, body=body, headers=headers)
            response = connection.getresponse()
            response.read()
            done = time.perf_counter()
            if sent >= measure_from and done <= stop_at:
                with lock:
                    latencies_s.append(done - sent)
                    statuses[response.status] = statuses.get(response.status, 0) + 1
        connection.close()

    threads = [threading.Thread(target=client) for _ in range(CONNECTIONS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    created = statuses.get(201, 0)
    latency_ms = np.array(latencies_s) * 1e3
    return {"batches_per_s": created / MEASURE_S,
            "samples_per_s": created * SAMPLES_PER_BATCH / MEASURE_S,
            "p50_ms": float(np.percentile(latency_ms, 50)) if latency_ms.size else None,
            "p99_ms": float(np.percentile(latency_ms, 99)) if latency_ms.size else None,
            "statuses": {str(k): v for k, v in sorted(statuses.items())}}


@contextlib.contextmanager
def _server(command: list[str], env: dict, port: int):
    process = subprocess.Popen(command, env={**os.environ, **env}, stdout=subprocess.DEVNULL,
                               stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 30
        while True:
            with contextlib.suppress(OSError):
                connection = http.client.HTTPConnection("127.0.0.1", port, timeout=1)
                connection.request("GET", "/readyz")
                if connection.getresponse().status == 200:
                    break
            if process.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"server did not start: {process.stderr.read().decode()}")
            time.sleep(0.1)
        yield
    finally:
        process.terminate()
        process.wait()


def _post_json(port: int, path: str, body: dict, token: str) -> dict:
    connection = http.client.HTTPConnection("127.0.0.1", port, timeout=30)
    connection.request("POST", path, body=json.dumps(body),
                       headers={"Content-Type": "application/json",
                                "Authorization": f"Bearer {token}"})
    response = connection.getresponse()
    return json.loads(response.read())


def _service_run(database_url: str) -> dict:
    migrations.upgrade(database_url)
    port = _free_port()
    # Ingestion alone: no in-process analysis worker competing for the one worker's CPU.
    env = {"RIDEWATCH_DATABASE_URL": database_url, "RIDEWATCH_ADMIN_TOKEN": ADMIN_TOKEN,
           "RIDEWATCH_RATE_LIMIT_PER_S": "1000000", "RIDEWATCH_RATE_LIMIT_BURST": "1000000",
           "RIDEWATCH_WORKER_IN_PROCESS": "false"}
    command = [str(Path(sys.executable).with_name("ridewatch")), "serve", "--port", str(port),
               "--workers", "1", "--log-level", "warning"]
    with _server(command, env, port):
        token = _post_json(port, "/api/v1/vehicles", VEHICLE, ADMIN_TOKEN)["device_token"]
        figures = _drive(port, "/api/v1/ingest/batches", token, _Bodies())
    figures["rows_committed"] = _count_batches(database_url)
    return figures


def _count_batches(database_url: str) -> int:
    from sqlalchemy import func, select

    from app.core.db import Database
    from app.models import Batch

    database = Database.from_url(database_url)
    with database.read() as session:
        count = session.execute(select(func.count()).select_from(Batch)).scalar_one()
    database.dispose()
    return count


def _bare_runs() -> dict:
    port = _free_port()
    command = [sys.executable, "-m", "uvicorn", "app.bench.bare_app:create_bare_app",
               "--factory", "--port", str(port), "--workers", "1", "--log-level", "warning",
               "--http", UVICORN_HTTP, "--loop", UVICORN_LOOP]
    with _server(command, {}, port):
        return {"bare": _drive(port, "/bare", None, _Bodies()),
                "bare_orjson": _drive(port, "/bare-orjson", None, _Bodies())}


def run(json_output: bool = False) -> dict:
    """Measure, print and return the figures."""
    results: dict = {"batch": f"{DURATION_S:g} s x 2 channels x {RATE_HZ:g} Hz "
                              f"({SAMPLES_PER_BATCH} samples, JSON)",
                     "connections": CONNECTIONS, "measured_s": MEASURE_S, **_bare_runs()}
    with tempfile.TemporaryDirectory(prefix="rw-bench-") as tmp:
        results["sqlite"] = _service_run(f"sqlite:///{Path(tmp) / 'bench.db'}")
    if find_bindir() is not None:
        with ThrowawayPostgres(durable=True) as cluster:
            results["postgresql"] = _service_run(cluster.create_database("bench"))
    bare, strict = results["bare"]["samples_per_s"], results["bare_orjson"]["samples_per_s"]
    for name in ("sqlite", "postgresql"):
        if name in results:
            figures = results[name]
            figures["ratio_to_bare"] = figures["samples_per_s"] / bare if bare else None
            figures["ratio_to_bare_orjson"] = figures["samples_per_s"] / strict if strict else None
            figures["meets_targets"] = bool(
                figures["samples_per_s"] >= TARGET_SAMPLES_PER_S
                and (figures["ratio_to_bare"] or 0) >= TARGET_RATIO)
    if json_output:
        print(json.dumps(results, indent=2))
    else:
        print(f"ingest: {results['batch']}, {CONNECTIONS} connections, {MEASURE_S:g} s measured")
        print("  baselines (parse and discard):")
        _print_line("bare", results["bare"], "FastAPI's stock request.json(): the target's baseline")
        _print_line("bare_orjson", results["bare_orjson"], "orjson, for information")
        print("  service (committed, durable):")
        for name in ("sqlite", "postgresql"):
            if name not in results:
                print(f"  {name:<11} skipped (PostgreSQL not installed)")
                continue
            f = results[name]
            _print_line(name, f, f"{f['ratio_to_bare']:.2f} x bare "
                                 f"({f['ratio_to_bare_orjson']:.2f} x bare_orjson), "
                                 f"{f['rows_committed']} rows")
        print(f"  targets: >= {TARGET_SAMPLES_PER_S / 1e6:g} M samples/s committed and "
              f">= {TARGET_RATIO} x bare")
    return results


def _print_line(name: str, f: dict, note: str) -> None:
    print(f"  {name:<11} {f['samples_per_s'] / 1e6:6.2f} M samples/s "
          f"({f['batches_per_s']:6.1f} batches/s)  p50 {f['p50_ms']:6.1f} ms  "
          f"p99 {f['p99_ms']:6.1f} ms  statuses {f['statuses']}  {note}")
