"""`ridewatch serve|db` commands: run the service and migrate its database."""

from __future__ import annotations

import json

from app.cli import CLIError
from app.cli.database import database_url, open_database, open_engine, settings


def cmd_serve(args) -> int:
    """uvicorn, an analysis worker thread unless RIDEWATCH_WORKER_IN_PROCESS=false and a webhook
    deliverer thread unless RIDEWATCH_WEBHOOK_IN_PROCESS=false; several workers only with a
    session secret they share (each would draw its own)."""
    import uvicorn

    from app.analysis.config import WorkerSettings
    from app.analysis.worker import start_thread
    from app.webhooks import deliverer
    from app.ops.http_protocol import PROTOCOL_PATH, UVICORN_LOOP
    from app.ops.logging import log_config
    from app.ops.metrics import prepare_multiprocess
    from app.web.session import require_shared_secret

    try:
        require_shared_secret(args.workers)
    except ValueError as exc:  # a setting missing: the operator's to fix, in one line
        raise CLIError(str(exc)) from None
    open_database().dispose()  # refuse to start on a database that is unreachable or behind
    worker_settings = WorkerSettings()
    worker = (start_thread(database_url(), worker_settings)
              if worker_settings.in_process else None)
    service_settings = settings()
    delivery = (deliverer.start_thread(service_settings)
                if service_settings.webhook_in_process else None)
    prepare_multiprocess(args.workers)
    try:
        uvicorn.run("app.main:create_app", factory=True, host=args.host, port=args.port,
                    workers=args.workers, log_level=args.log_level,
                    log_config=log_config(args.log_level),
                    timeout_keep_alive=args.timeout_keep_alive,
                    limit_concurrency=args.limit_concurrency, http=PROTOCOL_PATH,
                    loop=UVICORN_LOOP)
    finally:
        for started in (worker, delivery):
            if started is not None:
                thread, stop = started
                stop.set()
                thread.join(30.0)
    return 0


def cmd_db_upgrade(args) -> int:
    from app.core import migrations

    url = database_url()
    engine = open_engine(url)
    migrations.upgrade(url, args.revision)
    revision = migrations.current_revision(engine)
    print(json.dumps({"revision": revision}) if args.json else f"database at revision {revision}")
    engine.dispose()
    return 0


def cmd_db_current(args) -> int:
    from app.core import migrations

    engine = open_engine(database_url())
    current, head = migrations.current_revision(engine), migrations.head_revision()
    engine.dispose()
    if args.json:
        print(json.dumps({"current": current, "head": head, "at_head": current == head}))
    else:
        print(f"current {current or 'none'}, head {head}"
              + ("" if current == head else " (run `ridewatch db upgrade`)"))
    return 0 if current == head else 1


def register(subparsers) -> None:
    p = subparsers.add_parser("serve", help="run the HTTP service (uvicorn)")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--log-level", default="info")
    p.add_argument("--timeout-keep-alive", type=int, default=5, metavar="S",
                   help="close an idle keep-alive connection after S seconds")
    p.add_argument("--limit-concurrency", type=int, default=1000, metavar="N",
                   help="answer 503 beyond N open connections and tasks per worker")
    p.set_defaults(func=cmd_serve)

    db = subparsers.add_parser("db", help="database schema (Alembic migrations)")
    dbsub = db.add_subparsers(dest="db_command", required=True)
    p = dbsub.add_parser("upgrade", help="migrate RIDEWATCH_DATABASE_URL to the latest schema")
    p.add_argument("--revision", default="head")
    p.add_argument("--json", action="store_true", help="the revision as JSON")
    p.set_defaults(func=cmd_db_upgrade)
    p = dbsub.add_parser("current", help="the database's revision and the code's (exit 1 if behind)")
    p.add_argument("--json", action="store_true", help="both revisions as JSON")
    p.set_defaults(func=cmd_db_current)
