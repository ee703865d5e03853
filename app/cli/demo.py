"""`ridewatch demo`: the main job end to end, a simulated car with a fault through a real
server (:mod:`app.tools.demo`)."""

from __future__ import annotations

import json
import sys

from app.cli.options import NODE_RATE_HZ, bounded, output_file
from detectors.vocabulary import SHORT_NAMES, TYRE


def cmd_demo(args) -> int:
    from app.cli.database import database_url, open_engine
    from app.tools.demo import run_demo

    url = database_url(args.database)
    open_engine(url).dispose()  # a bad URL or an unreachable server in one line, before the run
    result = run_demo(url, minutes=args.minutes, fault=args.fault, size_pct=args.size_pct,
                      onset_min=min(11.0, args.minutes - 1), rate_hz=args.rate_hz,
                      seed=args.seed, figure=args.figure,
                      say=(lambda line: print(line, file=sys.stderr)) if args.json else print)
    if args.json:
        print(json.dumps(result))
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("demo", help="simulate a car with a fault through the service")
    p.add_argument("--minutes", type=bounded(11.0, 24 * 60.0, "min", low_open=False),
                   default=18.0,
                   help="minutes of driving simulated, [11, 1440] (10 of baseline, then the fault)")
    p.add_argument("--fault", choices=[*SHORT_NAMES, "none"], default=TYRE.short,
                   help="front-left fault from minute 11 (after the 10-minute baseline)")
    p.add_argument("--size-pct", type=bounded(0.0, 99.0, "%"), default=None,
                   help="fault size, %% (default tyre 35, damper 30, spring 25)")
    p.add_argument("--rate-hz", type=NODE_RATE_HZ, default=1000.0,
                   help="accelerometer and DTPS rate, [100, 10000]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--figure", type=output_file, default="demo_transfer_functions.png",
                   metavar="FILE.png",
                   help="baseline vs current transfer functions (default ./%(default)s)")
    p.add_argument("--database", help="SQLAlchemy URL (default RIDEWATCH_DATABASE_URL, "
                                      "sqlite:///ridewatch.db in the working directory)")
    p.add_argument("--json", action="store_true",
                   help="the health, faults, trend and timings as JSON (progress on stderr)")
    p.set_defaults(func=cmd_demo)
