"""`ridewatch study bumps`: the study's bump grid reproduced, as its table and its figures."""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path

import numpy as np

from app.cli.options import output_directory
from app.cli.physics import (
    add_nonlinear_options,
    add_tyre_contact_option,
    add_vehicle_options,
    nonlinear_options,
    nonlinear_payload,
    tyre_damped,
    under_inflation_note,
    vehicle_parameters,
)
from model.parameters import CORNERS

#: The ISO 2631-1 figures of a comfort point (model.metrics' names), at the CG and at the seat.
COMFORT_FIGURES = ("wk_mtvv_ms2", "wk_vdv_ms175", "mtvv_ratio", "vdv_ratio",
                   "additional_methods_required")
#: The columns of bump_study.csv, one row per bump, speed and reading of the bump equation.
STUDY_COLUMNS = ["bump", "reading", "height_m", "length_m", "shape", "road_peak_m", "speed_kmh",
                 *[f"{quantity}_{c}_m" for quantity in ("wheel_deflection_peak",
                                                        "suspension_travel_peak")
                   for c in CORNERS],
                 "body_acceleration_rms_ms2", "body_acceleration_wk_rms_ms2", "comfort",
                 *[f"{where}_{q}" for where in ("cg", "seat") for q in COMFORT_FIGURES],
                 "seat", "seat_x_m", "seat_y_m", "seat_wk_rms_ms2", "seat_comfort",
                 "rms_window_s", "lift_off_corners"]


def study_rows(grid) -> list[dict]:
    """A row of :data:`STUDY_COLUMNS` per cell of :func:`model.study.bump_grid`."""
    rows = []
    for g in grid:
        m = g.metrics.as_dict()
        row = {"bump": g.bump_id, "reading": g.reading, "height_m": g.bump.height_m,
               "length_m": g.bump.length_m, "shape": g.bump.shape,
               "road_peak_m": float(g.simulation.z_r.max()), "speed_kmh": g.speed_kmh}
        for quantity in ("wheel_deflection_peak", "suspension_travel_peak"):
            row.update({f"{quantity}_{c}_m": v for c, v in m[f"{quantity}_m"].items()})
        row.update(body_acceleration_rms_ms2=m["body_acceleration_rms_ms2"],
                   body_acceleration_wk_rms_ms2=m["body_acceleration_wk_rms_ms2"],
                   comfort=m["comfort"], rms_window_s=m["rms_window_s"],
                   lift_off_corners=" ".join(c for c, v in m["lift_off"].items() if v))
        for where in ("cg", "seat"):
            row.update({f"{where}_{q}": m[f"comfort_{where}"][q] for q in COMFORT_FIGURES})
        seat = m["comfort_seat"]
        row.update(seat=seat["seat"], seat_x_m=seat["x_m"], seat_y_m=seat["y_m"],
                   seat_wk_rms_ms2=seat["wk_rms_ms2"], seat_comfort=seat["comfort"])
        rows.append(row)
    return rows


