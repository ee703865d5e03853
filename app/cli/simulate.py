"""`ridewatch simulate bump|drive`: one crossing of a bump on the model, or simulated vehicles
posting to a running service as gateways do."""

from __future__ import annotations

from app.cli import CLIError
from app.cli.options import NODE_RATE_HZ, aware_time, bounded
from app.cli.output import print_result
from app.cli.physics import (
    add_bump_options,
    add_nonlinear_options,
    add_tyre_contact_option,
    add_vehicle_options,
    nonlinear_options,
    nonlinear_payload,
    print_figures,
    road_bump,
    tyre_damped,
    vehicle_parameters,
)

#: A seat lies on the body: within 5 m of its CG either way.
SEAT_OFFSET_M = bounded(-5.0, 5.0, "m", low_open=False)
#: The contract's range of a batch's duration; ISO 8608's waviness.
BATCH_S = bounded(0.5, 60.0, "s", low_open=False)
WAVINESS = bounded(1.0, 4.0, low_open=False)


def cmd_simulate_bump(args) -> int:
    from model.metrics import Seat
    from model.study import bump_metrics, simulate_bump
    params, nonlinear = tyre_damped(args, vehicle_parameters(args)), nonlinear_options(args)
    bump = road_bump(args)
    sim = simulate_bump(params, bump, args.speed_kmh, fs_hz=args.fs_hz,
                        tyre_contact=args.tyre_contact, nonlinear=nonlinear)
    seat = None if args.seat_x_m is None and args.seat_y_m is None else Seat(
        args.seat_x_m or 0.0, args.seat_y_m or 0.0, "seat")
    m = bump_metrics(sim, seat).as_dict()
    payload = {"bump": {"height_m": bump.height_m, "length_m": bump.length_m, "shape": args.shape},
               "speed_kmh": args.speed_kmh,
               **nonlinear_payload(args.tyre_contact, params.c_t[0], nonlinear), **m}
    if args.plot:
        from app.tools.figures import plot_bump_response
        plot_bump_response(sim, f"{bump.length_m} m x {bump.height_m * 1e3:.0f} mm {args.shape} "
                                f"bump at {args.speed_kmh:g} km/h", args.plot)
    lifted = [c for c, v in m["lift_off"].items() if v]
    seat = m["comfort_seat"]
    text = ("peak wheel deflection [mm]: "
            + ", ".join(f"{c} {1e3 * v:.1f}" for c, v in m["wheel_deflection_peak_m"].items())
            + "\npeak suspension travel [mm]: "
            + ", ".join(f"{c} {1e3 * v:.1f}" for c, v in m["suspension_travel_peak_m"].items())
            + f"\nRMS body acceleration over {m['rms_window_s']:.1f} s: "
              f"{m['body_acceleration_rms_ms2']:.3f} m/s^2 (W_k "
              f"{m['body_acceleration_wk_rms_ms2']:.3f} m/s^2: {m['comfort']})"
            + f"\nat the seat ({seat['seat']}, x {seat['x_m']:+.2f} m, y {seat['y_m']:+.2f} m from"
              f" the CG): W_k RMS {seat['wk_rms_ms2']:.3f} m/s^2 ({seat['comfort']})"
            + "".join(f"\nISO 2631-1 at the {where}: MTVV {c['wk_mtvv_ms2']:.3f} m/s^2, VDV "
                      f"{c['wk_vdv_ms175']:.3f} m/s^1.75, MTVV/a_w {c['mtvv_ratio']:.2f} "
                      f"(limit 1.5),"
                      f" VDV/(a_w T^1/4) {c['vdv_ratio']:.2f} (limit 1.75): "
                      + ("additional methods are required" if c["additional_methods_required"]
                         else "the basic method is enough")
                      for where, c in (("CG", m["comfort_cg"]), ("seat", seat)))
            + f"\nlift-off: {', '.join(lifted) if lifted else 'none'}")
    print_figures(args, payload, text)
    return 0


