"""`ridewatch bench information`: what one window knows of the tyre, condition by condition.

The second simulator (``tests/support/second_sim.py``, source checkout) drives one car per
condition at a steady ``SPEED_KMH`` for ``DRIVE_MIN`` minutes on the same seed, each condition
changed alone from the reference (class B road of waviness 2, independent tracks, no
envelopment, potholes or joints, the specification's sensors at 500 Hz, no payload), through
the worker's analysis (:func:`detectors.pipeline.analyse_stream`). Per condition, over all
the drive's usable windows (the baseline's 10 minutes unconditioned, the rest conditioned on
its DTPS gain prior): the median of the windows' stated std of log(k_t ratio) (the Fisher
information's) and their actual scatter (std of the log ratios; the tyre does not change);
and over the windows after the baseline, the median correlation of k_t and c within a window
and the same two figures of the tyre's single-fault estimate, the decisions' runs' statistic
(:func:`detectors.baseline.single_fault`).
What a target of driving minutes needs follows from these: a shift of d window-stds stands
``d sqrt(m) / sqrt(1 + m / n_b)`` out over m windows against a baseline of n_b windows
(:mod:`detectors.decision`).
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np

SPEED_KMH = 60.0
DRIVE_MIN = 16.0
SEED = 7
#: The second simulator's instrumented corner.
POSITION = "front_left"


def conditions(ss) -> dict:
    """Condition name -> the VehicleConfig fields it changes from the reference."""
    road = ss.RoadConfig(segments=(ss.RoadSegment(iso_class="B", waviness=2.0),))
    sensors = ss.SensorConfig()
    with_road = lambda **kw: {"road": dataclasses.replace(road, **kw)}  # noqa: E731
    with_sensors = lambda **kw: {"sensors": dataclasses.replace(sensors, **kw)}  # noqa: E731
    return {
        "reference": {"road": road},
        "class C road": with_road(segments=(ss.RoadSegment(iso_class="C"),)),
        "coherence 0.5 (corner 1 cycle/m)": with_road(coherence=0.5, coherence_corner_cpm=1.0),
        "coherence 0.5 at every wavelength": with_road(coherence=0.5,
                                                       coherence_corner_cpm=math.inf),
        "coherence 0.9 (corner 3 cycles/m)": with_road(coherence=0.9, coherence_corner_cpm=3.0),
        "coherence 0.99 (corner 1 cycle/m)": with_road(coherence=0.99, coherence_corner_cpm=1.0),
        "envelopment, Hann 0.25 m": with_road(envelopment=ss.Envelopment("hann", 0.25)),
        "potholes, 3 per km": with_road(potholes_per_km=3.0),
        "sensor noise x3": with_sensors(noise_factor=3.0),
        "DTPS gain x1.4": with_sensors(dtps_gain_factor=1.4),
        "1 kHz nodes": with_sensors(rate_hz=1000.0),
        "payload 300 kg": {"payload_kg": 300.0},
    }


def run(json_output: bool = False) -> dict:
    from app.tools.bench.statistics import second_sim_modules
    from detectors.baseline import single_fault
    from detectors.identification import MONITORED
    from detectors.pipeline import analyse_stream
    from detectors.vocabulary import DAMPER, TYRE
    from model.parameters import load_profile
    ss, adapter = second_sim_modules()
    chosen = conditions(ss)
    reference_road = chosen["reference"]["road"]
    vehicles = [ss.VehicleConfig(seed=SEED, speed=ss.SpeedProfile.constant(SPEED_KMH),
                                 **{"road": reference_road, **fields})
                for fields in chosen.values()]
    chunks = list(ss.simulate_batch(vehicles, 60.0 * DRIVE_MIN, chunk_s=60.0))
    figures = {}
    for i, name in enumerate(chosen):
        analysis = analyse_stream(adapter.to_sensor_stream([c.vehicles[i] for c in chunks]),
                                  load_profile(), ride=False)
        fits = [r.log_ratio(TYRE.name) for res in analysis.results
                for r in res.values() if r.usable]
        x, std = np.array(fits).T
        baseline = analysis.state.baseline
        assert baseline.ready_s is not None, f"{DRIVE_MIN} minutes make a baseline"
        monitored = [r.monitored() for res in analysis.results for r in res.values()
                     if r.usable and r.start_s >= baseline.ready_s]
        q, q_std = np.array([single_fault(v, C, baseline.levels[POSITION], TYRE.name)
                             for v, C in monitored]).T
        tyre, damper = MONITORED.index(TYRE.name), MONITORED.index(DAMPER.name)
        correlation = [C[tyre, damper] / np.sqrt(C[tyre, tyre] * C[damper, damper])
                       for _, C in monitored]
        figures[name] = {"windows": len(fits), "stated_std": float(np.median(std)),
                         "scatter": float(np.std(x)), "single_fault_windows": len(monitored),
                         "single_fault_stated_std": float(np.median(q_std)),
                         "single_fault_scatter": float(np.std(q)),
                         "tyre_damper_correlation": float(np.median(correlation))}
    if json_output:
        print(json.dumps(figures, indent=2))
    else:
        print(f"log(k_t ratio) per 30 s window, second simulator, {SPEED_KMH:g} km/h, "
              f"{DRIVE_MIN:g} min a condition")
        print("| condition | windows | stated std (median) | scatter | after the baseline: "
              "windows | k_t-c correlation (median) | single-fault stated std | scatter |\n"
              "|---|---|---|---|---|---|---|---|")
        for name, f in figures.items():
            print(f"| {name} | {f['windows']} | {f['stated_std']:.3f} | {f['scatter']:.3f} | "
                  f"{f['single_fault_windows']} | {f['tyre_damper_correlation']:.2f} | "
                  f"{f['single_fault_stated_std']:.3f} | {f['single_fault_scatter']:.3f} |")
    return figures
