"""``ridewatch demo``: a simulated car through the real service, end to end.

Migrates the database, starts the service on loopback (uvicorn in a thread), registers a
vehicle with front-left nodes, simulates a drive (:func:`model.sensors.simulate_drive`: a
healthy stretch long enough to learn the baseline, then a fault at the front left), uploads it
as the contract's batches (10 s, gzip, device token) over HTTP, runs the analysis worker as data
arrives and prints progress, then the health and the faults read back over HTTP.
"""

from __future__ import annotations

import datetime as dt
import gzip
import json
import secrets
import socket
import threading
import time
import uuid
from collections.abc import Callable, Iterator

import httpx
import numpy as np

from model.sensors import SensorStream

#: Default fault sizes, % (issue 5's targets): tyre pressure drop, damping loss, stiffness loss.
DEFAULT_SIZE_PCT = {"tyre": 20.0, "damper": 30.0, "spring": 25.0}
DEMO_NODES = [
    {"node_id": "vib-fl", "sensor": "accelerometer", "position": "front_left", "sensitivity": 3.770},
    {"node_id": "dtps-fl", "sensor": "tyre_pressure", "position": "front_left", "sensitivity": 11.43},
    {"node_id": "can", "sensor": "speed"},
]
_BATCH_NAMESPACE = uuid.UUID("0b8f6f3e-5d1c-4f7e-9a55-2d2f4a1c9e10")


def stream_batches(stream: SensorStream, vehicle_id: str, started_at: dt.datetime,
                   nodes: list[dict] = DEMO_NODES, gateway_id: str = "gw-demo",
                   batch_s: float = 10.0, first_sequence: int = 1) -> Iterator[dict]:
    """The stream as contract batches of ``batch_s`` (data time ``started_at`` = stream start).

    ``batch_id`` is a UUID derived from vehicle, gateway and sequence (a retry reuses it).
    """
    node_of = {(n["sensor"], n.get("position")): n["node_id"] for n in nodes}
    n_batches = int(np.ceil(max(c.duration_s for c in stream.channels) / batch_s - 1e-9))
    for b in range(n_batches):
        sequence = first_sequence + b
        t0 = started_at + dt.timedelta(seconds=b * batch_s)
        channels = []
        for c in stream.channels:
            lo, hi = int(round(b * batch_s * c.sample_rate_hz)), int(round((b + 1) * batch_s * c.sample_rate_hz))
            channel = {"node_id": node_of[c.sensor, c.position], "sensor": c.sensor,
                       "sample_rate_hz": c.sample_rate_hz, "unit": c.unit,
                       "samples": np.asarray(c.samples[lo:hi], np.float32).tolist()}
            if c.position is not None:
                channel["position"] = c.position
            channels.append(channel)
        yield {"batch_id": str(uuid.uuid5(_BATCH_NAMESPACE, f"{vehicle_id}/{gateway_id}/{sequence}")),
               "vehicle_id": vehicle_id, "gateway_id": gateway_id, "sequence": sequence,
               "started_at": t0.isoformat(timespec="milliseconds").replace("+00:00", "Z"),
               "channels": channels}


def upload(client: httpx.Client, device_token: str, batch: dict, attempts: int = 5) -> dict:
    """POST one batch gzip-compressed, retrying 429/503 (same batch_id) after Retry-After."""
    body = gzip.compress(json.dumps(batch).encode(), compresslevel=1)
    headers = {"Authorization": f"Bearer {device_token}", "Content-Type": "application/json",
               "Content-Encoding": "gzip"}
    for attempt in range(attempts):
        response = client.post("/api/v1/ingest/batches", content=body, headers=headers)
        if response.status_code not in (429, 503) or attempt == attempts - 1:
            response.raise_for_status()
            return response.json()
        time.sleep(float(response.headers.get("Retry-After", "1")))
    raise AssertionError("unreachable")


def demo_drive(minutes: float, fault: str, size_pct: float, onset_min: float, rate_hz: float,
               seed: int = 0) -> SensorStream:
    """A drive on class B-C roads at 40-80 km/h, the front-left fault from ``onset_min`` on."""
    from model.parameters import Faults, load_profile
    from model.sensors import Phase, RoadSegment, simulate_drive

    duration_s = minutes * 60.0
    faults = {"tyre": Faults(tyre_pressure_drop_pct={"front_left": size_pct}),
              "damper": Faults(damper_scale={"front_left": 1 - size_pct / 100}),
              "spring": Faults(spring_scale={"front_left": 1 - size_pct / 100}),
              "none": Faults()}[fault]
    knots = np.arange(0.0, duration_s + 300.0, 300.0)
    speeds = 60.0 + 20.0 * np.sin(np.arange(knots.size) * 1.3)
    roads = [RoadSegment(0.0, "B", 2.0, seed + 1), RoadSegment(duration_s / 3, "C", 1.8, seed + 2)]
    phases = [Phase(0.0)] + ([Phase(onset_min * 60.0, faults)] if fault != "none" else [])
    return simulate_drive(load_profile(), duration_s, (knots, speeds), roads=roads, phases=phases,
                          rate_hz=rate_hz, seed=seed)


class LoopbackServer:
    """The service under uvicorn on 127.0.0.1 in a background thread (a context manager)."""

    def __init__(self, app):
        import uvicorn

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        self.server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=self.port,
                                                    log_level="warning", lifespan="on"))
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def __enter__(self) -> "LoopbackServer":
        self.thread.start()
        deadline = time.monotonic() + 30.0
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the service did not start (see the log above)")
            time.sleep(0.02)
        return self

    def __exit__(self, *exc) -> None:
        self.server.should_exit = True
        self.thread.join(10.0)


