"""`ridewatch worker|demo` commands: the analysis worker process and the end-to-end demo."""

from __future__ import annotations

import logging
import signal
import threading

from app.cli import CLIError
from app.core.config import get_settings


def cmd_worker(args) -> int:
    from app.analysis.config import WorkerSettings
    from app.analysis.worker import AnalysisWorker
    from app.cli.service_commands import _database

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    database = _database()
    worker = AnalysisWorker(database, WorkerSettings())
    if args.until_idle:
        outcomes = worker.run_until_idle()
        print(f"{sum(o.windows for o in outcomes)} windows analysed in {len(outcomes)} steps")
    else:
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        worker.run_forever(stop)
    database.dispose()
    return 0


def cmd_demo(args) -> int:
    from app.analysis.demo import run_demo

    if args.minutes < 11:
        raise CLIError("--minutes must be at least 11 (10 minutes of baseline, then the fault)")
    run_demo(args.database or get_settings().database_url, minutes=args.minutes,
             fault=args.fault, size_pct=args.size_pct, onset_min=min(11.0, args.minutes - 1),
             rate_hz=args.rate_hz, seed=args.seed)
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("worker", help="run an analysis worker (several may run)")
    p.add_argument("--until-idle", action="store_true",
                   help="analyse what is pending, then exit")
    p.add_argument("--log-level", default="info")
    p.set_defaults(func=cmd_worker)

    p = subparsers.add_parser("demo", help="simulate a car with a fault through the service")
    p.add_argument("--minutes", type=float, default=18.0, help="minutes of driving simulated")
    p.add_argument("--fault", choices=["tyre", "damper", "spring", "none"], default="tyre",
                   help="front-left fault from minute 11 (after the 10-minute baseline)")
    p.add_argument("--size-pct", type=float, default=None,
                   help="fault size, %% (default tyre 20, damper 30, spring 25)")
    p.add_argument("--rate-hz", type=float, default=1000.0, help="accelerometer and DTPS rate")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--database", help="SQLAlchemy URL (default RIDEWATCH_DATABASE_URL, "
                                      "sqlite:///ridewatch.db in the working directory)")
    p.set_defaults(func=cmd_demo)