def _knots(text: str, what: str) -> list[tuple[float, str]]:
    """``V`` or ``V@MIN,V@MIN,...`` -> [(minute, V), ...] (a bare value holds from minute 0)."""
    out = []
    for part in text.split(","):
        value, _, minute = part.partition("@")
        try:
            out.append((float(minute or 0.0), value.strip()))
        except ValueError:
            raise CLIError(f"{what} {text!r}: expected VALUE or VALUE@MINUTE,...") from None
    return sorted(out)


def drive_spec(args, seed: int):
    """The :class:`app.tools.gateway_sim.DriveSpec` of ``simulate drive``'s options."""
    from app.tools.gateway_sim import DriveSpec, FaultEvent

    try:
        speeds = tuple((m, float(v)) for m, v in _knots(args.speed_kmh, "--speed-kmh"))
        roads = tuple((m, c.upper(), args.waviness)
                      for m, c in _knots(args.road_class, "--road-class"))
        payloads = tuple((m, float(v))
                         for p in args.payload_kg for m, v in _knots(p, "--payload-kg"))
        faults = tuple(FaultEvent.parse(f) for f in args.fault)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    if any(c not in "ABCDEFGH" or len(c) != 1 for _, c, _ in roads):
        raise CLIError(f"--road-class {args.road_class!r}: ISO 8608 classes A-H")
    return DriveSpec(minutes=args.minutes, speed_knots=speeds, roads=roads, payloads=payloads,
                     faults=faults, rate_hz=args.rate_hz, seed=seed, noise_scale=args.noise_scale,
                     tyre_contact=args.tyre_contact, nonlinear=nonlinear_options(args),
                     tyre_damping_ns_per_m=args.tyre_damping_ns_per_m)


def cmd_simulate_drive(args) -> int:
    import datetime as dt

    import httpx

    from app.tools.gateway_sim import (
        GatewayError,
        UploadStats,
        register_vehicle,
        simulate,
        upload_stream,
    )

    if bool(args.token) == bool(args.register):
        raise CLIError("give either --token (a registered vehicle's device token, with "
                       "--vehicle-id) or --register ADMIN_KEY")
    if args.token and (not args.vehicle_id or args.vehicles != 1):
        raise CLIError("--token uploads one vehicle: give its --vehicle-id (and --vehicles 1)")
    started = args.start or (dt.datetime.now(dt.UTC).replace(microsecond=0)
                             - dt.timedelta(minutes=args.minutes))
    with httpx.Client(base_url=args.url, timeout=60.0) as client:
        for v in range(args.vehicles):
            spec = drive_spec(args, args.seed + v)
            vehicle_id = args.vehicle_id or f"sim-{started:%Y%m%d%H%M}-{args.seed}"
            vehicle_id += f"-{v + 1:03d}" if args.vehicles > 1 else ""
            try:
                token = args.token or register_vehicle(client, args.register, vehicle_id)
                stream = simulate(spec)
                stats = upload_stream(client, token, stream, vehicle_id, started,
                                      gateway_id=f"gw-{vehicle_id}", batch_s=args.batch_s,
                                      first_sequence=args.first_sequence,
                                      stats=UploadStats(), max_attempts=args.max_attempts)
            except (GatewayError, httpx.TransportError) as exc:
                raise CLIError(str(exc)) from None
            lifted = {c: s for c, s in stream.lift_off_s.items() if s > 0}
            print_result(args, {
                "vehicle_id": vehicle_id, "minutes": spec.minutes, "rate_hz": spec.rate_hz,
                "stored": stats.stored, "duplicate": stats.duplicate, "retries": stats.retries,
                "retry_causes": dict(stats.retry_causes),
                "device_token": token if args.register else None,
                **nonlinear_payload(spec.tyre_contact, spec.vehicle().c_t[0],
                                    spec.nonlinear),
                "lift_off_s": dict(stream.lift_off_s)},
                f"{vehicle_id}: {spec.minutes:g} min at {spec.rate_hz:g} Hz, {stats.stored} "
                f"batches stored, {stats.duplicate} duplicates, {stats.retries} retries "
                f"{stats.retry_causes or ''}".rstrip()
                + (f"; lift-off {', '.join(f'{c} {s:.2f} s' for c, s in lifted.items())}"
                   if lifted else "")
                + (f"; device token {token}" if args.register else ""))
    return 0


