"""Load: simulated gateways posting 1 s batches to `ridewatch serve --workers 2` on PostgreSQL.

``ridewatch bench load`` (or ``python -m app.tools.bench.load --minutes M --gateways N``): a
throwaway PostgreSQL cluster with its durable defaults (fsync on), the service as a real
``ridewatch serve --workers 2`` subprocess on 127.0.0.1 only, with
``RIDEWATCH_WORKER_IN_PROCESS=false`` (no analysis thread competing with the uploads: analysis
runs in `ridewatch worker` processes in production and is not measured here). Each of N gateways
(one vehicle each, its own device token) posts one contract batch per second of data time
(accelerometer and tyre pressure at 1 kHz and speed at 10 Hz: 2010 samples, JSON, identity
encoding) for M minutes, on a fixed 1 s schedule with a random phase; a batch answered with
anything but 2xx (or not answered) is retried with the same ``batch_id``, backing off (Retry-After
when given), as the gateway protocol says. Everything is bounded: N x 60 M batches, at most
:data:`MAX_ATTEMPTS` attempts each, and a deadline.

Figures: stored batches/s and samples/s against the offered rate (N batches/s, the baseline),
latency p50/p99 of every answered attempt against the p50 of the same upload made one at a time
on the idle service before the load (the baseline), answers by status, transport errors, and the
exactly-once proof: the batch_ids answered 2xx compared with the rows in ``batches`` (each once,
with all its samples and chunks). The load generator shares the machine with the service (one
asyncio process, httpx), and the machine may be shared with others: the load average is printed.
"""

from __future__ import annotations

import argparse
import asyncio
import datetime as dt
import json
import os
import random
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

#: Attempts per batch at most (the gateway gives up on a batch after these; counted as lost).
MAX_ATTEMPTS = 20
#: Uploads one at a time before the load (the latency baseline), and their first sequence
#: (data far after the load's, so they are batches of their own).
UNLOADED_UPLOADS, UNLOADED_FIRST = 50, 10**6
#: Seconds after the last scheduled batch for retries to finish.
DRAIN_S = 120.0
FAST_RATE_HZ, SPEED_RATE_HZ = 1000.0, 10.0
SAMPLES_PER_BATCH = int(2 * FAST_RATE_HZ + SPEED_RATE_HZ)
CHANNELS_PER_BATCH = 3
#: Data time of the first batches: a day ago, within the service's data-time window.
T0 = dt.datetime.now(dt.UTC).replace(microsecond=0) - dt.timedelta(days=1)
_NAMESPACE = uuid.UUID("3c2f7d1e-0b9a-4a51-8e6d-5f0a9c7b2e41")
_NODES = [{"node_id": "vib-fl", "sensor": "accelerometer", "position": "front_left",
           "sensitivity": 3.770},
          {"node_id": "dtps-fl", "sensor": "tyre_pressure", "position": "front_left",
           "sensitivity": 11.43},
          {"node_id": "can", "sensor": "speed"}]


@dataclass
class Tally:
    """What the gateways saw: latency of every answered attempt, answers by status."""

    latencies_s: list[float] = field(default_factory=list)
    statuses: Counter = field(default_factory=Counter)
    transport_errors: Counter = field(default_factory=Counter)
    acked: set[str] = field(default_factory=set)
    given_up: list[str] = field(default_factory=list)
    retries: int = 0
    max_lag_s: float = 0.0  #: furthest a gateway fell behind its 1 s schedule


