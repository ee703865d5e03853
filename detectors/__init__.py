"""Identification, baseline and fault decisions (pure functions over arrays).

Per vehicle and window (the worker's loop, in data order)::

    windows = analysis_windows(stream)                       # detectors.windows
    results = identify_window(window, params, warm_start)    # detectors.identification
    out = step(state, results, window.moving_s, params)      # detectors.decision
    state = out.state                                        # persist state.to_dict()

Everything returned is a frozen dataclass with ``to_dict()``; ``DetectorState.from_dict``
resumes a stored state. ``DETECTOR_VERSION`` names the method (stored with each result).
"""

from .version import DETECTOR_VERSION

__all__ = ["DETECTOR_VERSION"]
