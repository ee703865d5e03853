"""`ridewatch bench scenarios --statistical`: detection rates with confidence intervals.

The worker's own analysis (:func:`detectors.pipeline.analyse_stream`, the code path of the
service's worker) runs in process on drives of two simulators written independently:

* ``second``: ``tests/support/second_sim.py`` (source checkout), written without the project's
  model: its own equations of motion integrated by RK4 at 2 kHz, roads synthesised on a distance
  grid. Every vehicle is drawn at random (:func:`second_sim.random_vehicle`): class B-C roads,
  waviness 1.8-2.5, left/right coherence 0-0.9 of any corner frequency, envelopment 0.1-0.3 m
  of three kernel shapes, 0-4 potholes and 0-2 joints per km, payload 0-400 kg changing at
  stops, an unknown DTPS gain (0.7-1.4) and sensor noise 0.5-3x the specification;
* ``project``: ``model.sensors`` through :mod:`app.tools.gateway_sim`'s random drives (the drives of
  ``ridewatch bench scenarios``).

Cases: each fault of :data:`CASES` on ``runs`` vehicles, its onset at a random point within the
30 s after the vehicle's 11th minute of driving (the baseline needs 10), then
``AFTER_ONSET_DRIVING_MIN`` more minutes of driving; and healthy vehicles for ``hours``
vehicle-hours on each simulator (:data:`HEALTHY_HOURS` = 128 by default, over 100 of them
monitored): mixed, urban, rural and motorway drives, parameters up to 30 % off the profile at
every corner. Times to detection count every second above 5 km/h from
the onset, including seconds the detector chose not to use.

Per case: detected within the target, with its Wilson 95 % interval; median and 95th
percentile driving minutes to detection; median and worst size error at the end of the drive
(percentage points). False alarms: any fault other than the one injected after the baseline
was ready, per vehicle-hour monitored, with its exact (Garwood) 95 % upper bound. Seeds from
``--seed`` (default 10 000) on: the method was developed on seeds below 1 000.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.stats

from detectors.vocabulary import DAMPER, SPRING, TYRE, FaultParameter

#: Driving minutes simulated after the onset (the longest target is 10).
AFTER_ONSET_DRIVING_MIN = 12.0
#: Driving seconds before the onset: the 10-minute baseline and one more minute.
ONSET_AFTER_DRIVING_S = 660.0
HEALTHY_DRIVE_MIN = 60.0
#: Healthy vehicle-hours driven on each simulator by default: a drive is monitored from its
#: baseline on (its first 10 minutes of driving and the stops among them), 81 % of an hour-long
#: drive on the development seeds, so that 128 hours give over 100 monitored (issue 12's floor).
HEALTHY_HOURS = 128.0
#: Vehicles simulated together by the second simulator (its step is vectorised over them).
SECOND_BATCH = 16


@dataclass(frozen=True)
class FaultCase:
    """A fault injected at the front left: its parameter, size (% lost), target (driving
    min)."""

    name: str
    parameter: FaultParameter
    size_pct: float
    target_min: float
    mix: str = "mixed"
    highpass_hz: float = 0.0  #: piezo sensors behind charge amplifiers, on both channels
    offset_pct: float = 0.0  #: parameters off the profile at every corner, up to this


CASES = (
    FaultCase("tyre -35 %", TYRE, 35.0, 1.0),
    FaultCase("tyre -20 %", TYRE, 20.0, 3.0),
    FaultCase("tyre -10 %", TYRE, 10.0, 10.0),
    FaultCase("damper -30 %", DAMPER, 30.0, 5.0),
    FaultCase("spring -25 %", SPRING, 25.0, 10.0),
    FaultCase("urban, tyre -35 %", TYRE, 35.0, 3.0, mix="urban"),
    FaultCase("AC-coupled 0.3-0.5 Hz, tyre -20 %", TYRE, 20.0, 3.0, highpass_hz=0.4),
    FaultCase("car 30 % off profile, tyre -20 %", TYRE, 20.0, 3.0, offset_pct=30.0),
)
#: Each fault parameter's kind in the second simulator, which is written from the spec alone
#: and so names the faults its own way (tests/support/second_sim.FAULT_KINDS).
SECOND_SIM_KIND = {TYRE: "tyre_pressure", DAMPER: "damper", SPRING: "spring"}
HEALTHY_MIXES = ("mixed", "urban", "rural", "motorway")


def second_sim_modules():
    """tests/support's simulator and adapter (a source checkout's, beside app/)."""
    root = Path(__file__).resolve().parents[len(__name__.split(".")) - 1]
    if not (root / "tests" / "support" / "second_sim.py").exists():
        raise ValueError("the second simulator lives in the source checkout's tests/support")
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    from tests.support import second_sim, second_sim_stream
    return second_sim, second_sim_stream


@dataclass(frozen=True)
class Outcome:
    """One vehicle: the case (None: healthy), driving minutes to detection (None: missed), the
    size error at the end (points), false alarms and the vehicle-hours monitored."""

    simulator: str
    case: str | None
    minutes_to_detect: float | None
    size_error_pct: float | None
    false_alarms: int
    monitored_h: float
    #: The monitored windows' tail of the tyre's z (:func:`tyre_z_tails`).
    tails: Mapping[str, int] = dataclasses.field(default_factory=dict)


#: The corner both simulators instrument and every fault case is at.
POSITION = "front_left"
#: How far below the baseline a healthy window's tyre z is counted in its tail (stds).
TAIL_Z = (4.0, 5.0)


def tyre_z_tails(analysis, until_s: float) -> dict[str, int]:
    """Over the usable windows from the baseline's readiness to ``until_s`` (a healthy car's
    end, a faulty one's onset): how many, and how many of them lie more than each of
    :data:`TAIL_Z` stds below the baseline in the tyre's single-fault estimate (the tests'),
    on its stated std alone (``stated``) and widened by the window's misfit variance
    (``widened``, what the tests take). A Gaussian z puts 3.2e-5 and 2.9e-7 of them there."""
    from detectors.decision import single_fault_estimate
    from detectors.vocabulary import TYRE
    baseline = analysis.state.baseline
    level = baseline.single_fault_levels[POSITION][TYRE.name]
    z_stated, z_widened = [], []
    for res in analysis.results:
        r = res.get(POSITION)
        if r is None or not r.usable or r.start_s < baseline.ready_s or r.end_s > until_s:
            continue
        for z, result in ((z_stated, dataclasses.replace(r, segment_covariance=None)),
                          (z_widened, r)):
            q, s = single_fault_estimate(result, TYRE.name, baseline, POSITION)
            z.append((q - level.log_ratio) / s)
    tails = {"windows": len(z_stated)}
    for name, z in (("stated", np.array(z_stated)), ("widened", np.array(z_widened))):
        tails.update({f"{name}_below_{limit:g}": int(np.sum(z < -limit)) for limit in TAIL_Z})
    return tails


def _outcome(simulator: str, case: FaultCase | None, analysis, t_s: np.ndarray,
             driving_s: np.ndarray, onset_s: float | None) -> Outcome:
    """Score one analysed drive (module docstring); t_s, driving_s: the truth's time and
    cumulative driving seconds."""
    steps = [(w.end_s, f) for w, s in zip(analysis.windows, analysis.steps) for f in s.opened]
    ready = analysis.state.baseline.ready_s
    end = analysis.windows[-1].end_s
    if ready is None:
        return Outcome(simulator, case and case.name, None, None, 0, 0.0)
    parameter = case.parameter if case else None
    hits = [(t, f) for t, f in steps if case and f.kind == parameter.kind
            and f.position == POSITION and t > onset_s]
    false = [f for t, f in steps if not any(f is g for _, g in hits)]
    monitored_until = onset_s if case else end
    monitored_h = max(0.0, monitored_until - ready) / 3600.0
    tails = tyre_z_tails(analysis, monitored_until)
    if not hits:
        return Outcome(simulator, case and case.name, None, None, len(false), monitored_h, tails)
    t_hit, first = hits[0]
    drive = lambda t: float(np.interp(t, t_s, driving_s))  # noqa: E731
    minutes = (drive(t_hit) - drive(onset_s)) / 60.0
    latest = next((f for f in analysis.state.open_faults if f.key == first.key), first)
    error = latest.estimate[parameter.quantity] - parameter.loss_sign * case.size_pct
    return Outcome(simulator, case.name, minutes, float(error), len(false), monitored_h, tails)


def _analyse(stream):
    from detectors.pipeline import analyse_stream
    from model.parameters import load_profile
    return analyse_stream(stream, load_profile(), ride=False)


def _second_batch(jobs: list[tuple[FaultCase | None, int, str]]) -> list[Outcome]:
    """Simulate a batch of second-simulator vehicles together, then analyse each."""
    ss, _ = second_sim_modules()
    from model.parameters import load_profile
    from tests.support.second_sim_drives import analysed_drives
    made = {}
    for k, (case, seed, mix) in enumerate(jobs):
        sensors = None
        if case and case.highpass_hz:
            gain_factor = float(np.random.default_rng(seed).uniform(0.7, 1.4))
            noise_factor = float(np.random.default_rng(seed + 1).uniform(0.5, 3.0))
            sensors = ss.SensorConfig(highpass_hz=case.highpass_hz,
                                      dtps_gain_factor=gain_factor, noise_factor=noise_factor)
        offset = case.offset_pct if case else float(np.random.default_rng(seed).uniform(0, 30))
        v = ss.random_vehicle(seed, case.mix if case else mix, 3 * 3600.0, offset_pct=offset,
                              sensors=sensors)
        grid = np.arange(0.0, 3 * 3600.0, 1.0)
        driving = v.speed.driving_s_at(grid)
        if case:
            onset = float(np.interp(ONSET_AFTER_DRIVING_S, driving, grid)) + float(
                np.random.default_rng(seed + 2).uniform(0.0, 30.0))
            v = dataclasses.replace(v, fault=ss.Fault(SECOND_SIM_KIND[case.parameter], POSITION,
                                                     case.size_pct, onset))
            end = float(np.interp(np.interp(onset, grid, driving) + 60 * AFTER_ONSET_DRIVING_MIN,
                                  driving, grid))
        else:
            onset, end = None, 60.0 * HEALTHY_DRIVE_MIN
        made[k] = (v, onset, 30.0 * np.ceil(end / 30.0))
    drives = analysed_drives(made, load_profile(), end_factor=math.inf)  # one batch
    return [_outcome("second", case, analysis, *truth, onset)
            for (case, _, _), (analysis, onset, truth) in zip(jobs, drives.values(), strict=True)]


def project_drive(case: FaultCase | None, seed: int, params):
    """(stream, time grid s, driving s on it, onset s or None) of one drive of the project's
    simulator (app.tools.gateway_sim's random drives) by the car of ``params``, with the case's
    fault at the front left."""
    from app.tools.bench.scenarios import random_spec
    from app.tools.gateway_sim import FaultEvent, simulate
    rng = np.random.default_rng(seed)
    spec = random_spec(HEALTHY_DRIVE_MIN if case is None else 40.0, rng,
                       (1000.0, 500.0)[seed % 2], seed)
    knots = np.array(spec.speed_knots)
    grid = np.arange(0.0, 60.0 * spec.minutes, 1.0)
    driving = np.cumsum(np.interp(grid / 60.0, knots[:, 0], knots[:, 1]) > 5.0).astype(float)
    onset = None
    if case is not None:
        onset = float(np.interp(ONSET_AFTER_DRIVING_S, driving, grid)) + float(rng.uniform(0, 30))
        end = float(np.interp(np.interp(onset, grid, driving) + 60 * AFTER_ONSET_DRIVING_MIN,
                              driving, grid))
        spec = dataclasses.replace(spec, minutes=end / 60.0, faults=(
            FaultEvent(case.parameter.short, case.size_pct, onset / 60.0),))
    return simulate(spec, params), grid, driving, onset


def _project_vehicle(job: tuple[FaultCase | None, int, str]) -> list[Outcome]:
    """One vehicle of the project's simulator (:func:`project_drive`)."""
    from model.parameters import CORNERS, Faults, apply_faults, load_profile
    case, seed, _ = job
    params = load_profile()
    if case is None or case.offset_pct:  # a car off its profile at every corner
        rng_offset = np.random.default_rng(seed + 3)
        limit = (case.offset_pct if case else float(rng_offset.uniform(0, 30))) / 100.0
        scale = lambda: {p: float(rng_offset.uniform(1 - limit, 1 + limit)) for p in CORNERS}  # noqa: E731
        params = apply_faults(params, Faults(tyre_stiffness_scale=scale(), damper_scale=scale(),
                                             spring_scale=scale()))
    stream, grid, driving, onset = project_drive(case, seed, params)
    return [_outcome("project", case, _analyse(stream), grid, driving, onset)]


def wilson(k: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a rate k / n."""
    if n == 0:
        return (0.0, 1.0)
    ci = scipy.stats.binomtest(k, n).proportion_ci(0.95, method="wilson")
    return float(ci.low), float(ci.high)


def garwood_upper(k: int, exposure: float) -> float:
    """Exact 95 % upper bound (two-sided) of a Poisson rate with k events over ``exposure``."""
    if not exposure:
        return float("inf")
    return float(scipy.stats.chi2.ppf(0.975, 2 * (k + 1)) / 2 / exposure)


def table(outcomes: list[Outcome]) -> dict:
    """The figures of the module docstring, per simulator and case."""
    figures = {}
    for simulator in sorted({o.simulator for o in outcomes}):
        mine = [o for o in outcomes if o.simulator == simulator]
        rows = {}
        for case in CASES:
            rs = [o for o in mine if o.case == case.name]
            if not rs:
                continue
            times = np.array([o.minutes_to_detect for o in rs if o.minutes_to_detect is not None])
            errors = np.array([o.size_error_pct for o in rs if o.size_error_pct is not None])
            within = int(np.sum(times <= case.target_min))
            rows[case.name] = {
                "runs": len(rs), "detected": int(times.size), "within_target": within,
                "target_min": case.target_min, "rate_within": within / len(rs),
                "rate_within_ci95": wilson(within, len(rs)),
                "median_min": float(np.median(times)) if times.size else None,
                "p95_min": float(np.percentile(times, 95)) if times.size else None,
                "size_error_median_pct": float(np.median(errors)) if errors.size else None,
                "size_error_worst_pct": (float(errors[np.argmax(np.abs(errors))])
                                         if errors.size else None)}
        alarms = sum(o.false_alarms for o in mine)
        hours = sum(o.monitored_h for o in mine)
        healthy = [o for o in mine if o.case is None]
        figures[simulator] = {
            "faults": rows, "false_alarms": alarms, "monitored_vehicle_hours": hours,
            "healthy_vehicle_hours": sum(o.monitored_h for o in healthy),
            "healthy_false_alarms": sum(o.false_alarms for o in healthy),
            "false_alarms_per_1000_h": 1000 * alarms / hours if hours else None,
            "false_alarms_per_1000_h_upper95": 1000 * garwood_upper(alarms, hours),
            "monitored_tyre_z_tails": {k: sum(o.tails.get(k, 0) for o in mine)
                                       for k in mine[0].tails} if mine else {}}
    return figures


def _jobs(runs: int, hours: float, seed: int) -> list[tuple[FaultCase | None, int, str]]:
    jobs = [(case, seed + 1000 * k + r, case.mix)
            for k, case in enumerate(CASES) for r in range(runs)]
    n_healthy = int(np.ceil(hours * 60.0 / HEALTHY_DRIVE_MIN))
    jobs += [(None, seed + 100_000 + r, HEALTHY_MIXES[r % len(HEALTHY_MIXES)])
             for r in range(n_healthy)]
    return jobs


def run(json_output: bool = False, runs: int = 20, hours: float = HEALTHY_HOURS,
        seed: int = 10_000, simulators: str = "second,project",
        workers: int | None = None) -> dict:
    """Both simulators' cases (module docstring) over ``workers`` processes (default: cores)."""
    chosen = [s.strip() for s in simulators.split(",") if s.strip()]
    unknown = set(chosen) - {"second", "project"}
    if unknown:
        raise ValueError(f"--simulators: unknown {', '.join(sorted(unknown))}; "
                         "known: second, project")
    jobs = _jobs(runs, hours, seed)
    tasks = []
    if "second" in chosen:  # batches of similar drives: faults by case, healthy by mix
        by_group: dict[str, list] = {}
        for job in jobs:
            by_group.setdefault(job[0].name if job[0] else f"healthy {job[2]}", []).append(job)
        for group in by_group.values():
            tasks += [(_second_batch, group[i:i + SECOND_BATCH])
                      for i in range(0, len(group), SECOND_BATCH)]
    if "project" in chosen:
        tasks += [(_project_vehicle, job) for job in jobs]
    t0 = time.perf_counter()
    outcomes: list[Outcome] = []
    with ProcessPoolExecutor(workers or os.cpu_count() or 1) as pool:
        futures = [pool.submit(fn, arg) for fn, arg in tasks]
        for done, future in enumerate(as_completed(futures), 1):
            outcomes += future.result()
            print(f"\r{done}/{len(futures)} tasks, {len(outcomes)} vehicles, "
                  f"{time.perf_counter() - t0:.0f} s", end="", file=sys.stderr, flush=True)
    print(file=sys.stderr)
    figures = {"simulators": table(outcomes), "runs_per_case": runs, "seed": seed,
               "wall_s": time.perf_counter() - t0}
    if json_output:
        print(json.dumps(figures, indent=2))
    else:
        print(report(figures))
    return figures


def report(figures: dict) -> str:
    """The figures as the README's markdown table."""
    fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    lines = []
    for simulator, f in figures["simulators"].items():
        lines += [f"**{simulator} simulator** ({figures['runs_per_case']} runs per case, "
                  f"seeds from {figures['seed']})", "",
                  "| case | target (min) | within target | 95 % CI | median / p95 (min) "
                  "| size error median / worst (pts) |", "|---|---|---|---|---|---|"]
        for name, r in f["faults"].items():
            lo, hi = r["rate_within_ci95"]
            lines.append(f"| {name} | {r['target_min']:g} | {r['within_target']}/{r['runs']} "
                         f"| {100 * lo:.0f}-{100 * hi:.0f} % | {fmt(r['median_min'])} / "
                         f"{fmt(r['p95_min'])} | {fmt(r['size_error_median_pct'])} / "
                         f"{fmt(r['size_error_worst_pct'])} |")
        lines += ["", f"False alarms: {f['false_alarms']} in {f['monitored_vehicle_hours']:.0f} "
                      f"monitored vehicle-hours ({f['healthy_false_alarms']} in "
                      f"{f['healthy_vehicle_hours']:.0f} on healthy vehicles): "
                      f"{fmt(f['false_alarms_per_1000_h'])} per 1000 h, 95 % upper bound "
                      f"{fmt(f['false_alarms_per_1000_h_upper95'])}.", ""]
        tails = f["monitored_tyre_z_tails"]
        if tails.get("windows"):
            lines += [f"Tyre z of the {tails['windows']} monitored windows more than "
                      + " and ".join(f"{limit:g}" for limit in TAIL_Z)
                      + " stds below the baseline (single-fault estimate): on the stated std "
                      + " and ".join(str(tails[f"stated_below_{limit:g}"]) for limit in TAIL_Z)
                      + ", widened by the misfit (tested) "
                      + " and ".join(str(tails[f"widened_below_{limit:g}"]) for limit in TAIL_Z)
                      + " (a Gaussian's: "
                      + " and ".join(f"{tails['windows'] * scipy.stats.norm.cdf(-limit):.2g}"
                                     for limit in TAIL_Z) + ").", ""]
    lines.append(f"Wall time {figures['wall_s'] / 60:.0f} min.")
    return "\n".join(lines)
