"""Benchmarks run by `ridewatch bench NAME`: each module has ``run(json_output) -> dict``.

They print figures (ratios against a baseline measured in the same run); they are
not tests and assert nothing about speed.
"""

from __future__ import annotations

import importlib
import inspect
import time
from typing import Callable

from app.cli import CLIError

#: Benchmark name -> module under app.bench.
BENCHMARKS: dict[str, str] = {
    "model": "app.bench.model",
    "kalman": "app.bench.kalman",
    "ingest": "app.bench.ingest",
    "detectors": "app.bench.detectors",
    "reanalysis": "app.bench.reanalysis",
    "dashboard": "app.bench.dashboard",
    "scenarios": "app.bench.scenarios",
    "load": "app.bench.load",
}


def run(name: str, json_output: bool = False, **sizes) -> dict:
    """Run one benchmark by name and return its figures; ``sizes`` it does not take are refused."""
    try:
        bench = importlib.import_module(BENCHMARKS[name]).run
        unknown = set(sizes) - set(inspect.signature(bench).parameters)
        if unknown:
            raise CLIError(f"benchmark {name!r} takes no --{', --'.join(sorted(unknown))}")
        return bench(json_output=json_output, **sizes)
    except ModuleNotFoundError as exc:  # the baselines are dev dependencies (python-control)
        raise CLIError(f"benchmark {name!r} needs {exc.name!r}: "
                         "pip install -e '.[dev]'") from None


def best_of(fn: Callable[[], object], repeats: int = 5,
            clock: Callable[[], float] = time.perf_counter) -> float:
    """The shortest of ``repeats`` timings of ``fn()`` on ``clock`` (wall by default), s."""
    best = float("inf")
    for _ in range(repeats):
        t0 = clock()
        fn()
        best = min(best, clock() - t0)
    return best
