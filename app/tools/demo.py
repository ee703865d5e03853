"""``ridewatch demo``: a simulated car through the real service, end to end.

Migrates the database, starts the service on loopback (uvicorn in a thread), registers a
vehicle with front-left nodes, simulates a drive (:mod:`app.tools.gateway_sim`: a healthy stretch
long enough to learn the baseline, then a fault at the front left, by default the study's
35 % tyre under-inflation), uploads it as a gateway does (10 s contract batches, gzip, device
token, retries) over HTTP, runs the analysis worker after every window of data and prints
progress, then the health and the faults read back over HTTP, and writes a figure of the
baseline against the current transfer functions at the front left with the wheel-hop trend.
"""

from __future__ import annotations

import datetime as dt
import secrets
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path

import httpx
import numpy as np

from app.tools.gateway_sim import (
    DEFAULT_NODES,
    DriveSpec,
    FaultEvent,
    register_vehicle,
    simulate,
    upload_stream,
)
from detectors.vocabulary import BY_KIND, DAMPER, FAULT_PARAMETERS, SPRING, TYRE
from model.sensors import SensorStream

#: Default fault sizes, %: tyre pressure drop (the study's 35 %), damping loss, stiffness loss.
DEFAULT_SIZE_PCT = {TYRE.short: 35.0, DAMPER.short: 30.0, SPRING.short: 25.0}
DEFAULT_FIGURE = "demo_transfer_functions.png"


def demo_spec(minutes: float, fault: str, size_pct: float, onset_min: float, rate_hz: float,
              seed: int = 0) -> DriveSpec:
    """A drive on class B-C roads at 40-80 km/h, the front-left fault from ``onset_min`` on."""
    knots = np.arange(0.0, minutes + 5.0, 5.0)
    speeds = 60.0 + 20.0 * np.sin(np.arange(knots.size) * 1.3)
    return DriveSpec(minutes=minutes, speed_knots=tuple(zip(knots, speeds)),
                     roads=((0.0, "B", 2.0), (minutes / 3, "C", 1.8)),
                     faults=() if fault == "none" else (FaultEvent(fault, size_pct, onset_min),),
                     rate_hz=rate_hz, seed=seed)


def demo_drive(minutes: float, fault: str, size_pct: float, onset_min: float, rate_hz: float,
               seed: int = 0) -> SensorStream:
    """The demo's sensor stream (:func:`demo_spec` through
    :func:`app.tools.gateway_sim.simulate`)."""
    return simulate(demo_spec(minutes, fault, size_pct, onset_min, rate_hz, seed))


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

    def __enter__(self) -> LoopbackServer:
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