class Gateway:
    """One vehicle's gateway: the same 1 s of samples each time (pre-encoded), new ids."""

    def __init__(self, index: int, token: str, seed: int):
        rng = np.random.default_rng(seed)
        n = int(FAST_RATE_HZ)
        self.vehicle_id, self.gateway_id = f"load-{index:04d}", f"gw-{index:04d}"
        self.headers = {"Authorization": f"Bearer {token}", "Content-Type": "application/json"}
        channels = [
            {"node_id": "vib-fl", "sensor": "accelerometer", "position": "front_left",
             "sample_rate_hz": FAST_RATE_HZ, "unit": "m/s2",
             "samples": rng.normal(0.0, 2.0, n).round(4).tolist()},
            {"node_id": "dtps-fl", "sensor": "tyre_pressure", "position": "front_left",
             "sample_rate_hz": FAST_RATE_HZ, "unit": "kPa",
             "samples": rng.normal(0.0, 0.4, n).round(4).tolist()},
            {"node_id": "can", "sensor": "speed", "sample_rate_hz": SPEED_RATE_HZ,
             "unit": "km/h", "samples": (50.0 + rng.normal(0.0, 0.2, int(SPEED_RATE_HZ)))
             .round(2).tolist()}]
        self._channels = json.dumps(channels)

    def batch(self, sequence: int) -> tuple[str, bytes]:
        """(batch_id, body) of the batch starting ``sequence`` seconds after T0."""
        batch_id = str(uuid.uuid5(_NAMESPACE, f"{self.gateway_id}/{sequence}"))
        started = (T0 + dt.timedelta(seconds=sequence)).isoformat().replace("+00:00", "Z")
        head = json.dumps({"batch_id": batch_id, "vehicle_id": self.vehicle_id,
                           "gateway_id": self.gateway_id, "sequence": sequence,
                           "started_at": started})
        return batch_id, f'{head[:-1]}, "channels": {self._channels}}}'.encode()


async def _post(client: httpx.AsyncClient, gateway: Gateway, body: bytes, tally: Tally
                ) -> httpx.Response | None:
    t = time.perf_counter()
    try:
        response = await client.post("/api/v1/ingest/batches", content=body,
                                     headers=gateway.headers)
    except httpx.TransportError as exc:
        tally.transport_errors[type(exc).__name__] += 1
        return None
    tally.latencies_s.append(time.perf_counter() - t)
    tally.statuses[response.status_code] += 1
    return response


async def _drive(client: httpx.AsyncClient, gateway: Gateway, n_batches: int, start: float,
                 deadline: float, tally: Tally) -> None:
    """Batch k at ``start + k`` s (or at once, if behind); each until 2xx, as the contract says."""
    for k in range(n_batches):
        await asyncio.sleep(max(0.0, start + k - time.monotonic()))
        tally.max_lag_s = max(tally.max_lag_s, time.monotonic() - (start + k))
        batch_id, body = gateway.batch(k)
        for attempt in range(MAX_ATTEMPTS):
            response = await _post(client, gateway, body, tally)
            if response is not None and response.is_success:
                tally.acked.add(batch_id)
                break
            if response is not None and 400 <= response.status_code < 500 \
                    and response.status_code != 429:
                tally.given_up.append(batch_id)  # refused: a gateway does not retry these
                break
            if attempt == MAX_ATTEMPTS - 1 or time.monotonic() > deadline:
                tally.given_up.append(batch_id)
                break
            tally.retries += 1
            wait = min(30.0, 0.25 * 2**attempt) * random.uniform(0.75, 1.25)
            if response is not None and "Retry-After" in response.headers:
                wait = float(response.headers["Retry-After"])
            await asyncio.sleep(wait)


async def _unloaded_latencies(base: str, gateway: Gateway, n: int) -> list[float]:
    """The same upload one at a time on the idle service (batches of a far-off data time)."""
    tally = Tally()
    async with httpx.AsyncClient(base_url=base, timeout=30.0) as client:
        for k in range(n):
            await _post(client, gateway, gateway.batch(UNLOADED_FIRST + k)[1], tally)
    return tally.latencies_s


