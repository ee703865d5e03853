"""`ridewatch keys|vehicles`: credentials and registered vehicles, on the configured database.

The commands call the same services as the admin API (:mod:`app.auth.service`,
:mod:`app.vehicles.service`), so the rules, the auth generation that tells running servers
of a revocation, and the error messages are the same. A secret is printed once, on stdout
alone (so that ``$(ridewatch keys create ...)`` captures it), and never stored in clear.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
from collections.abc import Callable, Iterator

from pydantic import BaseModel

from app.cli import CLIError
from app.cli.database import open_database


@contextlib.contextmanager
def _write() -> Iterator:
    """A write transaction on the configured database; the service's errors as one line."""
    from pydantic import ValidationError

    from app.api.errors import invalid_input
    from app.core.errors import RidewatchError

    database = open_database()
    try:
        with database.write() as session:
            yield session
    except ValidationError as exc:
        raise CLIError(invalid_input(exc.errors()).message) from None
    except RidewatchError as exc:
        raise CLIError(f"{exc.field}: {exc.message}" if exc.field else exc.message) from None
    finally:
        database.dispose()


def _read(query: Callable):
    database = open_database()
    try:
        with database.read() as session:
            return query(session)
    finally:
        database.dispose()


def _print_secret(args, issued, what: str) -> None:
    """The secret alone on stdout (or, with --json, the issued credential as JSON)."""
    if args.json:
        print(issued.model_dump_json())
        return
    print(issued.token)
    print(f"({what} {issued.credential_id}: shown only now, stored as a hash)", file=sys.stderr)


def _print_result(args, item: BaseModel, text: str) -> None:
    """``item`` as JSON (--json) or ``text``."""
    print(item.model_dump_json() if args.json else text)


def _print_table(args, items: list[BaseModel], columns: dict[str, Callable]) -> None:
    """``items`` as JSON lines (--json) or an aligned table of ``columns``."""
    if args.json:
        for item in items:
            print(item.model_dump_json())
        return
    rows = [list(columns)] + [[str(show(item)) for show in columns.values()] for item in items]
    widths = [max(len(row[i]) for row in rows) for i in range(len(columns))]
    for row in rows:
        print("  ".join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip())


# --- keys ---------------------------------------------------------------------------------

def cmd_keys_create(args) -> int:
    from app.auth import service

    with _write() as session:
        issued = service.issue(session, args.role, label=args.label)
    _print_secret(args, issued, f"{args.role} API key")
    return 0


def cmd_keys_list(args) -> int:
    from app.auth import service

    items = _read(lambda s: service.list_credentials(s, args.role, args.vehicle))
    _print_table(args, items, {"id": lambda c: c.credential_id, "role": lambda c: c.role,
                               "vehicle": lambda c: c.vehicle_id or "-",
                               "created": lambda c: c.created_at.isoformat(timespec="seconds"),
                               "label": lambda c: c.label or ""})
    return 0


def cmd_keys_revoke(args) -> int:
    from app.auth import service

    with _write() as session:
        revoked = service.revoke(session, args.credential_id)
    _print_result(args, revoked, f"revoked {revoked.role} credential {revoked.credential_id}"
                  + (f" of {revoked.vehicle_id}" if revoked.vehicle_id else "")
                  + (f" ({revoked.label})" if revoked.label else ""))
    return 0


def cmd_keys_rotate(args) -> int:
    from app.auth import service

    with _write() as session:
        issued = service.rotate(session, args.credential_id)
    _print_secret(args, issued, f"replaces {issued.role} credential {args.credential_id}, "
                                "revoked now; new credential")
    return 0


# --- vehicles -----------------------------------------------------------------------------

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
        node["sensitivity"] = _number(parts[3], "sensitivity")
    return node


def _number(text: str, what: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} {text!r} is not a number") from None


def _assignment(text: str) -> tuple[str, float]:
    """NAME=NUMBER."""
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=NUMBER, got {text!r}")
    return name, _number(value, name)


def cmd_vehicles_add(args) -> int:
    from app.vehicles import service
    from app.vehicles.schemas import VehicleIn

    with _write() as session:
        created = service.register(session, VehicleIn.model_validate({
            "vehicle_id": args.vehicle_id, "profile": args.profile,
            "parameters": dict(args.param), "nodes": args.node}))
    if args.json:
        print(json.dumps(created.model_dump()))
    else:
        print(created.device_token)
        print(f"(device token of {created.vehicle_id}: shown only now, stored as a hash)",
              file=sys.stderr)
    return 0


def cmd_vehicles_list(args) -> int:
    from app.vehicles import service

    items = _read(service.list_vehicles).items
    _print_table(args, items, {
        "vehicle": lambda v: v.vehicle_id, "profile": lambda v: v.profile,
        "registered": lambda v: v.registered_at.isoformat(timespec="seconds"),
        "decommissioned": lambda v: (v.decommissioned_at.isoformat(timespec="seconds")
                                     if v.decommissioned_at else "-")})
    return 0


