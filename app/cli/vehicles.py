"""`ridewatch vehicles ...`: registered vehicles on the configured database: their lifecycle
(add, list, update, decommission, token), their calibration (calibrate, calibrations,
retire-calibration), their notifications' silences (silence, unsilence) and their maintenance
(event, events).

The commands call the services the admin API calls (:mod:`app.vehicles.service`,
:mod:`app.vehicles.reference`, :mod:`app.vehicles.calibrations`, :mod:`app.webhooks.service`,
:mod:`app.maintenance.service`),
in one transaction each, so the
rules and the messages are the API's, and a fault resolved by ``vehicles event`` notifies the
webhooks as the API's would. A device token is printed once, on stdout alone.
"""

from __future__ import annotations

import argparse

from app.cli import CLIError
from app.cli.database import CLI_ACTOR, opened, read, validated, write
from app.cli.options import JSON_LINES_HELP, JSON_OBJECT_HELP, assignment, number
from app.cli.output import print_result, print_secret, print_table, when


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
        node["sensitivity"] = number(parts[3], "sensitivity")
    return node


# --- lifecycle ------------------------------------------------------------------------------

def cmd_vehicles_add(args) -> int:
    from app.vehicles import service
    from app.vehicles.schemas import VehicleIn

    vehicle = validated(VehicleIn, {"vehicle_id": args.vehicle_id, "profile": args.profile,
                                    "parameters": dict(args.param), "nodes": args.node})
    with write() as session:
        created = service.register(session, vehicle)
    print_secret(args, created, created.device_token, f"device token of {created.vehicle_id}")
    return 0


def cmd_vehicles_list(args) -> int:
    from app.vehicles import service

    items = read(service.list_vehicles).items
    print_table(args, items, {"vehicle": lambda v: v.vehicle_id, "profile": lambda v: v.profile,
                              "registered": lambda v: when(v.registered_at),
                              "decommissioned": lambda v: when(v.decommissioned_at)})
    return 0


def cmd_vehicles_update(args) -> int:
    from app.vehicles import reference
    from app.vehicles.schemas import VehicleUpdate

    changes = {"profile": args.profile,
               "parameters": dict(args.param) if args.param or args.no_params else None,
               "nodes": [{"node_id": n, "sensitivity": s} for n, s in args.sensitivity] or None}
    if all(v is None for v in changes.values()):
        raise CLIError("nothing to change: give --profile, --param, --no-params or --sensitivity")
    update = validated(VehicleUpdate, changes)
    with write() as session:
        vehicle = reference.update(session, args.vehicle_id, update)
    print_result(args, vehicle, vehicle.model_dump_json(indent=2))
    return 0


def cmd_vehicles_decommission(args) -> int:
    from app.vehicles import service

    with write() as session:
        vehicle = service.decommission(session, args.vehicle_id)
    print_result(args, vehicle, f"{vehicle.vehicle_id} decommissioned at "
                 f"{when(vehicle.decommissioned_at)}: its uploads are refused, its "
                 f"{vehicle.batches.count} batches kept")
    return 0


def cmd_vehicles_token(args) -> int:
    from app.vehicles import service

    with write() as session:
        issued = service.issue_device_token(session, args.vehicle_id)
    print_secret(args, issued, issued.token, f"further device token of {args.vehicle_id}, "
                                             f"credential {issued.credential_id}")
    return 0


# --- calibration ---------------------------------------------------------------------------

def cmd_vehicles_calibrate(args) -> int:
    from app.vehicles import calibrations
    from app.vehicles.schemas import CalibrationIn

    span = validated(CalibrationIn, {"since": args.since, "until": args.until})
    with opened() as database:
        calibration = calibrations.calibrate(database, args.vehicle_id, span, CLI_ACTOR)
    print_result(args, calibration, _calibration_text(calibration))
    return 0


def cmd_vehicles_retire_calibration(args) -> int:
    from app.vehicles import calibrations

    with opened() as database:
        retirement = calibrations.retire(database, args.vehicle_id, args.version, CLI_ACTOR)
    print_result(args, retirement, _calibration_text(retirement))
    return 0


