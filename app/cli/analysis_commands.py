"""`ridewatch worker|demo|simulate drive`: the analysis worker, the end-to-end demo, simulated
gateways posting to a running service."""

from __future__ import annotations

import json
import logging
import signal
import sys
import threading

from app.cli import CLIError
from app.cli.options import bounded, output_file

#: The contract's ranges for a node's rate and a batch's duration; ISO 8608's waviness.
NODE_RATE_HZ = bounded(100.0, 10_000.0, "Hz", low_open=False)
BATCH_S = bounded(0.5, 60.0, "s", low_open=False)
WAVINESS = bounded(1.0, 4.0, low_open=False)


def cmd_worker(args) -> int:
    from app.analysis.config import WorkerSettings
    from app.analysis.worker import AnalysisWorker
    from app.cli.database import open_database

    logging.basicConfig(level=args.log_level.upper(), format="%(asctime)s %(name)s %(message)s")
    database = open_database()
    worker = AnalysisWorker(database, WorkerSettings())
    if args.until_idle:
        outcomes = worker.run_until_idle()
        windows = sum(o.windows for o in outcomes)
        print(json.dumps({"windows": windows, "steps": len(outcomes)}) if args.json else
              f"{windows} windows analysed in {len(outcomes)} steps")
    else:
        stop = threading.Event()
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        worker.run_forever(stop)
    database.dispose()
    return 0


def cmd_demo(args) -> int:
    from app.tools.demo import run_demo
    from app.cli.database import database_url, open_engine

    url = database_url(args.database)
    open_engine(url).dispose()  # a bad URL or an unreachable server in one line, before the run
    result = run_demo(url, minutes=args.minutes, fault=args.fault, size_pct=args.size_pct,
                      onset_min=min(11.0, args.minutes - 1), rate_hz=args.rate_hz,
                      seed=args.seed, figure=args.figure,
                      say=(lambda line: print(line, file=sys.stderr)) if args.json else print)
    if args.json:
        print(json.dumps(result))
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
        roads = tuple((m, c.upper(), args.waviness) for m, c in _knots(args.road_class, "--road-class"))
        payloads = tuple((m, float(v)) for p in args.payload_kg for m, v in _knots(p, "--payload-kg"))
        faults = tuple(FaultEvent.parse(f) for f in args.fault)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    if any(c not in "ABCDEFGH" or len(c) != 1 for _, c, _ in roads):
        raise CLIError(f"--road-class {args.road_class!r}: ISO 8608 classes A-H")
    return DriveSpec(minutes=args.minutes, speed_knots=speeds, roads=roads, payloads=payloads,
                     faults=faults, rate_hz=args.rate_hz, seed=seed, noise_scale=args.noise_scale)


def cmd_simulate_drive(args) -> int:
    import datetime as dt

    import httpx

    from app.tools.gateway_sim import GatewayError, UploadStats, register_vehicle, simulate, upload_stream

    if bool(args.token) == bool(args.register):
        raise CLIError("give either --token (a registered vehicle's device token, with "
                       "--vehicle-id) or --register ADMIN_KEY")
    if args.token and (not args.vehicle_id or args.vehicles != 1):
        raise CLIError("--token uploads one vehicle: give its --vehicle-id (and --vehicles 1)")
    started = (dt.datetime.fromisoformat(args.start.replace("Z", "+00:00")) if args.start else
               dt.datetime.now(dt.timezone.utc).replace(microsecond=0)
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
            if args.json:
                print(json.dumps({
                    "vehicle_id": vehicle_id, "minutes": spec.minutes, "rate_hz": spec.rate_hz,
                    "stored": stats.stored, "duplicate": stats.duplicate,
                    "retries": stats.retries, "retry_causes": dict(stats.retry_causes),
                    "device_token": token if args.register else None}))
            else:
                print(f"{vehicle_id}: {spec.minutes:g} min at {spec.rate_hz:g} Hz, "
                      f"{stats.stored} batches stored, {stats.duplicate} duplicates, "
                      f"{stats.retries} retries {stats.retry_causes or ''}".rstrip()
                      + (f"; device token {token}" if args.register else ""))
    return 0


def register_simulate_drive(simulate_subparsers) -> None:
    """``ridewatch simulate drive`` (added to model_commands' ``simulate`` group)."""
    p = simulate_subparsers.add_parser(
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
    p.add_argument("--batch-s", type=BATCH_S, default=10.0,
                   help="seconds of data per batch, [0.5, 60]")
    p.add_argument("--first-sequence", type=bounded(0, 2**62, low_open=False, integer=True),
                   default=1)
    p.add_argument("--max-attempts", type=bounded(0, 1000, integer=True), default=8,
                   help="attempts per batch")
    p.add_argument("--start", help="data time of the first sample (RFC 3339; default: now "
                                   "minus --minutes)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", action="store_true", help="one JSON object per vehicle, a line each")
    p.set_defaults(func=cmd_simulate_drive)


def register(subparsers) -> None:
    p = subparsers.add_parser("worker", help="run an analysis worker (several may run)")
    p.add_argument("--until-idle", action="store_true",
                   help="analyse what is pending, then exit")
    p.add_argument("--log-level", default="info")
    p.add_argument("--json", action="store_true",
                   help="with --until-idle: the windows analysed and the steps as JSON")
    p.set_defaults(func=cmd_worker)

    p = subparsers.add_parser("demo", help="simulate a car with a fault through the service")
    p.add_argument("--minutes", type=bounded(11.0, 24 * 60.0, "min", low_open=False),
                   default=18.0,
                   help="minutes of driving simulated, [11, 1440] (10 of baseline, then the fault)")
    p.add_argument("--fault", choices=["tyre", "damper", "spring", "none"], default="tyre",
                   help="front-left fault from minute 11 (after the 10-minute baseline)")
    p.add_argument("--size-pct", type=bounded(0.0, 99.0, "%"), default=None,
                   help="fault size, %% (default tyre 35, damper 30, spring 25)")
    p.add_argument("--rate-hz", type=NODE_RATE_HZ, default=1000.0,
                   help="accelerometer and DTPS rate, [100, 10000]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--figure", type=output_file, default="demo_transfer_functions.png",
                   metavar="FILE.png",
                   help="baseline vs current transfer functions (default ./%(default)s)")
    p.add_argument("--database", help="SQLAlchemy URL (default RIDEWATCH_DATABASE_URL, "
                                      "sqlite:///ridewatch.db in the working directory)")
    p.add_argument("--json", action="store_true",
                   help="the health, faults, trend and timings as JSON (progress on stderr)")
    p.set_defaults(func=cmd_demo)
