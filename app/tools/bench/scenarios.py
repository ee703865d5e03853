"""`ridewatch bench scenarios`: a simulated fleet through the running service, over HTTP.

The service runs on loopback (uvicorn, a fresh SQLite database) with a `ridewatch worker`
process beside it (the second core); vehicles are registered and driven by the gateway
simulator (:mod:`app.tools.gateway_sim`: contract batches, gzip, retries), two at a time. Each drive
is random: ISO 8608 classes A-D changing every 4-10 min, waviness 1.8-2.4, speed knots every
1.5-4 min between 20 and 120 km/h with stops (0 km/h for 20-40 s), payload 0-300 kg changing,
sensor noise x0.5-2, nodes at 1 kHz or 500 Hz (alternately).

* **Faults** (front left): tyre 10, 20, 35 % pressure drop, damper -30 %, spring -25 %, each
  on ``--vehicles`` vehicles, the onset at a random time 10.5-13 min into the drive (after the
  10-minute baseline, anywhere inside a window), then ``FAULT_DRIVE_MIN`` more minutes.
  Detected: a fault of the right kind at that corner with ``detected_at`` after the onset.
  Driving time to detection: data time from onset to ``detected_at`` with speed above 5 km/h.
  Size error: the estimate at the end of the drive minus the truth.
* **Healthy**: ``--hours`` vehicle-hours in one-hour drives; false alarms per vehicle-hour
  after the baseline (and faults raised before the onset on the faulty vehicles count too).

Figures, not assertions. The full-size run of issue 5 (20 runs per fault, 20 healthy
vehicle-hours) is ``--vehicles 20 --hours 20``, about five times the default's wall time.
"""

from __future__ import annotations

import datetime as dt
import json
import os
import secrets
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import httpx
import numpy as np

from detectors.vocabulary import BY_SHORT, DAMPER, SPRING, TYRE

#: (short name, size %) -> the driving minutes its detection is targeted at.
TARGET_MIN = {(TYRE.short, 10.0): 10.0, (TYRE.short, 20.0): 3.0, (TYRE.short, 35.0): 1.0,
              (DAMPER.short, 30.0): 5.0, (SPRING.short, 25.0): 10.0}
FAULTS = tuple(TARGET_MIN)
FAULT_DRIVE_MIN = 12.0
#: Case n's drive starts n days before yesterday 06:00 UTC (each case is a vehicle of its own).
T0 = (dt.datetime.now(dt.UTC) - dt.timedelta(days=1)).replace(hour=6, minute=0, second=0,
                                                                        microsecond=0)


@dataclass(frozen=True)
class Case:
    vehicle_id: str
    spec: object  #: app.tools.gateway_sim.DriveSpec
    fault: tuple[str, float] | None
    onset_min: float | None
    started_at: dt.datetime


def random_spec(minutes: float, rng: np.random.Generator, rate_hz: float, seed: int, faults=()):
    """A random drive (module docstring)."""
    from app.tools.gateway_sim import DriveSpec

    knots, t = [(0.0, float(rng.uniform(30, 90)))], 0.0
    while t < minutes:
        t += float(rng.uniform(1.5, 4.0))
        if rng.random() < 0.25:  # a stop
            stop = float(rng.uniform(20, 40)) / 60
            knots += [(t, knots[-1][1]), (t + 0.25, 0.0), (t + 0.25 + stop, 0.0)]
            t += 0.5 + stop
        knots.append((t, float(rng.uniform(20, 120))))
    roads, t = [], 0.0
    while t < minutes:
        roads.append((t, "ABCD"[rng.integers(4)], float(rng.uniform(1.8, 2.4))))
        t += float(rng.uniform(4, 10))
    payloads, t = [], float(rng.uniform(3, 15))
    while t < minutes:
        payloads.append((t, float(rng.uniform(0, 300))))
        t += float(rng.uniform(10, 30))
    return DriveSpec(minutes=minutes, speed_knots=tuple(knots), roads=tuple(roads),
                     payloads=tuple(payloads), faults=tuple(faults), rate_hz=rate_hz, seed=seed,
                     noise_scale=float(np.exp(rng.uniform(np.log(0.5), np.log(2.0)))))


