"""`ridewatch retention apply`: operations on a running service's database."""

from __future__ import annotations

import argparse
import json

from app.cli import CLIError


def cmd_retention_apply(args) -> int:
    from app.cli.database import open_database
    from app.ops.retention import RetentionSettings, apply_retention

    days = args.days or RetentionSettings().retention_days
    if days is None:
        raise CLIError("no retention set: set RIDEWATCH_RETENTION_DAYS or pass --days")
    database = open_database()
    try:
        report = apply_retention(database, days, dry_run=args.dry_run)
    finally:
        database.dispose()
    verb = "would delete" if report.dry_run else "deleted"
    if args.json:
        print(json.dumps({"cutoff": report.cutoff.isoformat(), "chunks": report.chunks,
                          "samples": report.samples, "dry_run": report.dry_run}))
    else:
        print(f"{verb} {report.chunks} chunks ({report.samples} samples, "
              f"{report.sample_bytes / 2**20:.1f} MiB) of data ending before "
              f"{report.cutoff.isoformat(timespec='seconds')}")
    return 0


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be positive, not {text}")
    return value


def register(subparsers) -> None:
    retention = subparsers.add_parser("retention", help="raw-data retention")
    rsub = retention.add_subparsers(dest="retention_command", required=True)
    p = rsub.add_parser("apply", help="delete raw samples older than RIDEWATCH_RETENTION_DAYS "
                                      "(analysis results are kept)")
    p.add_argument("--days", type=_positive, help="override RIDEWATCH_RETENTION_DAYS")
    p.add_argument("--dry-run", action="store_true", help="count, delete nothing")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_retention_apply)