def cmd_study_bumps(args) -> int:
    from app.tools.figures import study_figures, tyre_scale_label
    from model.study import bump_grid, frf_tyre_stiffness_scales, tyre_stiffness_frf
    params, nonlinear = tyre_damped(args, vehicle_parameters(args)), nonlinear_options(args)
    options = nonlinear_payload(args.tyre_contact, params.c_t[0], nonlinear)
    out = args.out
    print(f"simulating the study grid (3 bumps x 5 speeds x 2 readings of the bump equation, "
          f"{args.tyre_contact} tyres"
          + (f", dampers {nonlinear.damper_rebound_ratio:g}:1 rebound to compression, bump stops "
             f"of {nonlinear.bump_stop_stiffness_n_per_m:g} N/m beyond "
             f"{nonlinear.bump_stop_clearance_m:g} m: nonlinear options" if nonlinear.active
             else "")
          + ")...", file=sys.stderr)
    grid = bump_grid(params, tyre_contact=args.tyre_contact, nonlinear=nonlinear)
    rows = study_rows(grid)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "bump_study.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=STUDY_COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    if not args.json:
        _print_study_table(rows)
    print(f"RMS window: {rows[0]['rms_window_s']:.1f} s from the front wheels reaching the bump;"
          f" seat: {rows[0]['seat']} at x {rows[0]['seat_x_m']:+.2f} m, y "
          f"{rows[0]['seat_y_m']:+.2f} m from the CG", file=sys.stderr)
    scales = frf_tyre_stiffness_scales(params)
    note = under_inflation_note(params.tyre_carcass_share)
    shown = ", ".join(f"{s:.3g}" for s in scales)
    print(f"computing transfer functions for tyre stiffness x {shown}"
          f" ({note})...", file=sys.stderr)
    frf = tyre_stiffness_frf(params, scales)
    paths = study_figures(grid, frf, [tyre_scale_label(s, params.tyre_carcass_share)
                                      for s in scales], out, frf_note=note)
    with open(out / "transfer_functions.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["frequency_hz"] + [f"{o}_kt{s:.3g}" for s in scales for o in frf.outputs])
        mags = np.abs(frf.H[:, :, :, 0])  # (sets, f, outputs)
        for i, f in enumerate(frf.f_hz):
            writer.writerow([f"{f:.5g}"] + [f"{v:.6g}" for v in mags[:, i, :].ravel()])
    print(f"wrote {out / 'bump_study.csv'}, {out / 'transfer_functions.csv'} and "
          f"{len(paths)} figures in {out}/", file=sys.stderr)
    if args.json:
        print(json.dumps({"rows": rows, **options, "table": str(out / "bump_study.csv"),
                          "transfer_functions": str(out / "transfer_functions.csv"),
                          "figures": [str(p) for p in paths]}, indent=2))
    return 0


def _print_study_table(rows: list[dict]) -> None:
    """Both readings of the bump equation side by side: peak a/2 (figures) | peak a (text)."""
    cells: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        cells.setdefault((r["bump"], r["speed_kmh"]), {})[r["reading"]] = r
    print(f"{'':>11} | {'peak a/2 (the figures)':^44} | {'peak a (the text)':^44}")
    column = (f"{'defl FL':>7} {'trav FL':>7} {'CG Wk':>6} {'seat Wk':>7} {'VDV':>8} "
              f"{'lift':>7}")
    print(f"{'bump':>4} {'km/h':>6} | {column} | {column}")
    print(f"{'':>11} | {'mm':>7} {'mm':>7} {'m/s2':>6} {'m/s2':>7} {'m/s^1.75':>8} {'':>7} |")
    for (bump, speed), by_reading in cells.items():
        parts = []
        for reading in ("figures", "text"):
            r = by_reading.get(reading)
            parts.append("" if r is None else
                         f"{1e3 * r['wheel_deflection_peak_front_left_m']:>7.1f} "
                         f"{1e3 * r['suspension_travel_peak_front_left_m']:>7.1f} "
                         f"{r['body_acceleration_wk_rms_ms2']:>6.3f} {r['seat_wk_rms_ms2']:>7.3f} "
                         f"{r['seat_wk_vdv_ms175']:>8.2f} "
                         f"{'front' if 'front_left' in r['lift_off_corners'] else '-':>7}")
        print(f"{bump:>4} {speed:>6g} | {parts[0]} | {parts[1]}")
    needing = sum(bool(r["seat_additional_methods_required"]) for r in rows)
    print(f"ISO 2631-1: the basic method (W_k RMS) is not enough at the seat in {needing} of "
          f"{len(rows)} cells (MTVV/a_w > 1.5 or VDV/(a_w T^1/4) > 1.75, section 6.3.3): "
          "additional methods are required; VDV, MTVV and the ratios are in bump_study.csv")


def register(subparsers) -> None:
    study = subparsers.add_parser("study", help="reproduce the study")
    stsub = study.add_subparsers(dest="study_command", required=True)
    p = stsub.add_parser("bumps", help="bumps 1-3 at 8-32 km/h: table and figures")
    add_vehicle_options(p)
    p.add_argument("--out", type=output_directory, default=Path("study"),
                   help="output directory (created)")
    add_tyre_contact_option(p)
    add_nonlinear_options(p)
    p.add_argument("--json", action="store_true",
                   help="the table's rows (bump_study.csv's columns) and the files as JSON")
    p.set_defaults(func=cmd_study_bumps)
