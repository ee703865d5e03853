"""Drives of the second simulator analysed by the worker's code, for the detector tests.

Not part of the simulator: like the adapter (second_sim_stream) it imports the project, which
the simulator itself never does.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping

import numpy as np

from detectors.pipeline import StreamAnalysis, analyse_stream
from model.parameters import VehicleParameters

from .second_sim import VehicleConfig, simulate_batch
from .second_sim_stream import to_sensor_stream

#: The truth of a drive: its time (s) and cumulative driving seconds (above 5 km/h) on it.
Truth = tuple[np.ndarray, np.ndarray]


def analysed_drives(made: Mapping[Hashable, tuple[VehicleConfig, float | None, float]],
                    params: VehicleParameters) -> dict[Hashable, tuple[StreamAnalysis, float | None,
                                                                       Truth]]:
    """key -> (analysis, onset s, truth) of each (vehicle, onset s or None, end s) of ``made``:
    every vehicle simulated in one batch (the simulator's step is vectorised over them) to the
    longest end in whole 30 s windows, each analysed up to its own end against ``params``."""
    duration = 30.0 * np.ceil(max(end for _, _, end in made.values()) / 30.0)
    chunks = list(simulate_batch([v for v, _, _ in made.values()], duration, chunk_s=60.0))
    out = {}
    for i, (key, (_, onset, end)) in enumerate(made.items()):
        mine = [c.vehicles[i] for c in chunks if c.start_s < end]
        truth = (np.concatenate([c.truth.time_s for c in mine]),
                 np.concatenate([c.truth.driving_s for c in mine]))
        out[key] = (analyse_stream(to_sensor_stream(mine), params, ride=False), onset, truth)
    return out


def opened(analysis: StreamAnalysis) -> list:
    """Every fault the analysis opened, in data order."""
    return [f for s in analysis.steps for f in s.opened]


def driving_min(truth: Truth, t0_s: float, t1_s: float) -> float:
    """Driving minutes between data times t0_s and t1_s."""
    t, driving = truth
    return float(np.interp(t1_s, t, driving) - np.interp(t0_s, t, driving)) / 60.0
