"""`ridewatch reanalyze`: batch re-analysis of stored data on a process pool or a Dask
cluster."""

from __future__ import annotations

import json
import sys
import time

from app.cli.options import aware_time
from app.cli.output import print_result


class ProgressBar:
    """A one-line bar on a terminal (redrawn in place); on a file or pipe, a line per 10 %."""

    WIDTH = 30

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.tty = self.stream.isatty()
        self.started = time.monotonic()
        self._last_decile = -1

    def __call__(self, p) -> None:
        fraction = p.windows_done / p.windows_total if p.windows_total else (
            p.vehicles_done / p.vehicles_total if p.vehicles_total else 1.0)
        filled = int(round(fraction * self.WIDTH))
        line = (f"[{'#' * filled}{'.' * (self.WIDTH - filled)}] {100 * fraction:5.1f} %  "
                f"windows {p.windows_done}/{p.windows_total}  vehicles "
                f"{p.vehicles_done}/{p.vehicles_total}  {time.monotonic() - self.started:6.1f} s")
        if self.tty:
            self.stream.write("\r" + line)
        elif int(fraction * 10) != self._last_decile:
            self._last_decile = int(fraction * 10)
            self.stream.write(line + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()


def cmd_reanalyze(args) -> int:
    from app.cli.database import database_url, open_database, service_errors, validated
    from app.jobs import service
    from app.jobs.schemas import ReanalysisIn

    url = database_url(args.database)
    database = open_database(url)
    try:
        if args.versions:
            return _print_versions(database, args.vehicle, args.json)
        with service_errors():
            if args.prune:
                with database.write() as session:
                    windows, faults = service.prune(session, args.vehicle)
                print_result(args, {"windows": windows, "faults": faults},
                             f"pruned {windows} windows and {faults} faults of versions no "
                             "longer in use")
                return 0
            request = validated(ReanalysisIn, {"vehicles": args.vehicle, "since": args.since,
                                               "until": args.until,
                                               "rebaseline": args.rebaseline})
            with database.write() as session:
                job = (service.create_job(session, request, "cli", resume=not args.new)
                       if args.job is None else service.job_status(session, args.job))
    finally:
        database.dispose()
    what = "resuming" if job.status != "queued" else "running"
    print(f"job {job.job_id} ({job.version}): {what}", file=sys.stderr)
    bar = ProgressBar()
    try:
        with service_errors():
            out = service.run_job(url, job.job_id, workers=args.workers, dask_address=args.dask,
                                  on_progress=bar)
    finally:
        bar.close()
    s = out.summary
    print_result(args, out, f"job {out.job_id} done: {s.vehicles} vehicles ({s.switched} "
                 f"switched to {s.version}), {s.windows} windows, faults opened "
                 f"{s.faults_opened}, resolved {s.faults_resolved}; {s.wall_s:.1f} s wall, "
                 f"{s.cpu_s:.1f} s CPU")
    return 0


def _print_versions(database, vehicles, as_json: bool) -> int:
    from app.jobs.repository import version_counts

    with database.read() as session:
        rows = version_counts(session, vehicles)
    if as_json:
        for vehicle_id, version, windows, faults, active in rows:
            print(json.dumps({"vehicle_id": vehicle_id, "version": version, "windows": windows,
                              "faults": faults, "active": bool(active)}))
        return 0
    print(f"{'vehicle':<24} {'version':<32} {'windows':>8} {'faults':>7}  active")
    for vehicle_id, version, windows, faults, active in rows:
        print(f"{vehicle_id:<24} {version:<32} {windows:>8} {faults:>7}  {'*' if active else ''}")
    return 0


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "reanalyze", help="analyse stored data again under a new version, then switch to it",
        description="Re-analyse stored batches (all vehicles, or --vehicle ...) with the current "
                    "detectors. Results are written under a new version and the vehicles switch "
                    "to it when the job completes; killed and run again, the job resumes.")
    p.add_argument("--vehicle", action="append", metavar="ID", help="a vehicle (repeatable)")
    p.add_argument("--since", type=aware_time, metavar="T",
                   help="data time to start from (ISO 8601)")
    p.add_argument("--until", type=aware_time, metavar="T", help="data time to stop at (ISO 8601)")
    p.add_argument("--rebaseline", action="store_true",
                   help="learn the baseline again from --since (else the baseline in use is kept)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="worker processes (default: one per CPU; 0: this process)")
    p.add_argument("--dask", metavar="ADDRESS", help="run the tasks on this Dask scheduler")
    p.add_argument("--job", type=int, metavar="ID",
                   help="run or resume this job (e.g. one queued through the API)")
    p.add_argument("--new", action="store_true",
                   help="start a new job even if an unfinished one asks for the same")
    p.add_argument("--prune", action="store_true",
                   help="delete the results of versions no longer in use, then exit")
    p.add_argument("--versions", action="store_true",
                   help="list the stored versions per vehicle, then exit")
    p.add_argument("--database", help="SQLAlchemy URL (default RIDEWATCH_DATABASE_URL)")
    p.add_argument("--json", action="store_true",
                   help="the finished job as the API shows it (--versions: a JSON object per "
                        "line; --prune: the counts); progress stays on stderr")
    p.set_defaults(func=cmd_reanalyze)
