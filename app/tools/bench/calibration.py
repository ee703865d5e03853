"""`ridewatch bench calibration`: does a car registered with a generic profile reach the
detection of one registered with its true parameters, before and after calibration?

Each run is one car of the ``generic-compact-mpv`` class that is not the class's nominal car
(:func:`off_profile_car`: what the front-left nodes observe 20-30 % off the profile, everything
else anywhere within the class's plausible range) on one drive of the project's simulator
(:func:`app.tools.bench.statistics.project_drive`: 10 minutes of baseline, the fault at the front
left about a minute later, 12 more minutes), analysed in process by the worker's code
(:func:`detectors.pipeline.analyse_stream`) against seven references, the same drive and seed
for all:

* ``true``: the car's own parameters;
* ``generic``: the class's nominal car, as the service analyses it: learning its wheelbase
  before its baseline (:mod:`detectors.wheelbase`);
* ``generic, wheelbase held``: the nominal car with the class's nominal wheelbase held, as
  before detector version 12;
* ``generic, calibrated``: the ``generic`` car calibrated (:func:`detectors.calibration.
  calibrate`) from the drive's windows before the onset analysed against its learned wheelbase
  (at least ``CALIBRATION_WINDOWS``: the 10 minutes of moving data before the onset do not
  always give the service's 20 usable windows), the drive then analysed again against it and
  the wheelbase learned (as a re-analysis after a calibration does, its wheelbase kept);
* ``generic + data sheet``: the nominal car with the car's public geometry registered as
  overrides (l1, l2 from the wheelbase and axle loads, the tracks);
* ``generic + data sheet, calibrated``: that, calibrated as above;
* ``generic + data's wheelbase``: the nominal car with the wheelbase its calibration reads
  from the rear wheels' delay before the onset (:func:`detectors.wheelbase.
  wheelbase_from_speeds`, the split kept) registered as overrides, as an operator would
  register what a calibration reports; the nominal car where too few windows show it.

Per case and reference: detected within the case's target (Wilson 95 % interval), median
driving minutes to detection, median size error (points), false alarms. Seeds from ``--seed``
(0 by default; below 1 000, the seeds the method was developed on).
"""

from __future__ import annotations

import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from app.tools.bench.statistics import CASES, FaultCase, Outcome, _outcome, project_drive, wilson

PROFILE = "generic-compact-mpv"
#: The cases measured: the tyre -20 % and damper -30 % of ``bench scenarios --statistical``.
MEASURED = tuple(c for c in CASES if c.name in ("tyre -20 %", "damper -30 %"))
REFERENCES = ("true", "generic", "generic, wheelbase held", "generic, calibrated",
              "generic + data sheet", "generic + data sheet, calibrated",
              "generic + data's wheelbase")
#: What a data sheet gives of a car: wheelbase and axle loads (so l1, l2) and the tracks.
DATA_SHEET = ("l1", "l2", "w_f", "w_r")
#: Usable windows a calibration here needs (module docstring).
CALIBRATION_WINDOWS = 10
#: Override names of what the front-left nodes observe.
OBSERVED = ("k_t1", "c_1", "k_1", "m_s")


def off_profile_car(seed: int, profile: str = PROFILE, observed_off=(0.2, 0.3)):
    """A car registered as ``profile`` that is not its nominal car: each parameter the front-left
    nodes do not observe drawn log-uniform within the class's plausible range
    (:func:`detectors.calibration.prior_ranges`), the four they do observe (``OBSERVED``) off the
    profile by a factor ``1 +- U(observed_off)``, up or down at random."""
    from detectors.calibration import prior_ranges, scales_of
    from model.parameters import load_profile, scale_parameters
    rng = np.random.default_rng(seed)
    held = {n: float(np.exp(rng.uniform(*np.log(band))))
            for n, band in prior_ranges(profile).items() if n not in OBSERVED and band[0] > 0}
    off = {n: 1.0 + float(rng.choice([-1.0, 1.0]) * rng.uniform(*observed_off)) for n in OBSERVED}
    return scale_parameters(load_profile(profile, held), scales_of(off))


def _calibrated(analysis, reference, band_m, onset_s: float):
    """The reference calibrated from the windows of the drive's ``analysis`` against it that end
    before the onset (where ``band_m`` is given, those after the wheelbase learned, against
    it)."""
    from detectors.calibration import calibrate, prior_ranges
    from detectors.wheelbase import in_force
    wheelbase = analysis.state.wheelbase
    since_s = wheelbase.learned_s if band_m is not None and wheelbase.learned else -math.inf
    before = [r for results in analysis.results for r in results.values()
              if since_s <= r.start_s and r.end_s <= onset_s]
    now = in_force(reference, wheelbase, band_m)
    return calibrate(before, now, prior_ranges(PROFILE),
                     min_windows=CALIBRATION_WINDOWS).apply(now)


