"""Benchmarks run by `ridewatch bench NAME`: each module has ``run(json_output, **sizes) -> dict``.

They print figures (ratios against a baseline measured in the same run); they are
not tests and assert nothing about speed.
"""

from __future__ import annotations

import time
from collections.abc import Callable


def best_of(fn: Callable[[], object], repeats: int = 5,
            clock: Callable[[], float] = time.perf_counter) -> float:
    """The shortest of ``repeats`` timings of ``fn()`` on ``clock`` (wall by default), s."""
    best = float("inf")
    for _ in range(repeats):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best
