"""Drives of the second simulator analysed by the worker's code, for the detector tests.

Not part of the simulator: like the adapter (second_sim_stream) it imports the project, which
the simulator itself never does.
"""

from __future__ import annotations

from collections.abc import Hashable, Mapping

import numpy as np

from detectors.decision import Fault
from detectors.pipeline import StreamAnalysis, analyse_stream
from model.parameters import VehicleParameters

from .second_sim import SpeedProfile, VehicleConfig, simulate_batch
from .second_sim_stream import to_sensor_stream

#: The truth of a drive: its time (s) and cumulative driving seconds (above 5 km/h) on it.
Truth = tuple[np.ndarray, np.ndarray]
#: Vehicles whose ends lie within this factor of the batch's shortest are simulated together
#: (the simulator's step is vectorised over a batch, which runs to its longest end).
BATCH_END_FACTOR = 1.1


def drive_times(speed: SpeedProfile, *driving_s: float, horizon_s: float = 3600.0) -> list[float]:
    """The data times (s) at which the drive of ``speed`` has driven each of ``driving_s``
    seconds above 5 km/h; a drive that does not get that far within ``horizon_s`` is an error
    (an interpolation would hold its last time)."""
    grid = np.arange(0.0, horizon_s, 1.0)
    driving = speed.driving_s_at(grid)
    if max(driving_s) > driving[-1]:
        raise ValueError(f"the drive covers {driving[-1]:.0f} driving s within {horizon_s:.0f} s, "
                         f"not {max(driving_s):.0f}")
    return [float(np.interp(d, driving, grid)) for d in driving_s]


def analysed_drives(made: Mapping[Hashable, tuple[VehicleConfig, float | None, float]],
                    params: VehicleParameters, end_factor: float = BATCH_END_FACTOR
                    ) -> dict[Hashable, tuple[StreamAnalysis, float | None, Truth]]:
    """key -> (analysis, onset s, truth) of each (vehicle, onset s or None, end s) of ``made``,
    analysed up to its own end against ``params``; vehicles of similar ends (within
    ``end_factor`` of the batch's shortest; inf: all in one) simulated in one batch to the
    longest of them, in whole 30 s windows."""
    keys = sorted(made, key=lambda k: made[k][2])
    batches: list[list[Hashable]] = []
    for key in keys:
        if batches and made[key][2] <= end_factor * made[batches[-1][0]][2]:
            batches[-1].append(key)
        else:
            batches.append([key])
    out = {}
    for batch in batches:
        duration = 30.0 * np.ceil(max(made[k][2] for k in batch) / 30.0)
        chunks = list(simulate_batch([made[k][0] for k in batch], duration, chunk_s=60.0))
        for i, key in enumerate(batch):
            _, onset, end = made[key]
            mine = [c.vehicles[i] for c in chunks if c.start_s < end]
            truth = (np.concatenate([c.truth.time_s for c in mine]),
                     np.concatenate([c.truth.driving_s for c in mine]))
            out[key] = (analyse_stream(to_sensor_stream(mine), params, ride=False), onset, truth)
    return {key: out[key] for key in made}


def opened(analysis: StreamAnalysis) -> list[Fault]:
    """Every fault the analysis opened, in data order."""
    return [f for s in analysis.steps for f in s.opened]


def driving_min(truth: Truth, t0_s: float, t1_s: float) -> float:
    """Driving minutes between data times t0_s and t1_s."""
    t, driving = truth
    return float(np.interp(t1_s, t, driving) - np.interp(t0_s, t, driving)) / 60.0