def cmd_vehicles_update(args) -> int:
    from app.vehicles import service
    from app.vehicles.schemas import VehicleUpdate

    changes = {"profile": args.profile,
               "parameters": dict(args.param) if args.param or args.no_params else None,
               "nodes": [{"node_id": n, "sensitivity": s} for n, s in args.sensitivity] or None}
    if all(v is None for v in changes.values()):
        raise CLIError("nothing to change: give --profile, --param, --no-params or --sensitivity")
    with _write() as session:
        vehicle = service.update(session, args.vehicle_id, VehicleUpdate.model_validate(changes))
    _print_result(args, vehicle, vehicle.model_dump_json(indent=2))
    return 0


def cmd_vehicles_decommission(args) -> int:
    from app.vehicles import service

    with _write() as session:
        vehicle = service.decommission(session, args.vehicle_id)
    _print_result(args, vehicle, f"{vehicle.vehicle_id} decommissioned at "
                  f"{vehicle.decommissioned_at.isoformat(timespec='seconds')}: its uploads are "
                  f"refused, its {vehicle.batches.count} batches kept")
    return 0


def cmd_vehicles_token(args) -> int:
    from app.vehicles import service

    with _write() as session:
        issued = service.issue_device_token(session, args.vehicle_id)
    _print_secret(args, issued, f"further device token of {args.vehicle_id}, credential")
    return 0


JSON_HELP = "the result as one JSON object"


def register(subparsers) -> None:
    from app.cli import notification_commands
    from model.parameters import DEFAULT_PROFILE

    keys = subparsers.add_parser("keys", help="API keys and device tokens")
    ksub = keys.add_subparsers(dest="keys_command", required=True)
    p = ksub.add_parser("create", help="create an API key and print it (once)")
    p.add_argument("--role", choices=["admin", "reader"], required=True)
    p.add_argument("--label", help="who or what the key is for")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_keys_create)
    p = ksub.add_parser("list", help="stored credentials (API keys and device tokens), no secrets")
    p.add_argument("--role", choices=["admin", "reader", "device"])
    p.add_argument("--vehicle", metavar="VEHICLE_ID", help="only this vehicle's device tokens")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.set_defaults(func=cmd_keys_list)
    p = ksub.add_parser("revoke", help="revoke a credential by id (see `keys list`)")
    p.add_argument("credential_id", type=int)
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_keys_revoke)
    p = ksub.add_parser("rotate", help="replace a credential by a new secret, printed once; the "
                                       "old one stops working now (no grace period)")
    p.add_argument("credential_id", type=int)
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_keys_rotate)

    vehicles = subparsers.add_parser("vehicles", help="registered vehicles")
    vsub = vehicles.add_subparsers(dest="vehicles_command", required=True)
    p = vsub.add_parser("add", help="register a vehicle and print its device token (once)")
    p.add_argument("vehicle_id")
    p.add_argument("--profile", default=DEFAULT_PROFILE)
    p.add_argument("--node", action="append", type=_node, default=[], required=True,
                   metavar="NODE_ID:SENSOR[:POSITION[:SENSITIVITY]]",
                   help="a sensor node (repeat), e.g. vib-fl:accelerometer:front_left:3.77")
    p.add_argument("--param", action="append", type=_assignment, default=[],
                   metavar="NAME=VALUE",
                   help="a model parameter override by the spec's name (repeat), e.g. k_f=36000")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_vehicles_add)
    p = vsub.add_parser("list", help="registered vehicles, decommissioned ones included")
    p.add_argument("--json", action="store_true", help="one JSON object per line")
    p.set_defaults(func=cmd_vehicles_list)
    p = vsub.add_parser("update", help="change the profile, the overrides or a calibration")
    p.add_argument("vehicle_id")
    p.add_argument("--profile")
    p.add_argument("--param", action="append", type=_assignment, default=[],
                   metavar="NAME=VALUE", help="the overrides (repeat): replace the stored ones")
    p.add_argument("--no-params", action="store_true", help="remove every override")
    p.add_argument("--sensitivity", action="append", type=_assignment, default=[],
                   metavar="NODE_ID=VALUE", help="a node's new sensitivity (repeat)")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_vehicles_update)
    p = vsub.add_parser("decommission", help="take a vehicle out of service: uploads refused, "
                                             "data kept")
    p.add_argument("vehicle_id")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_vehicles_decommission)
    p = vsub.add_parser("token", help="issue a further device token and print it (once)")
    p.add_argument("vehicle_id")
    p.add_argument("--json", action="store_true", help=JSON_HELP)
    p.set_defaults(func=cmd_vehicles_token)
    notification_commands.register_vehicle_commands(vsub)
