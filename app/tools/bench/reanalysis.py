"""``ridewatch bench reanalysis``: re-analysis throughput on 1 and 2 worker processes.

Four vehicles x 1 hour of a simulated drive (one instrumented corner: accelerometer and
tyre-pressure nodes at 1 kHz, speed at 10 Hz; :func:`app.tools.demo.demo_drive`), stored as
10-s batches straight through the ingest service (prepare + store_group, no HTTP) in a SQLite
file. Then the same job parameters are run as two jobs, on a process pool of 1 and of 2
workers (:func:`app.jobs.service.run_job`). Figures:

* ``cpu_s_per_vehicle_hour``: CPU seconds of the tasks (reading the chunks, splicing, the
  detectors, writing the results) per vehicle-hour of data, from the 1-worker run; its inverse
  ``vehicle_hours_per_cpu_s``; ``cpu_s_per_window`` against the window's ``WINDOW_S`` of data
  (``cpu_vs_real_time``). Target: an hour of driving in under 5 CPU s.
* ``speedup_2_workers``: wall time of the 1-worker job over the 2-worker job (the baseline
  measured in the same run). Target >= 1.7 on 2 cores.

Each pool size runs ``REPEATS`` times, interleaved (1, 2, 1, 2), and the fastest of each is
taken: other work on the machine only ever slows a run down. The load average before and after
and the cores each run obtained (task CPU seconds per wall second) are printed with the figures:
on a shared machine the speed-up is bounded by the cores the 2-worker run could get.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import tempfile
import time
import uuid
from pathlib import Path

import numpy as np

from app.core.db import Database
from detectors.windows import WINDOW_S
from model.sensors import SensorStream

VEHICLES = 4
REPEATS = 2
HOURS = 1.0
RATE_HZ = 1000.0
T0 = dt.datetime(2026, 12, 1, 8, 0, tzinfo=dt.UTC)
#: Front-left accelerometer and tyre-pressure nodes and the speed node (the contract's example).
NODES = (
    {"node_id": "vib-fl", "sensor": "accelerometer", "position": "front_left",
     "sensitivity": 3.770},
    {"node_id": "dtps-fl", "sensor": "tyre_pressure", "position": "front_left",
     "sensitivity": 11.43},
    {"node_id": "can", "sensor": "speed"},
)
BATCH_S = 10.0
#: Batches stored per transaction while seeding.
_GROUP = 30
_BATCHES = uuid.UUID("5b0f3c52-8f0e-4a4e-9d7a-0e6f1b2c3d4e")


def register_vehicle(database: Database, vehicle_id: str, nodes=NODES) -> None:
    """Register a vehicle (default profile) with ``nodes``."""
    from app.vehicles.schemas import VehicleIn
    from app.vehicles.service import register

    with database.write() as session:
        register(session, VehicleIn(vehicle_id=vehicle_id, nodes=list(nodes)))


def store_stream(database: Database, vehicle_id: str, stream: SensorStream,
                 started_at: dt.datetime, first_sequence: int = 1, nodes=NODES) -> int:
    """Store a simulated stream as the vehicle's ``BATCH_S`` batches through the ingest service
    (validated, converted and stored as an upload is, analysis work queued; no HTTP). Returns
    the number of batches."""
    from app.ingest import repository
    from app.ingest.schemas import BatchIn
    from app.ingest.service import ANY_DATA_TIME, prepare, store_group

    node_of = {(n["sensor"], n.get("position")): n["node_id"] for n in nodes}
    n_batches = int(np.ceil(max(c.duration_s for c in stream.channels) / BATCH_S - 1e-9))
    for first in range(0, n_batches, _GROUP):
        group = []
        for b in range(first, min(first + _GROUP, n_batches)):
            t = started_at + dt.timedelta(seconds=b * BATCH_S)
            group.append(BatchIn.model_validate({
                "batch_id": uuid.uuid5(_BATCHES, f"{vehicle_id}/{first_sequence + b}"),
                "vehicle_id": vehicle_id, "gateway_id": "gw-bench",
                "sequence": first_sequence + b,
                "started_at": t.isoformat().replace("+00:00", "Z"),
                "channels": [{
                    "node_id": node_of[c.sensor, c.position], "sensor": c.sensor,
                    "position": c.position, "sample_rate_hz": c.sample_rate_hz, "unit": c.unit,
                    "samples": c.samples[round(b * BATCH_S * c.sample_rate_hz):
                                         round((b + 1) * BATCH_S * c.sample_rate_hz)].tolist()}
                    for c in stream.channels]}))
        with database.write() as session:
            known = repository.nodes_by_id(session, vehicle_id)
            store_group(session, [prepare(batch, known, ANY_DATA_TIME) for batch in group])
    return n_batches


def run(json_output: bool = False) -> dict:
    from app.core import migrations
    from app.jobs import service
    from app.jobs.schemas import ReanalysisIn
    from app.tools.demo import demo_drive

    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.db'}"
        migrations.upgrade(url)
        database = Database.from_url(url)
        c0 = time.process_time()
        stream = demo_drive(HOURS * 60.0, "none", 0.0, 0.0, rate_hz=RATE_HZ, seed=1)
        simulate_cpu_s = time.process_time() - c0
        for i in range(VEHICLES):
            register_vehicle(database, f"bench-{i:03d}")
            store_stream(database, f"bench-{i:03d}", stream, T0)
        load_before = os.getloadavg()[0]
        runs: dict[int, list] = {1: [], 2: []}
        for _ in range(REPEATS):
            for workers in (1, 2):
                with database.write() as session:
                    job_id = service.create_job(session, ReanalysisIn()).job_id
                w0 = time.perf_counter()
                out = service.run_job(url, job_id, workers=workers)
                runs[workers].append((time.perf_counter() - w0, out.summary))
        load_after = os.getloadavg()[0]
        database.dispose()
    (wall_1, one), (wall_2, two) = (min(runs[w], key=lambda r: r[0]) for w in (1, 2))
    vehicle_hours = VEHICLES * HOURS
    cpu_per_hour = one.cpu_s / vehicle_hours
    figures = {
        "vehicles": VEHICLES, "hours_per_vehicle": HOURS, "rate_hz": RATE_HZ,
        "windows": one.windows,
        "cpu_s_per_vehicle_hour": cpu_per_hour,
        "vehicle_hours_per_cpu_s": 1.0 / cpu_per_hour,
        "cpu_s_per_window": one.cpu_s / one.windows,
        "cpu_vs_real_time": cpu_per_hour / 3600.0,
        "wall_s_1_worker": wall_1, "wall_s_2_workers": wall_2,
        "cpu_s_2_workers": two.cpu_s,
        "speedup_2_workers": wall_1 / wall_2,
        "cores_obtained_1_worker": one.cpu_s / wall_1,
        "cores_obtained_2_workers": two.cpu_s / wall_2,
        "simulate_cpu_s_per_vehicle_hour": simulate_cpu_s / HOURS,
        "load_average_before": load_before, "load_average_after": load_after,
    }
    if json_output:
        print(json.dumps(figures, indent=2))
    else:
        print(f"{VEHICLES} vehicles x {HOURS:g} h at {RATE_HZ:g} Hz ({one.windows} windows): "
              f"{cpu_per_hour:.2f} CPU s per vehicle-hour "
              f"({figures['vehicle_hours_per_cpu_s']:.2f} vehicle-hours per CPU s; "
              f"{1e3 * figures['cpu_s_per_window']:.0f} ms per {WINDOW_S:g}-s window = "
              f"{figures['cpu_vs_real_time']:.5f} x real time; target < 5 s per hour)")
        print(f"wall (best of {REPEATS}): 1 worker {wall_1:.1f} s, 2 workers {wall_2:.1f} s: "
              f"speed-up {figures['speedup_2_workers']:.2f}x (target >= 1.7x); cores obtained "
              f"{figures['cores_obtained_1_worker']:.2f} and "
              f"{figures['cores_obtained_2_workers']:.2f}; load average {load_before:.1f} "
              f"before, {load_after:.1f} after, on {os.cpu_count()} CPUs")
    return figures
