"""`ridewatch webhooks ...` and `ridewatch vehicles silence|unsilence|event|events`:
notifications and maintenance on the configured database.

The commands call the services the admin API uses (:mod:`app.webhooks.service`,
:mod:`app.maintenance.service`), in one transaction each, so a fault resolved by ``vehicles
event`` notifies the webhooks as the API's would. ``webhooks deliver`` runs the deliverer that
``ridewatch serve`` runs in a thread (RIDEWATCH_WEBHOOK_IN_PROCESS=false to run it apart).
"""

from __future__ import annotations

import collections
import json
import logging
import signal
import threading
import typing

from app.cli.admin_commands import JSON_HELP, _print_result, _print_table, _read, _write
from app.cli.database import open_database, settings

#: Who the services record as acting from the command line.
CLI_ACTOR = "ridewatch CLI"
#: The newest deliveries `webhooks deliveries` shows (the API pages through all).
DELIVERIES_SHOWN = 100


def _when(value) -> str:
    return value.isoformat(timespec="seconds") if value else "-"


# --- webhooks ---------------------------------------------------------------------------------

def cmd_webhooks_add(args) -> int:
    from app.webhooks import service
    from app.webhooks.schemas import EVENTS, WebhookIn

    with _write() as session:
        created = service.create(session, WebhookIn.model_validate({
            "url": args.url, "events": args.event or list(EVENTS), "secret": args.secret}),
            settings(), CLI_ACTOR)
    _print_result(args, created, str(created.webhook_id))
    return 0


def cmd_webhooks_list(args) -> int:
    from app.webhooks import service

    items = _read(service.list_webhooks).items
    _print_table(args, items, {"id": lambda h: h.webhook_id, "url": lambda h: h.url,
                               "events": lambda h: ",".join(h.events),
                               "created": lambda h: _when(h.created_at)})
    return 0


def cmd_webhooks_delete(args) -> int:
    from app.webhooks import service

    with _write() as session:
        service.delete(session, args.webhook_id)
    print(json.dumps({"webhook_id": args.webhook_id, "deleted": True}) if args.json else
          f"deleted webhook {args.webhook_id} and its deliveries")
    return 0


def cmd_webhooks_deliveries(args) -> int:
    from app.webhooks import service

    with _write() as session:  # a read, with the service's errors (404) as one line
        items = service.deliveries(session, args.webhook_id, args.status, DELIVERIES_SHOWN,
                                   None).items
    _print_table(args, items, {
        "delivery": lambda d: d.delivery_id, "event": lambda d: d.event,
        "vehicle": lambda d: d.vehicle_id, "status": lambda d: d.status,
        "attempts": lambda d: d.attempts, "created": lambda d: _when(d.created_at),
        "last error": lambda d: d.last_error or ""})
    return 0


def cmd_webhooks_deliver(args) -> int:
    from app.webhooks.deliverer import Deliverer

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    database = open_database()
    deliverer = Deliverer(database, settings())
    try:
        if args.until_idle:
            attempts = deliverer.run_until_idle()
            outcomes = collections.Counter(a.outcome for a in attempts)
            print(json.dumps({"attempts": len(attempts), "outcomes": outcomes}) if args.json
                  else f"{outcomes['delivered']} delivered in {len(attempts)} attempts")
        else:
            stop = threading.Event()
            for sig in (signal.SIGINT, signal.SIGTERM):
                signal.signal(sig, lambda *_: stop.set())
            deliverer.run_forever(stop)
    finally:
        deliverer.close()
        database.dispose()
    return 0


# --- vehicles: silences and maintenance -----------------------------------------------------

def cmd_vehicles_silence(args) -> int:
    from app.webhooks import service
    from app.webhooks.schemas import SilenceIn

    with _write() as session:
        silence = service.silence(session, args.vehicle_id, SilenceIn.model_validate(
            {"until": args.until, "note": args.note}), CLI_ACTOR)
    _print_result(args, silence, f"{silence.vehicle_id} silenced until {_when(silence.until)}: "
                                 "faults are recorded, their notifications held")
    return 0


def cmd_vehicles_unsilence(args) -> int:
    from app.webhooks import service

    with _write() as session:
        service.end_silence(session, args.vehicle_id)
    print(json.dumps({"vehicle_id": args.vehicle_id, "silenced": False}) if args.json else
          f"{args.vehicle_id}: silence lifted, held notifications go out")
    return 0