def cases(vehicles: int, hours: float, seed: int) -> list[Case]:
    from app.tools.gateway_sim import FaultEvent

    rng = np.random.default_rng(seed)
    out = []
    for kind, size in FAULTS:
        for k in range(vehicles):
            onset = float(rng.uniform(10.5, 13.0))
            n = len(out)
            spec = random_spec(onset + FAULT_DRIVE_MIN, rng, (1000.0, 500.0)[n % 2], seed + n,
                               [FaultEvent(kind, size, onset)])
            out.append(Case(f"bench-{kind}{size:g}-{k:02d}", spec, (kind, size), onset,
                            T0 - dt.timedelta(days=n)))
    for k in range(int(np.ceil(hours))):
        n = len(out)
        minutes = 60.0 * min(1.0, hours - k)
        out.append(Case(f"bench-healthy-{k:02d}", random_spec(minutes, rng, (1000.0, 500.0)[n % 2],
                                                              seed + n), None, None,
                        T0 - dt.timedelta(days=n)))
    return out


def _drive(client: httpx.Client, admin: str, case: Case) -> None:
    from app.tools.gateway_sim import register_vehicle, simulate, upload_stream

    token = register_vehicle(client, admin, case.vehicle_id)
    upload_stream(client, token, simulate(case.spec), case.vehicle_id, case.started_at,
                  gateway_id=f"gw-{case.vehicle_id}")


def _moving_min(spec, t0_min: float, t1_min: float) -> float:
    """Driving minutes (speed above 5 km/h) between two drive times."""
    t = np.arange(t0_min, t1_min, 1 / 600)
    knots = np.array(spec.speed_knots)
    return float(np.sum(np.interp(t, knots[:, 0], knots[:, 1]) > 5.0) / 600)


def _wait_analysed(client, auth, cases_: list[Case], deadline_s: float) -> None:
    from detectors.windows import WINDOW_S

    t_end = time.monotonic() + deadline_s
    for case in cases_:
        want = case.started_at + dt.timedelta(minutes=case.spec.minutes, seconds=-WINDOW_S)
        while time.monotonic() < t_end:
            h = client.get(f"/api/v1/vehicles/{case.vehicle_id}/health", headers=auth).json()
            if h["analyzed_through"] and dt.datetime.fromisoformat(h["analyzed_through"]) >= want:
                break
            time.sleep(0.5)


def evaluate(case: Case, faults: list[dict]) -> dict:
    """One vehicle's outcome: detection, driving minutes to it, size error, false alarms."""
    def at(fault: dict) -> float:
        """Minutes from the drive's start to the fault's detection."""
        detected_at = dt.datetime.fromisoformat(fault["detected_at"])
        return (detected_at - case.started_at).total_seconds() / 60

    ready = 10.0
    if case.fault is None:
        return {"false_alarms": len(faults), "monitored_h": (case.spec.minutes - ready) / 60}
    kind, size = case.fault
    before = [f for f in faults if at(f) <= case.onset_min]
    parameter = BY_SHORT[kind]
    hits = [f for f in faults if at(f) > case.onset_min and f["kind"] == parameter.kind
            and f["position"] == "front_left"]
    elsewhere = [f for f in faults if f not in before and f not in hits]
    out = {"false_alarms": len(before) + len(elsewhere),
           "monitored_h": (case.onset_min - ready) / 60, "detected": bool(hits)}
    if hits:
        first = min(hits, key=at)
        out["minutes_to_detect"] = _moving_min(case.spec, case.onset_min, at(first))
        out["size_error_pct"] = (first["estimate"][parameter.quantity]
                                 - parameter.loss_sign * size)
    return out


def table(results: list[tuple[Case, dict]]) -> dict:
    rows = {}
    for kind, size in FAULTS:
        rs = [r for c, r in results if c.fault == (kind, size)]
        times = [r["minutes_to_detect"] for r in rs if r.get("detected")]
        errors = [r["size_error_pct"] for r in rs if r.get("detected")]
        within = sum(t <= TARGET_MIN[kind, size] for t in times)
        rows[f"{kind} {size:g} %"] = {
            "runs": len(rs), "detected": len(times), "within_target": within,
            "target_min": TARGET_MIN[kind, size],
            "median_min": float(np.median(times)) if times else None,
            "worst_min": float(np.max(times)) if times else None,
            "size_error_median_pct": float(np.median(errors)) if errors else None,
            "size_error_worst_pct": (float(errors[int(np.argmax(np.abs(errors)))])
                                     if errors else None)}
    hours = sum(r["monitored_h"] for _, r in results)
    alarms = sum(r["false_alarms"] for _, r in results)
    healthy_h = sum(r["monitored_h"] for c, r in results if c.fault is None)
    return {"faults": rows, "false_alarms": alarms, "monitored_vehicle_hours": hours,
            "healthy_vehicle_hours": healthy_h,
            "false_alarms_per_vehicle_hour": alarms / hours if hours else None}


