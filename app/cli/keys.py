"""`ridewatch keys create|list|revoke|rotate`: API keys and device tokens, on the configured
database.

The commands call the service the admin API calls (:mod:`app.auth.service`), so the rules, the
auth generation that tells running servers of a revocation, and the error messages are the
same. A secret is printed once, on stdout alone (so that ``$(ridewatch keys create ...)``
captures it), and never stored in clear.
"""

from __future__ import annotations

from app.cli.database import read, write
from app.cli.options import JSON_LINES_HELP, JSON_OBJECT_HELP
from app.cli.output import print_result, print_secret, print_table, when


def cmd_keys_create(args) -> int:
    from app.auth import service

    with write() as session:
        issued = service.issue(session, args.role, label=args.label)
    print_secret(args, issued, issued.token, f"{args.role} API key {issued.credential_id}")
    return 0


def cmd_keys_list(args) -> int:
    from app.auth import service

    items = read(lambda s: service.list_credentials(s, args.role, args.vehicle))
    print_table(args, items, {"id": lambda c: c.credential_id, "role": lambda c: c.role,
                              "vehicle": lambda c: c.vehicle_id or "-",
                              "created": lambda c: when(c.created_at),
                              "label": lambda c: c.label or ""})
    return 0


def cmd_keys_revoke(args) -> int:
    from app.auth import service

    with write() as session:
        revoked = service.revoke(session, args.credential_id)
    print_result(args, revoked, f"revoked {revoked.role} credential {revoked.credential_id}"
                 + (f" of {revoked.vehicle_id}" if revoked.vehicle_id else "")
                 + (f" ({revoked.label})" if revoked.label else ""))
    return 0


def cmd_keys_rotate(args) -> int:
    from app.auth import service

    with write() as session:
        issued = service.rotate(session, args.credential_id)
    print_secret(args, issued, issued.token,
                 f"replaces {issued.role} credential {args.credential_id}, revoked now; "
                 f"new credential {issued.credential_id}")
    return 0


def register(subparsers) -> None:
    keys = subparsers.add_parser("keys", help="API keys and device tokens")
    ksub = keys.add_subparsers(dest="keys_command", required=True)
    p = ksub.add_parser("create", help="create an API key and print it (once)")
    p.add_argument("--role", choices=["admin", "reader"], required=True)
    p.add_argument("--label", help="who or what the key is for")
    p.add_argument("--json", action="store_true", help=JSON_OBJECT_HELP)
    p.set_defaults(func=cmd_keys_create)
    p = ksub.add_parser("list", help="stored credentials (API keys and device tokens), no secrets")
    p.add_argument("--role", choices=["admin", "reader", "device"])
    p.add_argument("--vehicle", metavar="VEHICLE_ID", help="only this vehicle's device tokens")
    p.add_argument("--json", action="store_true", help=JSON_LINES_HELP)
    p.set_defaults(func=cmd_keys_list)
    p = ksub.add_parser("revoke", help="revoke a credential by id (see `keys list`)")
    p.add_argument("credential_id", type=int)
    p.add_argument("--json", action="store_true", help=JSON_OBJECT_HELP)
    p.set_defaults(func=cmd_keys_revoke)
    p = ksub.add_parser("rotate", help="replace a credential by a new secret, printed once; the "
                                       "old one stops working now (no grace period)")
    p.add_argument("credential_id", type=int)
    p.add_argument("--json", action="store_true", help=JSON_OBJECT_HELP)
    p.set_defaults(func=cmd_keys_rotate)
