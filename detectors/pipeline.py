"""One vehicle's stream through windows, identification and decisions, in data order.

The worker's loop as one pure function, for batch re-analysis, scenarios and benchmarks: the
state goes in and comes out, each window's identification warm-starts the next one's. Each
usable identification is conditioned on its corner's DTPS gain prior once the baseline is ready
(:meth:`detectors.baseline.Baseline.gain_priors`) and carries the window's ride metrics from the
Kalman filter run with the identified parameters (:mod:`detectors.ride`; ``ride=False`` skips
them). A car that learns its wheelbase before its baseline (``wheelbase_band_m``,
:mod:`detectors.wheelbase`) has each usable window of its learning baseline fitted again with
its speed free; once the wheelbase is learned the windows after it are analysed against it, and
the baseline drops the samples learned against the profile's.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

from model.parameters import VehicleParameters
from model.sensors import SensorNoise

from .baseline import Baseline
from .decision import DetectorState, Step, step
from .identification import CornerIdentification, identify_window
from .ride import corner_ride_metrics
from .wheelbase import LEARNING, NOT_SHOWN, in_force, learn_wheelbase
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
                   counted_s: Sequence[tuple[float, float]] = (),
                   wheelbase_band_m: tuple[float, float] | None = None,
                   learn_wheelbase: bool = True) -> StreamAnalysis:
    """Windows of ``stream`` (complete ones only) through :func:`identify_window` and
    :func:`step`. ``counted_s``: data-time spans (start, end) whose seconds above 5 km/h the
    baseline has counted already (a late batch's windows judged before at other corners:
    detectors.baseline); a window more than half inside them steps with none.
    ``params``: the registered parameters; ``wheelbase_band_m``: the plausible wheelbase of a
    car that learns its own (:func:`detectors.wheelbase.learning_band_m`), None for one that
    does not; ``learn_wheelbase=False`` (a late batch) applies a learned one but learns none."""
    state = state or DetectorState()
    warm = dict(warm_start or {})
    windows, results, steps = [], [], []
    for window in analysis_windows(stream, noise=noise):
        if window.reason == "too_short":
            break
        now = in_force(params, state.wheelbase, wheelbase_band_m)
        res = identify_window(window, now, warm, noise, state.baseline.gain_priors())
        warm.update({p: r for p, r in res.items() if r.usable})
        if ride:
            res = {p: dataclasses.replace(r, ride=corner_ride_metrics(window, now, r))
                   for p, r in res.items()}
        inside_s = sum(max(0.0, min(b, window.end_s) - max(a, window.start_s))
                       for a, b in counted_s)
        out = step(state, res, 0.0 if inside_s > WINDOW_S / 2 else window.moving_s, now)
        if wheelbase_band_m is not None and out.state.wheelbase.status == LEARNING:
            out = dataclasses.replace(out, state=_learn_wheelbase(
                out.state, window, now, wheelbase_band_m, noise, learn_wheelbase))
        state = out.state
        windows.append(window)
        results.append(res)
        steps.append(out)
    return StreamAnalysis(tuple(windows), tuple(results), tuple(steps), warm)


def _learn_wheelbase(state: DetectorState, window: Window, params: VehicleParameters,
                     band_m: tuple[float, float], noise: SensorNoise, learn: bool
                     ) -> DetectorState:
    """The state after one window of a car learning its wheelbase (detectors.wheelbase): with
    the baseline ready (in this window or before, as when a registered wheelbase is dropped
    later), the registered one stays (``not_shown``); else, where the window may teach it
    (``learn``: not a late batch's), its fits are added, and once learned the baseline starts its
    samples afresh and keeps its moving time."""
    if state.baseline.ready:
        return dataclasses.replace(state, wheelbase=dataclasses.replace(state.wheelbase,
                                                                        status=NOT_SHOWN))
    if not learn:
        return state
    learning = learn_wheelbase(state.wheelbase, window, params, band_m, noise)
    if learning.learned:
        return dataclasses.replace(state, wheelbase=learning,
                                   baseline=Baseline(progress_s=state.baseline.progress_s))
    return dataclasses.replace(state, wheelbase=learning)