def run(json_output: bool = False, vehicles: int = 3, hours: float | None = None,
        seed: int | None = None, statistical: bool = False, runs: int = 20,
        simulators: str = "second,project") -> dict:
    """Over HTTP (module docstring), or ``statistical``: app.tools.bench.statistics, in process, on
    both simulators (``runs`` per case, ``hours`` healthy vehicle-hours on each, seeds from
    ``seed``: 10 000 by default, clear of the development's)."""
    if statistical:
        from app.tools.bench import statistics
        return statistics.run(json_output, runs=runs,
                              hours=statistics.HEALTHY_HOURS if hours is None else hours,
                              seed=10_000 if seed is None else seed, simulators=simulators)
    hours = 4.0 if hours is None else hours
    seed = 1 if seed is None else seed
    from app.core import migrations
    from app.core.config import Settings
    from app.main import create_app
    from app.tools.demo import LoopbackServer

    all_cases = cases(vehicles, hours, seed)
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        url = f"sqlite:///{Path(tmp) / 'bench.db'}"
        migrations.upgrade(url)
        admin = secrets.token_urlsafe(32)
        settings = Settings(database_url=url, admin_token=admin, rate_limit_per_s=1e4,
                            rate_limit_burst=10_000, max_data_age_days=len(all_cases) + 2)
        worker = subprocess.Popen([str(Path(sys.executable).with_name("ridewatch")), "worker",
                                   "--log-level", "warning"],
                                  env={**os.environ, "RIDEWATCH_DATABASE_URL": url,
                                       "RIDEWATCH_WORKER_POLL_INTERVAL_S": "0.2"})
        try:
            with LoopbackServer(create_app(settings)) as server, \
                    httpx.Client(base_url=server.url, timeout=120.0) as client:
                auth = {"Authorization": f"Bearer {admin}"}
                with ThreadPoolExecutor(2) as pool:
                    list(pool.map(lambda c: _drive(client, admin, c), all_cases))
                uploaded_s = time.perf_counter() - t_start
                _wait_analysed(client, auth, all_cases, 1800.0)
                results = []
                for case in all_cases:
                    items = client.get(f"/api/v1/vehicles/{case.vehicle_id}/faults", headers=auth,
                                       params={"limit": 100}).json()["items"]
                    results.append((case, evaluate(case, items)))
        finally:
            worker.terminate()
            worker.wait(30)
    figures = table(results)
    figures.update(vehicles=len(all_cases),
                   driven_vehicle_hours=sum(c.spec.minutes for c in all_cases) / 60,
                   wall_s=time.perf_counter() - t_start, upload_wall_s=uploaded_s)
    if json_output:
        print(json.dumps(figures, indent=2))
    else:
        print(f"{figures['vehicles']} vehicles, {figures['driven_vehicle_hours']:.1f} "
              f"vehicle-hours driven over HTTP in {figures['wall_s']:.0f} s wall")
        print(f"{'fault':<12} {'runs':>4} {'found':>5} {'in target':>10} {'median min':>10} "
              f"{'worst min':>9} {'size err median/worst (pts)':>28}")
        for name, r in figures["faults"].items():
            fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
            print(f"{name:<12} {r['runs']:>4} {r['detected']:>5} {r['within_target']:>4}/"
                  f"{r['runs']} <={r['target_min']:g} {fmt(r['median_min']):>8} "
                  f"{fmt(r['worst_min']):>9} {fmt(r['size_error_median_pct']):>14} / "
                  f"{fmt(r['size_error_worst_pct'])}")
        print(f"false alarms: {figures['false_alarms']} in "
              f"{figures['monitored_vehicle_hours']:.1f} monitored vehicle-hours "
              f"({figures['healthy_vehicle_hours']:.1f} on healthy vehicles)")
    return figures
