"""`ridewatch bench NAME`: the benchmarks of :mod:`app.tools.bench` (figures, not tests), run
by name with the size options each takes."""

from __future__ import annotations

import importlib
import inspect

from app.cli import CLIError
from app.cli.options import bounded

#: The benchmarks, each a module of app.tools.bench by that name (imported only to run it, so
#: that building the command line loads no tooling).
BENCHMARKS = ("model", "kalman", "ingest", "detectors", "reanalysis", "dashboard", "scenarios",
              "load", "calibration", "information")
#: Size options of benchmarks; each is passed on to the benchmarks whose run() takes it.
BENCH_SIZES = {"vehicles": (bounded(0, 100_000, integer=True),
                            "scenarios: vehicles per fault kind and size"),
               "hours": (bounded(0.0, 100_000.0, "h"), "scenarios: healthy vehicle-hours"),
               "runs": (bounded(0, 100_000, integer=True),
                        "scenarios --statistical, calibration: runs per fault case"),
               "simulators": (str, "scenarios --statistical: second,project (both by default)"),
               "seed": (bounded(0, 10**9, integer=True),
                        "scenarios, calibration: the first seed (scenarios --statistical: "
                        "10 000 by default; calibration: 0)"),
               "minutes": (bounded(0.0, 10_000.0, "min"), "load: minutes of sustained uploads"),
               "gateways": (bounded(0, 10_000, integer=True), "load: simulated gateways")}


def run_bench(name: str, json_output: bool = False, **sizes) -> dict:
    """Run one benchmark by name and return its figures; ``sizes`` it does not take are refused."""
    try:
        bench = importlib.import_module(f"app.tools.bench.{name}").run
    except ModuleNotFoundError as exc:  # the baselines are dev dependencies (python-control)
        raise CLIError(f"benchmark {name!r} needs {exc.name!r}: "
                       "pip install -e '.[dev]'") from None
    unknown = set(sizes) - set(inspect.signature(bench).parameters)
    if unknown:
        raise CLIError(f"benchmark {name!r} takes no --{', --'.join(sorted(unknown))}")
    return bench(json_output=json_output, **sizes)


def cmd_bench(args) -> int:
    sizes = {k: getattr(args, k) for k in BENCH_SIZES if getattr(args, k) is not None}
    if args.statistical:
        sizes["statistical"] = True
    run_bench(args.name, json_output=args.json, **sizes)
    return 0


def register(subparsers) -> None:
    bench = subparsers.add_parser("bench", help="benchmarks (figures, not tests)")
    bench.add_argument("name", choices=sorted(BENCHMARKS))
    bench.add_argument("--json", action="store_true")
    for size, (kind, text) in BENCH_SIZES.items():
        bench.add_argument(f"--{size}", type=kind, help=text)
    bench.add_argument("--statistical", action="store_true",
                       help="scenarios: rates with confidence intervals on both simulators, "
                            "in process")
    bench.set_defaults(func=cmd_bench)
