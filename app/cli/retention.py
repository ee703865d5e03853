"""`ridewatch retention apply`: raw samples older than the retention deleted from a running
service's database (analysis results are kept)."""

from __future__ import annotations

import math

from app.cli import CLIError
from app.cli.options import bounded
from app.cli.output import print_result


def cmd_retention_apply(args) -> int:
    from app.cli.database import open_database, settings
    from app.ops.retention import RetentionSettings, apply_retention

    days = args.days or settings(RetentionSettings).retention_days
    if days is None:
        raise CLIError("no retention set: set RIDEWATCH_RETENTION_DAYS or pass --days")
    database = open_database()
    try:
        report = apply_retention(database, days, dry_run=args.dry_run)
    finally:
        database.dispose()
    verb = "would delete" if report.dry_run else "deleted"
    print_result(args, {"cutoff": report.cutoff.isoformat(), "chunks": report.chunks,
                        "samples": report.samples, "dry_run": report.dry_run},
                 f"{verb} {report.chunks} chunks ({report.samples} samples, "
                 f"{report.sample_bytes / 2**20:.1f} MiB) of data ending before "
                 f"{report.cutoff.isoformat(timespec='seconds')}")
    return 0


#: Days of raw samples kept: any positive number (the setting has no upper bound either).
RETENTION_DAYS = bounded(0.0, math.inf, "days")


def register(subparsers) -> None:
    retention = subparsers.add_parser("retention", help="raw-data retention")
    rsub = retention.add_subparsers(dest="retention_command", required=True)
    p = rsub.add_parser("apply", help="delete raw samples older than RIDEWATCH_RETENTION_DAYS "
                                      "(analysis results are kept)")
    p.add_argument("--days", type=RETENTION_DAYS, help="override RIDEWATCH_RETENTION_DAYS")
    p.add_argument("--dry-run", action="store_true", help="count, delete nothing")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_retention_apply)