def _calibration_text(c) -> str:
    """A calibration as lines: version and span, then each fitted value against its reference,
    its 95 % interval and the allowance for what stays at the prior, then its warnings; a
    retirement as what it retired and the values in force again."""
    if c.retires is not None:
        restored = ", ".join(f"{n} {v:.6g}" for n, v in c.parameters.items())
        return (f"{c.vehicle_id} calibration {c.version} retires calibration {c.retires}: in "
                f"force again {restored or 'the profile and the registered overrides'}")
    lines = [f"{c.vehicle_id} calibration {c.version}: {c.windows} windows at "
             f"{', '.join(c.positions)}, {when(c.data_from)} to {when(c.data_until)}"]
    for name, p in c.result.items():
        if p.source == "fitted":
            lines.append(f"  {name:6} {p.value:12.6g} (was {p.reference:.6g}; 95 % "
                         f"{p.ci_low:.6g}-{p.ci_high:.6g}; pooled {100 * p.statistical_std:.1f} "
                         f"%, held at the prior {100 * p.held_allowance:.1f} %)")
    priors = sum(p.source == "prior" for p in c.result.values())
    lines.append(f"  the {priors} other parameters stay at the prior, with the class's range")
    if c.wheelbase is not None:
        w = c.wheelbase
        lines.append(f"  wheelbase from the rear wheels' delay {w.value_m:.3f} m (95 % "
                     f"{w.ci_low_m:.3f}-{w.ci_high_m:.3f}; the parameters' {w.reference_m:.3f}; "
                     f"{w.windows} windows), reported, not applied")
    lines += [f"  warning: {w.message}" for w in c.warnings]
    return "\n".join(lines)


def cmd_vehicles_calibrations(args) -> int:
    from app.vehicles import calibrations

    if args.version is not None:
        found = read(lambda session: calibrations.get(session, args.vehicle_id, args.version))
        print_result(args, found, _calibration_text(found))
        return 0
    items = read(lambda session: calibrations.list_calibrations(session, args.vehicle_id)).items
    print_table(args, items, {"version": lambda c: c.version,
                              "created": lambda c: when(c.created_at),
                              "retires": lambda c: c.retires,
                              "windows": lambda c: c.windows,
                              "corners": lambda c: ",".join(c.positions),
                              "from": lambda c: when(c.data_from),
                              "until": lambda c: when(c.data_until),
                              "warnings": lambda c: len(c.warnings)})
    return 0


# --- silences and maintenance ---------------------------------------------------------------

def cmd_vehicles_silence(args) -> int:
    from app.webhooks import service
    from app.webhooks.schemas import SilenceIn

    silence_in = validated(SilenceIn, {"until": args.until, "note": args.note})
    with write() as session:
        silence = service.silence(session, args.vehicle_id, silence_in, CLI_ACTOR)
    print_result(args, silence, f"{silence.vehicle_id} silenced until {when(silence.until)}: "
                                "faults are recorded, their notifications held")
    return 0


def cmd_vehicles_unsilence(args) -> int:
    from app.webhooks import service

    with write() as session:
        service.end_silence(session, args.vehicle_id)
    print_result(args, {"vehicle_id": args.vehicle_id, "silenced": False},
                 f"{args.vehicle_id}: silence lifted, held notifications go out")
    return 0


def cmd_vehicles_event(args) -> int:
    from app.maintenance import service
    from app.maintenance.schemas import MaintenanceEventIn

    event_in = validated(MaintenanceEventIn, {"kind": args.kind, "position": args.position,
                                              "at": args.at, "note": args.note})
    with write() as session:
        event = service.record(session, args.vehicle_id, event_in, CLI_ACTOR)
    print_result(args, event, f"event {event.event_id}: {event.kind}"
                 + (f" at {event.position}" if event.position else "")
                 + f", {when(event.at)}; faults resolved: {len(event.resolved_faults)}")
    return 0


def cmd_vehicles_events(args) -> int:
    from app.maintenance import service

    with write() as session:  # a read, with the service's errors (404) as one line
        items = service.list_events(session, args.vehicle_id).items
    print_table(args, items, {"id": lambda e: e.event_id, "at": lambda e: when(e.at),
                              "kind": lambda e: e.kind, "position": lambda e: e.position or "-",
                              "resolved": lambda e: len(e.resolved_faults),
                              "note": lambda e: e.note or ""})
    return 0


