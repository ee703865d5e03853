"""`ridewatch serve|db|keys|vehicles` commands: run and administer the service."""

from __future__ import annotations

import argparse
import json
import sys

from app.cli import CLIError
from app.core.config import get_settings

#: uvicorn's C HTTP parser and event loop (uvicorn[standard]), named so that a missing one fails;
#: `serve` runs the parser through app.ops.http_protocol (request-head limits).
UVICORN_HTTP, UVICORN_LOOP = "httptools", "uvloop"


def cmd_serve(args) -> int:
    """uvicorn, and an analysis worker thread unless RIDEWATCH_WORKER_IN_PROCESS=false; several
    workers only with a session secret they share (each would draw its own)."""
    import uvicorn

    from app.analysis.config import WorkerSettings
    from app.analysis.worker import start_thread
    from app.ops.http_protocol import PROTOCOL_PATH
    from app.ops.logging import log_config
    from app.ops.metrics import prepare_multiprocess
    from app.web.session import require_shared_secret

    require_shared_secret(args.workers)
    _database().dispose()  # refuse to start on a schema behind head
    worker_settings = WorkerSettings()
    worker = (start_thread(get_settings().database_url, worker_settings)
              if worker_settings.in_process else None)
    prepare_multiprocess(args.workers)
    try:
        uvicorn.run("app.main:create_app", factory=True, host=args.host, port=args.port,
                    workers=args.workers, log_level=args.log_level,
                    log_config=log_config(args.log_level),
                    timeout_keep_alive=args.timeout_keep_alive,
                    limit_concurrency=args.limit_concurrency, http=PROTOCOL_PATH,
                    loop=UVICORN_LOOP)
    finally:
        if worker is not None:
            thread, stop = worker
            stop.set()
            thread.join(30.0)
    return 0


def cmd_db_upgrade(args) -> int:
    from app.core import migrations
    from app.core.db import make_engine

    url = get_settings().database_url
    migrations.upgrade(url, args.revision)
    engine = make_engine(url)
    print(f"database at revision {migrations.current_revision(engine)}")
    engine.dispose()
    return 0


def cmd_db_current(_args) -> int:
    from app.core import migrations
    from app.core.db import make_engine

    engine = make_engine(get_settings().database_url)
    current, head = migrations.current_revision(engine), migrations.head_revision()
    engine.dispose()
    print(f"current {current or 'none'}, head {head}"
          + ("" if current == head else " (run `ridewatch db upgrade`)"))
    return 0 if current == head else 1


def _database():
    """The configured database, refused (one line, exit 2) unless its schema is at head."""
    from app.core import migrations
    from app.core.db import Database
    from app.core.errors import SchemaOutOfDate

    database = Database.from_url(get_settings().database_url)
    try:
        migrations.require_head(database.engine)
    except SchemaOutOfDate as exc:
        database.dispose()
        raise CLIError(str(exc)) from None
    return database


def cmd_keys_create(args) -> int:
    from app.auth.service import issue_token

    database = _database()
    with database.write() as session:
        token = issue_token(session, args.role, label=args.label)
    database.dispose()
    print(token)
    print(f"({args.role} API key: shown only now, stored as a hash)", file=sys.stderr)
    return 0


def _node(text: str) -> dict:
    """NODE_ID:SENSOR[:POSITION[:SENSITIVITY]] -> a node of the registration body."""
    parts = text.split(":")
    if not 2 <= len(parts) <= 4:
        raise argparse.ArgumentTypeError(
            "expected NODE_ID:SENSOR[:POSITION[:SENSITIVITY]], e.g. vib-fl:accelerometer:"
            "front_left:3.77 or can:speed")
    node: dict = {"node_id": parts[0], "sensor": parts[1]}
    if len(parts) > 2 and parts[2]:
        node["position"] = parts[2]
    if len(parts) > 3:
        try:
            node["sensitivity"] = float(parts[3])
        except ValueError:
            raise argparse.ArgumentTypeError(f"sensitivity {parts[3]!r} is not a number") from None
    return node


def _parameter(text: str) -> tuple[str, float]:
    name, _, value = text.partition("=")
    try:
        return name, float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=NUMBER, got {text!r}") from None


def cmd_vehicles_add(args) -> int:
    from pydantic import ValidationError

    from app.api.errors import invalid_input
    from app.core.errors import RidewatchError
    from app.vehicles import service
    from app.vehicles.schemas import VehicleIn

    database = _database()
    try:
        vehicle = VehicleIn.model_validate({"vehicle_id": args.vehicle_id,
                                            "profile": args.profile,
                                            "parameters": dict(args.param),
                                            "nodes": args.node})
        with database.write() as session:
            created = service.register(session, vehicle)
    except ValidationError as exc:
        raise CLIError(invalid_input(exc.errors()).message) from None
    except RidewatchError as exc:
        raise CLIError(f"{exc.field}: {exc.message}" if exc.field else exc.message) from None
    finally:
        database.dispose()
    if args.json:
        print(json.dumps(created.model_dump()))
    else:
        print(created.device_token)
        print(f"(device token of {created.vehicle_id}: shown only now, stored as a hash)",
              file=sys.stderr)
    return 0


def register(subparsers) -> None:
    from model.parameters import DEFAULT_PROFILE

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
    p.set_defaults(func=cmd_db_upgrade)
    p = dbsub.add_parser("current", help="the database's revision and the code's (exit 1 if behind)")
    p.set_defaults(func=cmd_db_current)

    keys = subparsers.add_parser("keys", help="operator API keys")
    ksub = keys.add_subparsers(dest="keys_command", required=True)
    p = ksub.add_parser("create", help="create an API key and print it (once)")
    p.add_argument("--role", choices=["admin", "reader"], required=True)
    p.add_argument("--label", help="who or what the key is for")
    p.set_defaults(func=cmd_keys_create)

    vehicles = subparsers.add_parser("vehicles", help="registered vehicles")
    vsub = vehicles.add_subparsers(dest="vehicles_command", required=True)
    p = vsub.add_parser("add", help="register a vehicle and print its device token (once)")
    p.add_argument("vehicle_id")
    p.add_argument("--profile", default=DEFAULT_PROFILE)
    p.add_argument("--node", action="append", type=_node, default=[], required=True,
                   metavar="NODE_ID:SENSOR[:POSITION[:SENSITIVITY]]",
                   help="a sensor node (repeat), e.g. vib-fl:accelerometer:front_left:3.77")
    p.add_argument("--param", action="append", type=_parameter, default=[], metavar="NAME=VALUE",
                   help="a model parameter override by the spec's name (repeat), e.g. k_f=36000")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_vehicles_add)