def _with_data_wheelbase(stream, reference, onset_s: float):
    """The reference with the wheelbase its drive shows before the onset, or as it is."""
    from detectors.calibration import prior_ranges
    from detectors.wheelbase import delay_speeds, wheelbase_from_speeds
    from model.parameters import load_profile
    before = stream.part(0.0, onset_s - stream.start_s)
    found = wheelbase_from_speeds(delay_speeds(before, reference), reference,
                                  prior_ranges(PROFILE))
    return reference if found is None else load_profile(PROFILE, found.overrides(reference))


def _run(job: tuple[FaultCase, int]) -> list[tuple[str, Outcome]]:
    """One car and drive (module docstring) against each reference; a calibrated reference is
    calibrated from the analysis against the one it calibrates."""
    from detectors.pipeline import analyse_stream
    from detectors.wheelbase import learning_band_m
    from model.parameters import load_profile
    case, seed = job
    car = off_profile_car(seed)
    stream, grid, driving, onset = project_drive(case, seed, car)
    generic = load_profile(PROFILE)
    sheet = load_profile(PROFILE, {n: getattr(car, n) for n in DATA_SHEET})
    band = learning_band_m(PROFILE, generic, ())

    def analysed(params, band_m=None):
        return analyse_stream(stream, params, ride=False, wheelbase_band_m=band_m)

    analyses = {"true": analysed(car), "generic": analysed(generic, band),
                "generic, wheelbase held": analysed(generic),
                "generic + data sheet": analysed(sheet),
                "generic + data's wheelbase": analysed(_with_data_wheelbase(stream, generic,
                                                                           onset))}
    analyses["generic, calibrated"] = analysed(_calibrated(analyses["generic"], generic, band,
                                                           onset))
    analyses["generic + data sheet, calibrated"] = analysed(_calibrated(
        analyses["generic + data sheet"], sheet, None, onset))
    return [(name, _outcome("project", case, analyses[name], grid, driving, onset))
            for name in REFERENCES]


def table(outcomes: list[tuple[str, Outcome]], runs: int) -> dict:
    """Per case and reference: the figures of the module docstring."""
    rows: dict = {}
    for case in MEASURED:
        for name in REFERENCES:
            mine = [o for ref, o in outcomes if ref == name and o.case == case.name]
            times = [o.minutes_to_detect for o in mine if o.minutes_to_detect is not None]
            errors = [o.size_error_pct for o in mine if o.size_error_pct is not None]
            within = sum(t <= case.target_min for t in times)
            rows.setdefault(case.name, {})[name] = {
                "runs": len(mine), "within_target": within, "target_min": case.target_min,
                "within_ci95": wilson(within, len(mine)),
                "median_min": float(np.median(times)) if times else None,
                "size_error_median_pct": float(np.median(errors)) if errors else None,
                "false_alarms": sum(o.false_alarms for o in mine)}
    return {"cases": rows, "runs_per_case": runs, "profile": PROFILE}


def run(json_output: bool = False, runs: int = 12, workers: int | None = None,
        seed: int = 0) -> dict:
    """``runs`` cars per case (seeds ``seed``.. for the tyre, ``seed`` + 100.. for the damper;
    below 1 000 the method's development seeds)."""
    jobs = [(case, seed + 100 * k + r) for k, case in enumerate(MEASURED) for r in range(runs)]
    t0 = time.perf_counter()
    outcomes: list[tuple[str, Outcome]] = []
    with ProcessPoolExecutor(workers or min(2, os.cpu_count() or 1)) as pool:
        for done, result in enumerate(pool.map(_run, jobs), 1):
            outcomes += result
            print(f"\r{done}/{len(jobs)} cars, {time.perf_counter() - t0:.0f} s", end="",
                  file=sys.stderr, flush=True)
    print(file=sys.stderr)
    figures = {**table(outcomes, runs), "seed": seed, "wall_s": time.perf_counter() - t0}
    print(json.dumps(figures, indent=2) if json_output else report(figures))
    return figures


def report(figures: dict) -> str:
    """The figures as the README's markdown table."""
    fmt = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
    lines = ["| case | registered with | within target | 95 % CI | median (min) | size error "
             "median (pts) | false alarms |", "|---|---|---|---|---|---|---|"]
    for case, by_reference in figures["cases"].items():
        for name, r in by_reference.items():
            lo, hi = r["within_ci95"]
            lines.append(f"| {case} ({r['target_min']:g} min) | {name} | {r['within_target']}/"
                         f"{r['runs']} | {100 * lo:.0f}-{100 * hi:.0f} % | {fmt(r['median_min'])} "
                         f"| {fmt(r['size_error_median_pct'])} | {r['false_alarms']} |")
    return "\n".join(lines)