def run_demo(database_url: str, minutes: float = 18.0, fault: str = "tyre",
             size_pct: float | None = None, onset_min: float = 11.0, rate_hz: float = 1000.0,
             progress_every_min: float = 2.0, seed: int = 0,
             say: Callable[[str], None] = print) -> dict:
    """The demo (module docstring); returns {"health": ..., "faults": [...], "timings_s": ...}."""
    from app.analysis.worker import AnalysisWorker
    from app.core import migrations
    from app.core.config import Settings
    from app.core.db import Database
    from app.main import create_app

    size_pct = DEFAULT_SIZE_PCT.get(fault, 0.0) if size_pct is None else size_pct
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    migrations.upgrade(database_url)
    admin = secrets.token_urlsafe(32)
    settings = Settings(database_url=database_url, admin_token=admin,
                        rate_limit_per_s=1000.0, rate_limit_burst=1000)
    started = dt.datetime.now(dt.timezone.utc).replace(second=0, microsecond=0) \
        - dt.timedelta(minutes=minutes)
    vehicle_id = f"demo-{started:%Y%m%d-%H%M}-{secrets.token_hex(2)}"
    what = "healthy" if fault == "none" else f"{fault} fault of {size_pct:g} % at front_left from minute {onset_min:g}"
    say(f"simulating {minutes:g} min of driving at {rate_hz:g} Hz ({what}) ...")
    t0 = time.perf_counter()
    stream = demo_drive(minutes, fault, size_pct, onset_min, rate_hz, seed)
    timings["simulate"] = time.perf_counter() - t0
    database = Database.from_url(database_url)
    worker = AnalysisWorker(database)
    upload_s = analyse_s = 0.0
    with LoopbackServer(create_app(settings)) as server, \
            httpx.Client(base_url=server.url, timeout=60.0) as client:
        auth = {"Authorization": f"Bearer {admin}"}
        say(f"service on {server.url}, database {database_url}")
        reg = client.post("/api/v1/vehicles", headers=auth,
                          json={"vehicle_id": vehicle_id, "profile": "vauxhall-zafira-2001",
                                "nodes": DEMO_NODES})
        reg.raise_for_status()
        token = reg.json()["device_token"]
        say(f"registered {vehicle_id}; uploading 10 s batches (gzip) and analysing:")
        per_progress = int(round(progress_every_min * 6))
        batches = list(stream_batches(stream, vehicle_id, started))
        for k, batch in enumerate(batches, start=1):
            t0 = time.perf_counter()
            upload(client, token, batch)
            upload_s += time.perf_counter() - t0
            if k % per_progress == 0 or k == len(batches):
                t0 = time.perf_counter()
                worker.run_until_idle()
                analyse_s += time.perf_counter() - t0
                health = client.get(f"/api/v1/vehicles/{vehicle_id}/health", headers=auth).json()
                say(_progress_line(k * 10.0, health, started))
        health = client.get(f"/api/v1/vehicles/{vehicle_id}/health", headers=auth).json()
        faults = client.get(f"/api/v1/vehicles/{vehicle_id}/faults", headers=auth).json()["items"]
    database.dispose()
    timings.update(upload=upload_s, analyse=analyse_s, total=time.perf_counter() - t_start)
    _report(health, faults, started, onset_min, fault, size_pct, timings, say)
    return {"vehicle_id": vehicle_id, "health": health, "faults": faults, "timings_s": timings}


def _minutes(t: str | None, started: dt.datetime) -> str:
    if t is None:
        return "-"
    return f"{(dt.datetime.fromisoformat(t) - started).total_seconds() / 60:.1f} min"


def _progress_line(data_s: float, health: dict, started: dt.datetime) -> str:
    b = health["baseline"]
    fl = health["corners"].get("front_left", {})
    current = fl.get("current") or {}
    peaks = fl.get("peaks") or {}
    tyre = current.get("tyre_stiffness_ratio")
    hop = peaks.get("wheel_hop", {}).get("frequency_hz") if peaks else None
    return (f"  data {data_s / 60:5.1f} min | analysed through {_minutes(health['analyzed_through'], started):>8}"
            f" | baseline {b['status']} {b['progress_s']:.0f}/{b['required_s']:.0f} s"
            f" | front_left {fl.get('status', '-')}"
            + (f", tyre k_t ratio {tyre['value']:.3f} +- {tyre['std']:.3f}" if tyre else "")
            + (f", wheel hop {hop['value']:.2f} Hz" if hop else "")
            + f" | open faults {health['open_faults']}")


def _report(health, faults, started, onset_min, fault, size_pct, timings, say) -> None:
    say(f"health: analyzed_through {health['analyzed_through']}, baseline "
        f"{health['baseline']['status']}, open faults {health['open_faults']}, corners "
        + ", ".join(f"{p} {c['status']}" for p, c in health["corners"].items()))
    if not faults:
        say("faults: none")
    for f in faults:
        est = f["estimate"]
        size = next((f"{k} {est[k]:+.1f} +- {est.get(k + '_std', 0):.1f}" for k in
                     ("pressure_drop_pct", "damping_change_pct", "stiffness_change_pct") if k in est), "")
        say(f"fault {f['kind']} at {f['position']} ({f['status']}): {size}; evidence from "
            f"{f['evidence_from']} ({_minutes(f['evidence_from'], started)}), detected at "
            f"{f['detected_at']} ({_minutes(f['detected_at'], started)}; onset at "
            f"{onset_min:g} min)")
    if fault != "none":
        say(f"(simulated: {fault} {size_pct:g} % from minute {onset_min:g})")
    say("wall time: " + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()))
