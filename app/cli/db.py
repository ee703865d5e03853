"""`ridewatch db upgrade|current`: the database's schema against the code's (Alembic)."""

from __future__ import annotations

from app.cli.database import database_url, open_engine
from app.cli.output import print_result


def cmd_db_upgrade(args) -> int:
    from app.core import migrations

    url = database_url()
    engine = open_engine(url)
    migrations.upgrade(url, args.revision)
    revision = migrations.current_revision(engine)
    print_result(args, {"revision": revision}, f"database at revision {revision}")
    engine.dispose()
    return 0


def cmd_db_current(args) -> int:
    from app.core import migrations

    engine = open_engine(database_url())
    current, head = migrations.current_revision(engine), migrations.head_revision()
    engine.dispose()
    print_result(args, {"current": current, "head": head, "at_head": current == head},
                 f"current {current or 'none'}, head {head}"
                 + ("" if current == head else " (run `ridewatch db upgrade`)"))
    return 0 if current == head else 1


def register(subparsers) -> None:
    db = subparsers.add_parser("db", help="database schema (Alembic migrations)")
    dbsub = db.add_subparsers(dest="db_command", required=True)
    p = dbsub.add_parser("upgrade", help="migrate RIDEWATCH_DATABASE_URL to the latest schema")
    p.add_argument("--revision", default="head")
    p.add_argument("--json", action="store_true", help="the revision as JSON")
    p.set_defaults(func=cmd_db_upgrade)
    p = dbsub.add_parser("current",
                         help="the database's revision and the code's (exit 1 if behind)")
    p.add_argument("--json", action="store_true", help="both revisions as JSON")
    p.set_defaults(func=cmd_db_current)
