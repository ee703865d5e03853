"""`ridewatch worker`: an analysis worker on the configured database (several may run)."""

from __future__ import annotations

import logging

from app.cli import run_until_stopped
from app.cli.output import print_result


def cmd_worker(args) -> int:
    from app.analysis.config import WorkerSettings
    from app.analysis.worker import AnalysisWorker
    from app.cli.database import open_database, settings

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    worker_settings = settings(WorkerSettings)
    database = open_database()
    worker = AnalysisWorker(database, worker_settings)
    if args.until_idle:
        outcomes = worker.run_until_idle()
        windows = sum(o.windows for o in outcomes)
        print_result(args, {"windows": windows, "steps": len(outcomes)},
                     f"{windows} windows analysed in {len(outcomes)} steps")
    else:
        run_until_stopped(worker.run_forever)
    database.dispose()
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser("worker", help="run an analysis worker (several may run)")
    p.add_argument("--until-idle", action="store_true",
                   help="analyse what is pending, then exit")
    p.add_argument("--log-level", default="info")
    p.add_argument("--json", action="store_true",
                   help="with --until-idle: the windows analysed and the steps as JSON")
    p.set_defaults(func=cmd_worker)