def cmd_vehicles_event(args) -> int:
    from app.maintenance import service
    from app.maintenance.schemas import MaintenanceEventIn

    with _write() as session:
        event = service.record(session, args.vehicle_id, MaintenanceEventIn.model_validate(
            {"kind": args.kind, "position": args.position, "at": args.at, "note": args.note}),
            CLI_ACTOR)
    if args.json:
        print(event.model_dump_json())
    else:
        print(f"event {event.event_id}: {event.kind}"
              + (f" at {event.position}" if event.position else "")
              + f", {_when(event.at)}; faults resolved: {len(event.resolved_faults)}")
    return 0


def cmd_vehicles_events(args) -> int:
    from app.maintenance import service

    with _write() as session:
        items = service.list_events(session, args.vehicle_id).items
    _print_table(args, items, {"id": lambda e: e.event_id, "at": lambda e: _when(e.at),
                               "kind": lambda e: e.kind, "position": lambda e: e.position or "-",
                               "resolved": lambda e: len(e.resolved_faults),
                               "note": lambda e: e.note or ""})
    return 0


def register_vehicle_commands(vsub) -> None:
    """The ``vehicles`` sub-commands of this module (called where ``vehicles`` is declared)."""
    from app.maintenance.schemas import MAINTENANCE_KINDS
    from model.parameters import CORNERS

    p = vsub.add_parser("silence", help="hold a vehicle's notifications until a time "
                                        "(maintenance window); faults are still recorded")
    p.add_argument("vehicle_id")
    p.add_argument("--until", required=True, metavar="TIME",
                   help="ISO 8601 with a time zone, e.g. 2026-12-18T17:00:00Z")
    p.add_argument("--note")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_vehicles_silence)
    p = vsub.add_parser("unsilence", help="lift a vehicle's silence: held notifications go out")
    p.add_argument("vehicle_id")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_vehicles_unsilence)
    p = vsub.add_parser("event", help="record maintenance: resolves the faults it mends and "
                                      "relearns the renewed part's baseline")
    p.add_argument("vehicle_id")
    p.add_argument("--kind", required=True, choices=MAINTENANCE_KINDS)
    p.add_argument("--position", choices=CORNERS)
    p.add_argument("--at", metavar="TIME", help="when (ISO 8601 with a time zone; default now)")
    p.add_argument("--note")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_vehicles_event)
    p = vsub.add_parser("events", help="a vehicle's maintenance events")
    p.add_argument("vehicle_id")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.set_defaults(func=cmd_vehicles_events)


def register(subparsers) -> None:
    from app.webhooks.schemas import EVENTS, DeliveryStatus

    hooks = subparsers.add_parser("webhooks", help="fault notifications to HTTP receivers")
    wsub = hooks.add_subparsers(dest="webhooks_command", required=True)
    p = wsub.add_parser("add", help="register a webhook; prints its id")
    p.add_argument("url")
    p.add_argument("--event", action="append", choices=EVENTS,
                   help="an event to send (repeat; default all)")
    p.add_argument("--secret", required=True, help="HMAC key of the signature (16+ characters)")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_webhooks_add)
    p = wsub.add_parser("list", help="registered webhooks (no secrets)")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.set_defaults(func=cmd_webhooks_list)
    p = wsub.add_parser("delete", help="delete a webhook and its deliveries")
    p.add_argument("webhook_id", type=int)
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_webhooks_delete)
    p = wsub.add_parser("deliveries", help=f"a webhook's {DELIVERIES_SHOWN} latest deliveries")
    p.add_argument("webhook_id", type=int)
    p.add_argument("--status", choices=typing.get_args(DeliveryStatus))
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.set_defaults(func=cmd_webhooks_deliveries)
    p = wsub.add_parser("deliver", help="run a deliverer (as `serve` does in a thread)")
    p.add_argument("--until-idle", action="store_true", help="stop when nothing is due")
    p.add_argument("--log-level", default="info")
    p.add_argument("--json", action="store_true",
                   help="with --until-idle: the attempts and their outcomes as JSON")
    p.set_defaults(func=cmd_webhooks_deliver)
