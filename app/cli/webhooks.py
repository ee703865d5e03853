"""`ridewatch webhooks add|list|delete|deliveries|deliver`: fault notifications to HTTP
receivers, on the configured database.

The commands call the service the admin API calls (:mod:`app.webhooks.service`), in one
transaction each. ``webhooks deliver`` runs the deliverer that ``ridewatch serve`` runs in a
thread (RIDEWATCH_WEBHOOK_IN_PROCESS=false to run it apart).
"""

from __future__ import annotations

import collections
import logging
import typing

from app.cli import run_until_stopped
from app.cli.database import CLI_ACTOR, open_database, read, settings, validated, write
from app.cli.options import JSON_LINES_HELP, JSON_OBJECT_HELP
from app.cli.output import print_result, print_table, when

#: The newest deliveries `webhooks deliveries` shows (the API pages through all).
DELIVERIES_SHOWN = 100


def cmd_webhooks_add(args) -> int:
    from app.webhooks import service
    from app.webhooks.schemas import EVENTS, WebhookIn

    webhook = validated(WebhookIn, {"url": args.url, "events": args.event or list(EVENTS),
                                    "secret": args.secret})
    with write() as session:
        created = service.create(session, webhook, settings(), CLI_ACTOR)
    print_result(args, created, str(created.webhook_id))
    return 0


def cmd_webhooks_list(args) -> int:
    from app.webhooks import service

    items = read(service.list_webhooks).items
    print_table(args, items, {"id": lambda h: h.webhook_id, "url": lambda h: h.url,
                              "events": lambda h: ",".join(h.events),
                              "created": lambda h: when(h.created_at)})
    return 0


def cmd_webhooks_delete(args) -> int:
    from app.webhooks import service

    with write() as session:
        service.delete(session, args.webhook_id)
    print_result(args, {"webhook_id": args.webhook_id, "deleted": True},
                 f"deleted webhook {args.webhook_id} and its deliveries")
    return 0


def cmd_webhooks_deliveries(args) -> int:
    from app.webhooks import service

    with write() as session:  # a read, with the service's errors (404) as one line
        items = service.deliveries(session, args.webhook_id, args.status, DELIVERIES_SHOWN,
                                   None).items
    print_table(args, items, {
        "delivery": lambda d: d.delivery_id, "event": lambda d: d.event,
        "vehicle": lambda d: d.vehicle_id, "status": lambda d: d.status,
        "attempts": lambda d: d.attempts, "created": lambda d: when(d.created_at),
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
            print_result(args, {"attempts": len(attempts), "outcomes": outcomes},
                         f"{outcomes['delivered']} delivered in {len(attempts)} attempts")
        else:
            run_until_stopped(deliverer.run_forever)
    finally:
        deliverer.close()
        database.dispose()
    return 0


def register(subparsers) -> None:
    from app.webhooks.schemas import EVENTS, DeliveryStatus

    hooks = subparsers.add_parser("webhooks", help="fault notifications to HTTP receivers")
    wsub = hooks.add_subparsers(dest="webhooks_command", required=True)
    p = wsub.add_parser("add", help="register a webhook; prints its id")
    p.add_argument("url")
    p.add_argument("--event", action="append", choices=EVENTS,
                   help="an event to send (repeat; default all)")
    p.add_argument("--secret", required=True, help="HMAC key of the signature (16+ characters)")
    p.add_argument("--json", action="store_true", help=JSON_OBJECT_HELP)
    p.set_defaults(func=cmd_webhooks_add)
    p = wsub.add_parser("list", help="registered webhooks (no secrets)")
    p.add_argument("--json", action="store_true", help=JSON_LINES_HELP)
    p.set_defaults(func=cmd_webhooks_list)
    p = wsub.add_parser("delete", help="delete a webhook and its deliveries")
    p.add_argument("webhook_id", type=int)
    p.add_argument("--json", action="store_true", help=JSON_OBJECT_HELP)
    p.set_defaults(func=cmd_webhooks_delete)
    p = wsub.add_parser("deliveries", help=f"a webhook's {DELIVERIES_SHOWN} latest deliveries")
    p.add_argument("webhook_id", type=int)
    p.add_argument("--status", choices=typing.get_args(DeliveryStatus))
    p.add_argument("--json", action="store_true", help=JSON_LINES_HELP)
    p.set_defaults(func=cmd_webhooks_deliveries)
    p = wsub.add_parser("deliver", help="run a deliverer (as `serve` does in a thread)")
    p.add_argument("--until-idle", action="store_true", help="stop when nothing is due")
    p.add_argument("--log-level", default="info")
    p.add_argument("--json", action="store_true",
                   help="with --until-idle: the attempts and their outcomes as JSON")
    p.set_defaults(func=cmd_webhooks_deliver)
