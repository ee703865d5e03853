"""``ridewatch bench ingest``: sustained batch upload through one uvicorn worker.

Batches as the contract's gateways send them: 10 s x 2 channels x 1 kHz
(accelerometer and tyre pressure, 20000 samples, about 170 kB of JSON). The
same closed-loop client (keep-alive connections, each the gateway of a
vehicle of its own, sending back to back) runs for a fixed time at each of
:data:`CONNECTION_LEVELS` concurrent connections against

* the service on SQLite (a file, WAL, synchronous=FULL),
* the service on PostgreSQL (a throwaway cluster with durable defaults:
  fsync and synchronous_commit on), when PostgreSQL is installed,
* two bare FastAPI endpoints that only parse the same bodies and discard
  them (:mod:`app.tools.bench.bare_app`): ``bare``, FastAPI's stock
  ``await request.json()`` (the baseline the targets name), and
  ``bare_orjson``, parsing with orjson (for information).

A fleet's gateways upload concurrently: a worker taking 300 batches/s is
serving some 3000 cars, with (Little's law) about throughput x latency of
them in flight at once. With few connections a closed loop measures latency
(each connection waits for its commit), not throughput; the sweep shows both.
Throughput is each target's best over the sweep, and the ratio to ``bare`` is
taken between those (and is printed per level too).

Figures: samples/s committed (201 answers in the measured part), p50/p99
latency; afterwards the rows in the database are checked to be exactly the
201 answers of the whole run (warm-up included). Service and baselines run on the
same uvicorn (httptools, uvloop; log level warning: no line per request).
Targets: >= 1.5 million samples/s per worker, >= 0.6 of ``bare``.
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

from app.core import migrations
from app.ops.http_protocol import UVICORN_HTTP, UVICORN_LOOP
from app.tools.postgres import ThrowawayPostgres, find_bindir

DURATION_S = 10.0
RATE_HZ = 1000.0
SAMPLES_PER_BATCH = 2 * int(DURATION_S * RATE_HZ)
#: Concurrent client connections, one run at each.
CONNECTION_LEVELS = (4, 16, 32)
WARMUP_S = 1.0
MEASURE_S = 8.0
#: Data time of every gateway's first batch, s since the epoch: a week ago (ten-second batches
#: follow it for at most a few hours), within the service's data-time window.
_FIRST_S = time.time() - 7 * 86400
TARGET_SAMPLES_PER_S = 1.5e6
TARGET_RATIO = 0.6
ADMIN_TOKEN = "bench-admin-token-" + "0" * 16
NODES = [{"node_id": "vib-fl", "sensor": "accelerometer", "position": "front_left",
          "sensitivity": 3.77},
         {"node_id": "dtps-fl", "sensor": "tyre_pressure", "position": "front_left",
          "sensitivity": 11.43}]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Fleet:
    """One gateway per connection, each its own vehicle: distinct batches (own batch_id, the
    gateway's next sequence and start time) over a few sample sets."""

    def __init__(self, gateways: int, n_sets: int = 8, seed: int = 0):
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
        self.vehicle_ids = [f"bench-{i:03d}" for i in range(gateways)]
        self._sequences = [0] * gateways
        self.tokens: list[str | None] = [None] * gateways

    def next(self, gateway: int) -> bytes:
        """The gateway's next batch (called by its one client thread)."""
        self._sequences[gateway] += 1
        sequence = self._sequences[gateway]
        started = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(_FIRST_S + DURATION_S * sequence))
        head = (f'{{"batch_id": "{uuid.uuid4()}", "vehicle_id": "{self.vehicle_ids[gateway]}", '
                f'"gateway_id": "gw-{gateway:03d}", "sequence": {sequence}, '
                f'"started_at": "{started}.000Z", "channels": ').encode()
        return head + self._channels[(sequence + gateway) % len(self._channels)] + b"}"


