"""`ridewatch validate bump`: a recorded strut-top acceleration against the model's."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from app.cli import CLIError
from app.cli.options import input_file
from app.cli.physics import (
    add_bump_options,
    add_vehicle_options,
    print_figures,
    road_bump,
    vehicle_parameters,
)


def read_record(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A CSV with header ``time_s,acceleration_ms2`` (extra columns ignored)."""
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        missing = {"time_s", "acceleration_ms2"} - set(reader.fieldnames or [])
        if missing:
            raise CLIError(f"{path}: missing column(s) {', '.join(sorted(missing))}; "
                           "expected header time_s,acceleration_ms2")
        t, a = [], []
        for line, row in enumerate(reader, start=2):
            try:
                t.append(float(row["time_s"]))
                a.append(float(row["acceleration_ms2"]))
            except (TypeError, ValueError):
                raise CLIError(f"{path}:{line}: not a number in time_s/acceleration_ms2") from None
    return np.array(t), np.array(a)


def cmd_validate_bump(args) -> int:
    from model.study import simulate_bump
    from model.validation import compare
    params = vehicle_parameters(args)
    t_meas, a_meas = read_record(args.record)
    sim = simulate_bump(params, road_bump(args),
                        args.speed_kmh, fs_hz=args.fs_hz, tyre_contact=args.tyre_contact,
                        outputs=("body_acceleration_front_left",))
    cmp = compare(t_meas, a_meas, sim.t_s, sim["body_acceleration_front_left"])
    payload = {"rms_error_ms2": cmp.rms_error, "correlation": cmp.correlation,
               "peak_error_ms2": cmp.peak_error, "peak_measured_ms2": cmp.peak_measured,
               "peak_predicted_ms2": cmp.peak_predicted, "lag_s": cmp.lag_s}
    if args.plot:
        from app.tools.figures import plot_validation
        plot_validation(cmp.t_s, cmp.measured, cmp.predicted,
                        f"strut-top acceleration, front left: r = {cmp.correlation:.3f}, "
                        f"RMS error {cmp.rms_error:.3f} m/s²", args.plot)
    print_figures(args, payload,
                  f"RMS error {cmp.rms_error:.4f} m/s^2, correlation {cmp.correlation:.4f}, "
                  f"peak error {cmp.peak_error:+.4f} m/s^2 (measured {cmp.peak_measured:.3f},"
                  f" predicted {cmp.peak_predicted:.3f}), time shift {cmp.lag_s:+.3f} s")
    return 0


def register(subparsers) -> None:
    val = subparsers.add_parser("validate", help="compare a recording with the model")
    vsub = val.add_subparsers(dest="validate_command", required=True)
    p = vsub.add_parser("bump", help="strut-top acceleration over a bump "
                                     "(CSV time_s,acceleration_ms2)")
    add_vehicle_options(p)
    add_bump_options(p)
    p.add_argument("--record", type=input_file, required=True, metavar="FILE.csv")
    p.set_defaults(func=cmd_validate_bump)