def register(subparsers) -> None:
    sim = subparsers.add_parser("simulate", help="time simulation")
    ssub = sim.add_subparsers(dest="simulate_command", required=True)
    p = ssub.add_parser("bump", help="one crossing of a full-width speed bump")
    add_vehicle_options(p)
    add_bump_options(p)
    add_nonlinear_options(p)
    p.add_argument("--seat-x-m", type=SEAT_OFFSET_M,
                   help="comfort seat forward of the CG, m (default: the driver's, 1.4 m behind "
                        "the front axle)")
    p.add_argument("--seat-y-m", type=SEAT_OFFSET_M,
                   help="comfort seat left of the centre line, m (default: the driver's of a "
                        "right-hand-drive car, -0.37)")
    p.set_defaults(func=cmd_simulate_bump)
    p = ssub.add_parser(
        "drive", help="simulated vehicles posting to a running service as gateways do")
    p.add_argument("--url", default="http://127.0.0.1:8000", help="service base URL")
    p.add_argument("--token", help="device token of a registered vehicle (with --vehicle-id)")
    p.add_argument("--register", metavar="ADMIN_KEY",
                   help="register new vehicles with this admin key first")
    p.add_argument("--vehicle-id", help="vehicle id (default sim-<start>-<seed>[-NNN])")
    p.add_argument("--vehicles", type=bounded(0, 100_000, integer=True), default=1,
                   help="vehicles, one after the other (seeds --seed, --seed + 1, ...)")
    p.add_argument("--minutes", type=bounded(0.0, 7 * 24 * 60.0, "min"), default=15.0,
                   help="minutes of driving")
    p.add_argument("--speed-kmh", default="60", help="km/h, or a profile KMH@MIN,... "
                                                      "(linear between; 0 = stopped)")
    p.add_argument("--road-class", default="C", help="ISO 8608 class, or CLASS@MIN,...")
    p.add_argument("--waviness", type=WAVINESS, default=2.0, help="ISO 8608 w, [1, 4]")
    p.add_argument("--payload-kg", action="append", default=[],
                   help="KG@MIN: payload carried from that minute (repeatable)")
    p.add_argument("--fault", action="append", default=[],
                   help="KIND:SIZE@MINUTE[:POSITION], KIND tyre (pressure drop %%), damper or "
                        "spring (loss %%); e.g. tyre:35@11 (repeatable)")
    p.add_argument("--rate-hz", type=NODE_RATE_HZ, default=1000.0,
                   help="accelerometer and DTPS rate, [100, 10000]")
    p.add_argument("--noise-scale", type=bounded(0.0, 100.0, low_open=False), default=1.0,
                   help="sensor noise x the spec's, [0, 100]")
    add_tyre_contact_option(p)
    add_nonlinear_options(p)
    p.add_argument("--batch-s", type=BATCH_S, default=10.0,
                   help="seconds of data per batch, [0.5, 60]")
    p.add_argument("--first-sequence", type=bounded(0, 2**62, low_open=False, integer=True),
                   default=1)
    p.add_argument("--max-attempts", type=bounded(0, 1000, integer=True), default=8,
                   help="attempts per batch")
    p.add_argument("--start", type=aware_time,
                   help="data time of the first sample (RFC 3339; default: now minus --minutes)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="one JSON object per vehicle, a line each")
    p.set_defaults(func=cmd_simulate_drive)