def _drive(port: int, path: str, fleet: _Fleet, connections: int) -> dict:
    """The fleet's first ``connections`` gateways, one keep-alive connection each, for
    WARMUP_S + MEASURE_S; figures over the measured part, and ``created_all``, every 201."""
    start = time.perf_counter()
    measure_from, stop_at = start + WARMUP_S, start + WARMUP_S + MEASURE_S
    latencies_s: list[float] = []
    statuses: dict[int, int] = {}
    created_all = [0] * connections
    lock = threading.Lock()

    def client(gateway: int) -> None:
        headers = {"Content-Type": "application/json"}
        if fleet.tokens[gateway]:
            headers["Authorization"] = f"Bearer {fleet.tokens[gateway]}"
        connection = http.client.HTTPConnection("127.0.0.1", port, timeout=60)
        while True:
            body = fleet.next(gateway)
            sent = time.perf_counter()
            if sent >= stop_at:
                break
            connection.request("POST", path, body=body, headers=headers)
            response = connection.getresponse()
            response.read()
            done = time.perf_counter()
            created_all[gateway] += response.status == 201
            if sent >= measure_from and done <= stop_at:
                with lock:
                    latencies_s.append(done - sent)
                    statuses[response.status] = statuses.get(response.status, 0) + 1
        connection.close()

    threads = [threading.Thread(target=client, args=(i,)) for i in range(connections)]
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
            "statuses": {str(k): v for k, v in sorted(statuses.items())},
            "created_all": sum(created_all)}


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
        fleet = _Fleet(max(CONNECTION_LEVELS))
        fleet.tokens = [_post_json(port, "/api/v1/vehicles",
                                   {"vehicle_id": vehicle_id, "nodes": NODES},
                                   ADMIN_TOKEN)["device_token"] for vehicle_id in fleet.vehicle_ids]
        by_level = {n: _drive(port, "/api/v1/ingest/batches", fleet, n)
                    for n in CONNECTION_LEVELS}
    rows = _count_batches(database_url)
    # each 201 answer is one new row, and no other answer adds one
    return {"by_connections": by_level, "rows_committed": rows,
            "rows_match_201s": rows == sum(f["created_all"] for f in by_level.values())}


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
    command = [sys.executable, "-m", "uvicorn", "app.tools.bench.bare_app:create_bare_app",
               "--factory", "--port", str(port), "--workers", "1", "--log-level", "warning",
               "--http", UVICORN_HTTP, "--loop", UVICORN_LOOP]
    with _server(command, {}, port):
        return {name: {"by_connections": {n: _drive(port, path, _Fleet(max(CONNECTION_LEVELS)), n)
                                          for n in CONNECTION_LEVELS}}
                for name, path in (("bare", "/bare"), ("bare_orjson", "/bare-orjson"))}


def run(json_output: bool = False) -> dict:
    """Measure, print and return the figures."""
    results: dict = {"batch": f"{DURATION_S:g} s x 2 channels x {RATE_HZ:g} Hz "
                              f"({SAMPLES_PER_BATCH} samples, JSON)",
                     "connection_levels": list(CONNECTION_LEVELS), "measured_s": MEASURE_S,
                     **_bare_runs()}
    with tempfile.TemporaryDirectory(prefix="rw-bench-") as tmp:
        results["sqlite"] = _service_run(f"sqlite:///{Path(tmp) / 'bench.db'}")
    if find_bindir() is not None:
        with ThrowawayPostgres(durable=True) as cluster:
            results["postgresql"] = _service_run(cluster.create_database("bench"))
    targets = [name for name in ("bare", "bare_orjson", "sqlite", "postgresql") if name in results]
    for name in targets:
        figures = results[name]
        best = max(figures["by_connections"], key=lambda n: figures["by_connections"][n]
                   ["samples_per_s"])
        figures["samples_per_s"] = figures["by_connections"][best]["samples_per_s"]
        figures["best_at_connections"] = best
    bare = results["bare"]["samples_per_s"]
    for name in ("sqlite", "postgresql"):
        if name in results:
            figures = results[name]
            figures["ratio_to_bare"] = figures["samples_per_s"] / bare if bare else None
            figures["ratio_to_bare_by_connections"] = {
                n: f["samples_per_s"] / results["bare"]["by_connections"][n]["samples_per_s"]
                for n, f in figures["by_connections"].items()}
            figures["meets_targets"] = bool(
                figures["samples_per_s"] >= TARGET_SAMPLES_PER_S
                and (figures["ratio_to_bare"] or 0) >= TARGET_RATIO)
    if json_output:
        print(json.dumps(results, indent=2))
        return results
    print(f"ingest: {results['batch']}, {MEASURE_S:g} s measured at each of "
          f"{', '.join(map(str, CONNECTION_LEVELS))} connections")
    print(f"  {'target':<11} {'conns':>5} {'M samples/s':>11} {'batches/s':>9} {'p50 ms':>7} "
          f"{'p99 ms':>7}  {'x bare':>6}  statuses")
    for name in targets:
        for n, f in results[name]["by_connections"].items():
            ratio = results[name].get("ratio_to_bare_by_connections", {}).get(n)
            print(f"  {name:<11} {n:>5} {f['samples_per_s'] / 1e6:11.2f} "
                  f"{f['batches_per_s']:9.1f} {_ms(f['p50_ms'])} {_ms(f['p99_ms'])}  "
                  f"{'' if ratio is None else f'{ratio:6.2f}':>6}  {f['statuses']}")
    if "postgresql" not in results:
        print("  postgresql  skipped (PostgreSQL not installed)")
    print("  throughput (best over the sweep), committed and durable:")
    for name in ("sqlite", "postgresql"):
        if name in results:
            f = results[name]
            print(f"  {name:<11} {f['samples_per_s'] / 1e6:.2f} M samples/s "
                  f"(at {f['best_at_connections']} connections) = {f['ratio_to_bare']:.2f} x bare "
                  f"({bare / 1e6:.2f} M samples/s at {results['bare']['best_at_connections']}); "
                  f"{f['rows_committed']} rows, {'=' if f['rows_match_201s'] else 'NOT ='} "
                  f"the 201 answers; targets {'met' if f['meets_targets'] else 'MISSED'}")
    print(f"  targets: >= {TARGET_SAMPLES_PER_S / 1e6:g} M samples/s committed and "
          f">= {TARGET_RATIO} x bare")
    return results


def _ms(value: float | None) -> str:
    return f"{'-':>7}" if value is None else f"{value:7.1f}"