def run_demo(database_url: str, minutes: float = 18.0, fault: str = TYRE.short,
             size_pct: float | None = None, onset_min: float = 11.0, rate_hz: float = 1000.0,
             progress_every_min: float = 2.0, seed: int = 0,
             figure: str | Path | None = DEFAULT_FIGURE,
             say: Callable[[str], None] = print) -> dict:
    """The demo (module docstring), its progress and report through ``say``; returns what the
    report shows, as JSON-ready values: {"vehicle_id", "health", "faults" (as the API's),
    "trend" (the front-left wheel hop per window: {"drive_min", "wheel_hop_frequency_hz",
    "wheel_hop_frequency_std_hz"}), "figure" (its path or None), "timings_s"}."""
    from app.analysis.worker import AnalysisWorker
    from app.core import migrations
    from app.core.config import Settings
    from app.core.db import Database
    from app.main import create_app
    from detectors.windows import WINDOW_S

    size_pct = DEFAULT_SIZE_PCT.get(fault, 0.0) if size_pct is None else size_pct
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    migrations.upgrade(database_url)
    admin = secrets.token_urlsafe(32)
    settings = Settings(database_url=database_url, admin_token=admin,
                        rate_limit_per_s=1000.0, rate_limit_burst=1000)
    started = dt.datetime.now(dt.UTC).replace(second=0, microsecond=0) \
        - dt.timedelta(minutes=minutes)
    vehicle_id = f"demo-{started:%Y%m%d-%H%M}-{secrets.token_hex(2)}"
    what = ("healthy" if fault == "none"
            else f"{fault} fault of {size_pct:g} % at front_left from minute {onset_min:g}")
    say(f"simulating {minutes:g} min of driving at {rate_hz:g} Hz ({what}) ...")
    t0 = time.perf_counter()
    stream = demo_drive(minutes, fault, size_pct, onset_min, rate_hz, seed)
    timings["simulate"] = time.perf_counter() - t0
    database = Database.from_url(database_url)
    worker = AnalysisWorker(database)
    batch_s = 10.0
    per_window = max(1, int(round(WINDOW_S / batch_s)))
    per_progress = int(round(progress_every_min * 60 / batch_s))
    trend: list[tuple[float, float, float]] = []  # (drive min, wheel-hop Hz, std)
    clock = {"upload": 0.0, "analyse": 0.0, "mark": time.perf_counter()}
    with LoopbackServer(create_app(settings)) as server, \
            httpx.Client(base_url=server.url, timeout=60.0) as client:
        auth = {"Authorization": f"Bearer {admin}"}
        say(f"service on {server.url}, database {database_url}")
        token = register_vehicle(client, admin, vehicle_id, DEFAULT_NODES)
        say(f"registered {vehicle_id}; uploading {batch_s:g} s batches (gzip) and analysing:")
        n_batches = int(np.ceil(minutes * 60 / batch_s - 1e-9))

        def analyse(k: int, _batch: dict) -> None:
            now = time.perf_counter()
            clock["upload"] += now - clock["mark"]
            if k % per_window == 0 or k == n_batches:
                worker.run_until_idle()
                health = client.get(f"/api/v1/vehicles/{vehicle_id}/health", headers=auth).json()
                fl = health["corners"].get("front_left", {})
                window, peaks = fl.get("current_window"), fl.get("peaks")
                if window and peaks:
                    window_min = _drive_min(window["ended_at"], started)
                    if not trend or trend[-1][0] != window_min:
                        hop = peaks["wheel_hop"]["frequency_hz"]
                        trend.append((window_min, hop["value"], hop["std"]))
                if k % per_progress == 0 or k == n_batches:
                    say(_progress_line(k * batch_s, health, started))
            clock["mark"] = time.perf_counter()
            clock["analyse"] += clock["mark"] - now

        upload_stream(client, token, stream, vehicle_id, started, batch_s=batch_s,
                      gateway_id="gw-demo", every=analyse)
        health = client.get(f"/api/v1/vehicles/{vehicle_id}/health", headers=auth).json()
        faults = client.get(f"/api/v1/vehicles/{vehicle_id}/faults", headers=auth).json()["items"]
    database.dispose()
    timings.update(upload=clock["upload"], analyse=clock["analyse"])
    path = None
    if figure is not None and "front_left" in health["corners"]:
        t0 = time.perf_counter()
        path = transfer_function_figure(health, trend, onset_min if fault != "none" else None,
                                        figure, f"{vehicle_id}: {what}")
        timings["figure"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_start
    _report(health, faults, started, onset_min, fault, size_pct, timings, say)
    if path is not None:
        say(f"figure: {path}")
    return {"vehicle_id": vehicle_id, "health": health, "faults": faults,
            "trend": [{"drive_min": t, "wheel_hop_frequency_hz": hop,
                       "wheel_hop_frequency_std_hz": sd} for t, hop, sd in trend],
            "figure": str(path) if path else None, "timings_s": timings}


def _drive_min(t: str, started: dt.datetime) -> float:
    return (dt.datetime.fromisoformat(t) - started).total_seconds() / 60.0


def transfer_function_figure(health: dict, trend, onset_min: float | None, path: str | Path,
                             title: str, position: str = "front_left") -> Path | None:
    """PNG: |tyre deflection / road| and |body acceleration / road| at ``position`` (road under
    that wheel, model.frf) for the baseline's and the current window's identified k_t, c, k
    ratios (sprung mass at the profile's, so that only the corner's parameters differ), and the
    identified wheel-hop frequency per window over the drive (+-1 std) against the baseline's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from app.dashboard.transfer import corner_parameters
    from model.frf import corner_response
    from model.parameters import load_profile

    corner = health["corners"][position]
    if not corner.get("baseline") or not corner.get("current"):
        return None
    sets = {"baseline": {p.name: corner["baseline"][p.ratio_column] for p in FAULT_PARAMETERS},
            "current": {p.name: corner["current"][p.ratio_column]["value"]
                        for p in FAULT_PARAMETERS}}
    params = load_profile()
    f = np.linspace(0.3, 20.0, 800)
    fr = corner_response([corner_parameters(params, position, r) for r in sets.values()],
                         position, f, ("tyre_deflection", "body_acceleration"))
    fig, axes = plt.subplots(3, 1, figsize=(8, 10))
    for s, (label, ratios) in enumerate(sets.items()):
        legend = f"{label}: " + ", ".join(f"{p.symbol} x{ratios[p.name]:.3f}"
                                          for p in FAULT_PARAMETERS)
        style = "-" if label == "current" else "--"
        axes[0].plot(f, np.abs(fr.H[s, :, 0, 0]), style, label=legend)
        axes[1].plot(f, np.abs(fr.H[s, :, 1, 0]), style, label=legend)
    axes[0].set_ylabel("|tyre deflection / road| (m/m)")
    axes[1].set_ylabel("|body acceleration / road| (m/s^2 per m)")
    for ax in axes[:2]:
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("frequency (Hz)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_title(title, fontsize=9)
    if trend:
        t, hop, sd = np.array(trend).T
        axes[2].errorbar(t, hop, yerr=sd, fmt="o", ms=3, label="identified per window (+-1 std)")
    axes[2].axhline(corner["baseline"]["wheel_hop_frequency_hz"], color="k", ls="--",
                    label="baseline")
    if onset_min is not None:
        axes[2].axvline(onset_min, color="r", ls=":", label="fault onset")
    axes[2].set_xlabel("drive time (min)")
    axes[2].set_ylabel(f"wheel-hop frequency, {position} (Hz)")
    axes[2].grid(alpha=0.3)
    axes[2].legend(fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path.resolve()


def _minutes(t: str | None, started: dt.datetime) -> str:
    if t is None:
        return "-"
    return f"{(dt.datetime.fromisoformat(t) - started).total_seconds() / 60:.1f} min"


def _progress_line(data_s: float, health: dict, started: dt.datetime) -> str:
    b = health["baseline"]
    fl = health["corners"].get("front_left", {})
    current = fl.get("current") or {}
    peaks = fl.get("peaks") or {}
    tyre = current.get(TYRE.ratio_column)
    hop = peaks.get("wheel_hop", {}).get("frequency_hz") if peaks else None
    analysed_through = _minutes(health["analyzed_through"], started)
    return (f"  data {data_s / 60:5.1f} min | analysed through {analysed_through:>8}"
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
        est, p = f["estimate"], BY_KIND[f["kind"]]
        size = (f"{p.quantity} {est[p.quantity]:+.1f} +- {est.get(p.quantity_std, 0):.1f}"
                if p.quantity in est else "")
        say(f"fault {f['kind']} at {f['position']} ({f['status']}): {size}; evidence from "
            f"{f['evidence_from']} ({_minutes(f['evidence_from'], started)}), detected at "
            f"{f['detected_at']} ({_minutes(f['detected_at'], started)}; onset at "
            f"{onset_min:g} min)")
    if fault != "none":
        say(f"(simulated: {fault} {size_pct:g} % from minute {onset_min:g})")
    say("wall time: " + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()))