async def _load(base: str, gateways: list[Gateway], minutes: float) -> tuple[Tally, float]:
    n_batches = int(round(minutes * 60))
    limits = httpx.Limits(max_connections=len(gateways), max_keepalive_connections=len(gateways))
    tally = Tally()
    start = time.monotonic() + 1.0
    deadline = start + n_batches + DRAIN_S
    async with httpx.AsyncClient(base_url=base, timeout=30.0, limits=limits) as client:
        await asyncio.gather(*(_drive(client, g, n_batches, start + random.random(), deadline,
                                      tally) for g in gateways))
    return tally, time.monotonic() - start  # from the first scheduled batch to the last answer


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(url: str, admin: str, workers: int, log_path: Path) -> tuple[subprocess.Popen, str]:
    port = _free_port()
    env = {**os.environ, "RIDEWATCH_DATABASE_URL": url, "RIDEWATCH_ADMIN_TOKEN": admin,
           "RIDEWATCH_WORKER_IN_PROCESS": "false",
           "RIDEWATCH_SESSION_SECRET": secrets.token_hex(32)}  # shared by the workers
    env.pop("PROMETHEUS_MULTIPROC_DIR", None)
    with open(log_path, "wb") as log:
        process = subprocess.Popen(
            [str(Path(sys.executable).with_name("ridewatch")), "serve", "--host", "127.0.0.1",
             "--port", str(port), "--workers", str(workers), "--log-level", "warning"],
            env=env, stdout=log, stderr=log, start_new_session=True)
    base = f"http://127.0.0.1:{port}"
    deadline = time.monotonic() + 60
    while True:
        try:
            if httpx.get(f"{base}/readyz", timeout=1).status_code == 200:
                return process, base
        except httpx.TransportError:
            pass
        if process.poll() is not None or time.monotonic() > deadline:
            process.kill()
            raise RuntimeError(f"the service did not start: {log_path.read_text()[-2000:]}")
        time.sleep(0.1)


def _stored(url: str) -> tuple[Counter, dict, dict]:
    """Rows per batch_id, samples per batch and chunks per batch in the database."""
    from sqlalchemy import func, select

    from app.core.db import Database
    from app.models import Batch, Chunk

    database = Database.from_url(url)
    try:
        with database.read() as session:
            rows = Counter(str(b) for b, in session.execute(select(Batch.batch_id)))
            samples = {str(b): n for b, n in session.execute(
                select(Batch.batch_id, Batch.n_samples))}
            chunks = {str(b): n for b, n in session.execute(
                select(Chunk.batch_id, func.count()).group_by(Chunk.batch_id))}
    finally:
        database.dispose()
    return rows, samples, chunks


def _percentile_ms(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q) * 1000) if values else None


def run(json_output: bool = False, minutes: float = 5.0, gateways: int = 200,
        workers: int = 2) -> dict:
    from app.core import migrations
    from app.tools.postgres import ThrowawayPostgres

    admin = secrets.token_urlsafe(32)
    with ThrowawayPostgres(durable=True) as cluster, tempfile.TemporaryDirectory() as tmp:
        url = cluster.create_database("load")
        migrations.upgrade(url)
        process, base = _serve(url, admin, workers, Path(tmp) / "serve.log")
        try:
            fleet = []
            with httpx.Client(base_url=base, timeout=30.0) as client:
                for i in range(gateways):
                    response = client.post("/api/v1/vehicles", headers={
                        "Authorization": f"Bearer {admin}"}, json={
                        "vehicle_id": f"load-{i:04d}", "nodes": _NODES})
                    response.raise_for_status()
                    fleet.append(Gateway(i, response.json()["device_token"], seed=i))
            unloaded = asyncio.run(_unloaded_latencies(base, fleet[0], UNLOADED_UPLOADS))
            load_before, cpu_before_s = os.getloadavg(), time.process_time()
            tally, wall_s = asyncio.run(_load(base, fleet, minutes))
            load_after, generator_cpu_s = os.getloadavg(), time.process_time() - cpu_before_s
        finally:
            os.killpg(process.pid, signal.SIGKILL)  # its own session: the uvicorn workers too
            process.wait()
        rows, samples, chunks = _stored(url)
    unloaded_ids = {fleet[0].batch(UNLOADED_FIRST + k)[0] for k in range(UNLOADED_UPLOADS)}
    load_ids = set(rows) - unloaded_ids
    offered = gateways * int(round(minutes * 60))
    stored_s = len(load_ids) / wall_s
    unloaded_p50 = _percentile_ms(unloaded, 50)
    p99 = _percentile_ms(tally.latencies_s, 99)
    figures = {
        "gateways": gateways, "minutes": minutes, "serve_workers": workers,
        "database": "postgresql (throwaway cluster, fsync on)", "analysis_in_process": False,
        "batches_offered": offered, "batches_acknowledged": len(tally.acked),
        "wall_s": wall_s, "max_schedule_lag_s": tally.max_lag_s,
        "batches_per_s": stored_s, "samples_per_s": stored_s * SAMPLES_PER_BATCH,
        "offered_batches_per_s": float(gateways),
        "throughput_vs_offered": stored_s / gateways,
        "latency_p50_ms": _percentile_ms(tally.latencies_s, 50), "latency_p99_ms": p99,
        "latency_max_ms": max(tally.latencies_s) * 1000 if tally.latencies_s else None,
        "unloaded_latency_p50_ms": unloaded_p50,
        "p99_vs_unloaded_p50": p99 / unloaded_p50 if p99 and unloaded_p50 else None,
        "answers_by_status": {str(s): n for s, n in sorted(tally.statuses.items())},
        "transport_errors": dict(tally.transport_errors), "retries": tally.retries,
        "given_up": len(tally.given_up),
        "exactly_once": {
            "acknowledged_not_stored": len(tally.acked - load_ids),
            "stored_not_acknowledged": len(load_ids - tally.acked),
            "batch_ids_stored_more_than_once": sum(n > 1 for n in rows.values()),
            "incomplete_batches": sum(samples[b] != SAMPLES_PER_BATCH
                                      or chunks.get(b) != CHANNELS_PER_BATCH for b in load_ids),
        },
        "load_average_before": load_before, "load_average_after": load_after,
        "cpus": os.cpu_count(), "generator_cpu_s": generator_cpu_s,
        "generator_cpu_share": generator_cpu_s / wall_s,
    }
    figures["exactly_once"]["ok"] = not any(figures["exactly_once"].values())
    if json_output:
        print(json.dumps(figures, indent=2))
    else:
        _print(figures)
    return figures


