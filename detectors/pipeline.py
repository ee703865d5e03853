"""One vehicle's stream through windows, identification and decisions, in data order.

The worker's loop as one pure function, for batch re-analysis, scenarios and benchmarks: the
state goes in and comes out, each window's identification warm-starts the next one's. Each
usable identification is conditioned on its corner's DTPS gain prior once the baseline is ready
(:meth:`detectors.baseline.Baseline.gain_priors`) and carries the window's ride metrics from the
Kalman filter run with the identified parameters (:mod:`detectors.ride`; ``ride=False`` skips
them).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

from model.parameters import VehicleParameters
from model.sensors import SensorNoise

from .decision import DetectorState, Step, step
from .identification import CornerIdentification, identify_window
from .ride import corner_ride_metrics
from .windows import WINDOW_S, Window, analysis_windows


@dataclass(frozen=True, eq=False)
class StreamAnalysis:
    """Per window: the window, its identifications (position -> result) and the decision step."""

    windows: tuple[Window, ...]
    results: tuple[dict[str, CornerIdentification], ...]
    steps: tuple[Step, ...]
    #: The latest usable identification per position (the next stream's warm start).
    warm_start: dict[str, CornerIdentification]

    @property
    def state(self) -> DetectorState:
        return self.steps[-1].state


def analyse_stream(stream, params: VehicleParameters, state: DetectorState | None = None,
                   warm_start: dict[str, CornerIdentification] | None = None,
                   noise: SensorNoise = SensorNoise(), ride: bool = True,
                   counted_s: Sequence[tuple[float, float]] = ()) -> StreamAnalysis:
    """Windows of ``stream`` (complete ones only) through :func:`identify_window` and
    :func:`step`. ``counted_s``: data-time spans (start, end) whose seconds above 5 km/h the
    baseline has counted already (a late batch's windows judged before at other corners:
    detectors.baseline); a window more than half inside them steps with none."""
    state = state or DetectorState()
    warm = dict(warm_start or {})
    windows, results, steps = [], [], []
    for window in analysis_windows(stream, noise=noise):
        if window.reason == "too_short":
            break
        res = identify_window(window, params, warm, noise, state.baseline.gain_priors())
        warm.update({p: r for p, r in res.items() if r.usable})
        if ride:
            res = {p: dataclasses.replace(r, ride=corner_ride_metrics(window, params, r))
                   for p, r in res.items()}
        inside_s = sum(max(0.0, min(b, window.end_s) - max(a, window.start_s))
                       for a, b in counted_s)
        out = step(state, res, 0.0 if inside_s > WINDOW_S / 2 else window.moving_s, params)
        state = out.state
        windows.append(window)
        results.append(res)
        steps.append(out)
    return StreamAnalysis(tuple(windows), tuple(results), tuple(steps), warm)