def register(subparsers) -> None:
    from app.maintenance.schemas import MAINTENANCE_KINDS
    from model.parameters import CORNERS, DEFAULT_PROFILE

    vehicles = subparsers.add_parser("vehicles", help="registered vehicles")
    vsub = vehicles.add_subparsers(dest="vehicles_command", required=True)
    p = vsub.add_parser("add", help="register a vehicle and print its device token (once)")
    p.add_argument("vehicle_id")
    p.add_argument("--profile", default=DEFAULT_PROFILE)
    p.add_argument("--node", action="append", type=_node, default=[], required=True,
                   metavar="NODE_ID:SENSOR[:POSITION[:SENSITIVITY]]",
                   help="a sensor node (repeat), e.g. vib-fl:accelerometer:front_left:3.77")
    p.add_argument("--param", action="append", type=assignment, default=[],
                   metavar="NAME=VALUE",
                   help="a model parameter override by the spec's name (repeat), e.g. k_f=36000")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_vehicles_add)
    p = vsub.add_parser("list", help="registered vehicles, decommissioned ones included")
    p.add_argument("--json", action="store_true", help=JSON_LINES_HELP)
    p.set_defaults(func=cmd_vehicles_list)
    p = vsub.add_parser("update", help="change the profile, the overrides or a calibration")
    p.add_argument("vehicle_id")
    p.add_argument("--profile")
    p.add_argument("--param", action="append", type=assignment, default=[],
                   metavar="NAME=VALUE", help="the overrides (repeat): replace the stored ones")
    p.add_argument("--no-params", action="store_true", help="remove every override")
    p.add_argument("--sensitivity", action="append", type=assignment, default=[],
                   metavar="NODE_ID=VALUE", help="a node's new sensitivity (repeat)")
    p.add_argument("--json", action="store_true", help=JSON_OBJECT_HELP)
    p.set_defaults(func=cmd_vehicles_update)
    p = vsub.add_parser("decommission", help="take a vehicle out of service: uploads refused, "
                                             "data kept")
    p.add_argument("vehicle_id")
    p.add_argument("--json", action="store_true", help=JSON_OBJECT_HELP)
    p.set_defaults(func=cmd_vehicles_decommission)
    p = vsub.add_parser("token", help="issue a further device token and print it (once)")
    p.add_argument("vehicle_id")
    p.add_argument("--json", action="store_true", help=JSON_OBJECT_HELP)
    p.set_defaults(func=cmd_vehicles_token)

    p = vsub.add_parser("calibrate", help="fit the parameters the nodes observe from the "
                                          "vehicle's windows and store them as its next "
                                          "calibrated profile version")
    p.add_argument("vehicle_id")
    p.add_argument("--from", dest="since", metavar="TIME",
                   help="windows starting at or after (ISO 8601 with a time zone)")
    p.add_argument("--until", metavar="TIME", help="windows ending at or before")
    p.add_argument("--json", action="store_true", help=JSON_OBJECT_HELP)
    p.set_defaults(func=cmd_vehicles_calibrate)
    p = vsub.add_parser("calibrations", help="a vehicle's calibrations, latest first, or one")
    p.add_argument("vehicle_id")
    p.add_argument("--version", type=int, help="one calibration, with its whole result")
    p.add_argument("--json", action="store_true",
                   help=f"{JSON_LINES_HELP}; with --version {JSON_OBJECT_HELP}")
    p.set_defaults(func=cmd_vehicles_calibrations)
    p = vsub.add_parser("retire-calibration",
                        help="retire the calibration in force: the values before it apply "
                             "again (stored as the next version; nothing is deleted)")
    p.add_argument("vehicle_id")
    p.add_argument("version", type=int, help="the version in force")
    p.add_argument("--json", action="store_true", help=JSON_OBJECT_HELP)
    p.set_defaults(func=cmd_vehicles_retire_calibration)

    p = vsub.add_parser("silence", help="hold a vehicle's notifications until a time "
                                        "(maintenance window); faults are still recorded")
    p.add_argument("vehicle_id")
    p.add_argument("--until", required=True, metavar="TIME",
                   help="ISO 8601 with a time zone, e.g. 2026-12-18T17:00:00Z")
    p.add_argument("--note")
    p.add_argument("--json", action="store_true", help=JSON_OBJECT_HELP)
    p.set_defaults(func=cmd_vehicles_silence)
    p = vsub.add_parser("unsilence", help="lift a vehicle's silence: held notifications go out")
    p.add_argument("vehicle_id")
    p.add_argument("--json", action="store_true", help=JSON_OBJECT_HELP)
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
    p.add_argument("--json", action="store_true", help=JSON_LINES_HELP)
    p.set_defaults(func=cmd_vehicles_events)