def _print(f: dict) -> None:
    once = f["exactly_once"]
    print(f"{f['gateways']} gateways x {f['minutes']:g} min of 1 s batches ({SAMPLES_PER_BATCH} "
          f"samples) -> ridewatch serve --workers {f['serve_workers']} on {f['database']}, "
          f"analysis not in process; {f['cpus']} CPUs, load average "
          f"{f['load_average_before'][0]:.1f} before, {f['load_average_after'][0]:.1f} after; "
          f"the load generator used {f['generator_cpu_share']:.2f} CPU")
    print(f"stored {f['batches_per_s']:.1f} batches/s ({f['samples_per_s'] / 1e3:.0f} k samples/s)"
          f" = {f['throughput_vs_offered']:.3f} x offered {f['offered_batches_per_s']:.0f}/s, "
          f"over {f['wall_s']:.1f} s; furthest behind schedule {f['max_schedule_lag_s']:.2f} s")
    print(f"latency p50 {f['latency_p50_ms']:.1f} ms, p99 {f['latency_p99_ms']:.1f} ms "
          f"(= {f['p99_vs_unloaded_p50']:.1f} x unloaded p50 {f['unloaded_latency_p50_ms']:.1f} "
          f"ms), max {f['latency_max_ms']:.0f} ms")
    print(f"answers {f['answers_by_status']}, transport errors {f['transport_errors'] or 0}, "
          f"retries {f['retries']}, given up {f['given_up']}")
    print(f"exactly once: {'OK' if once['ok'] else 'FAILED'} ({f['batches_acknowledged']} of "
          f"{f['batches_offered']} acknowledged; acknowledged but not stored "
          f"{once['acknowledged_not_stored']}, stored but never acknowledged "
          f"{once['stored_not_acknowledged']}, stored twice "
          f"{once['batch_ids_stored_more_than_once']}, incomplete {once['incomplete_batches']})")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m app.tools.bench.load",
                                     description=__doc__.split("\n")[0])
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--minutes", type=float, default=5.0)
    parser.add_argument("--gateways", type=int, default=200)
    args = parser.parse_args(argv)
    run(args.json, minutes=args.minutes, gateways=args.gateways)
    return 0


if __name__ == "__main__":
    sys.exit(main())
