"""`ridewatch model|simulate|study|validate|bench` commands: the physics from the shell."""

from __future__ import annotations

import argparse
import csv
import importlib
import inspect
import json
import sys
from pathlib import Path

import numpy as np

from app.cli import CLIError
from app.cli.options import (bounded, input_file, number_list, output_directory, output_file)

#: Ranges of the physical options. A bump is a road feature a wheel rolls over: up to 0.3 m
#: high (about a wheel radius; the study's are 50-100 mm) and 5 cm to 50 m long; speeds up
#: to 250 km/h. The simulation rate must resolve the wheel hop (8 Hz) and the bump's own
#: frequency v / (2 L); frequencies of a response are those of a road input to a car body
#: and wheels (the model holds nothing above a few hundred Hz). A tyre stiffness scale
#: beyond 0-2 is not a tyre.
BUMP_HEIGHT_M = bounded(0.0, 0.3, "m")
BUMP_LENGTH_M = bounded(0.05, 50.0, "m", low_open=False)
SPEED_KMH = bounded(0.0, 250.0, "km/h")
SIMULATION_RATE_HZ = bounded(100.0, 100_000.0, "Hz", low_open=False)
RESPONSE_FREQUENCY_HZ = bounded(0.0, 1000.0, "Hz")
FREQUENCY_COUNT = bounded(2, 100_000, low_open=False, integer=True)
TYRE_STIFFNESS_SCALES = number_list(0.0, 2.0)
#: A seat lies on the body: within 5 m of its CG either way.
SEAT_OFFSET_M = bounded(-5.0, 5.0, "m", low_open=False)
#: Road dampers run 1:1 to about 4:1 rebound to compression; bump stops engage within
#: a suspension's travel and are a few times to a hundred times its spring; a tyre's
#: damping is a few hundred N s/m.
DAMPER_RATIO = bounded(0.2, 5.0, low_open=False)
BUMP_STOP_CLEARANCE_M = bounded(0.0, 0.3, "m", low_open=False)
BUMP_STOP_STIFFNESS = bounded(0.0, 1e7, "N/m", low_open=False)
TYRE_DAMPING = bounded(0.0, 1e4, "N s/m", low_open=False)

_SHAPES = {"paper": "paper", "half-sine": "half_sine", "haversine": "haversine",
           "plateau": "plateau"}


def _override(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected NAME=NUMBER, got {text!r}") from None


def _vehicle_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="vauxhall-zafira-2001",
                   help="built-in parameter set (ridewatch model profiles lists them)")
    p.add_argument("--param", type=_override, action="append", default=[], metavar="NAME=VALUE",
                   help="override a model parameter by its spec name (k_tf=150000), repeatable")


def _params(args):
    from model.parameters import ParameterError, load_profile
    try:
        return load_profile(args.profile, dict(args.param))
    except ParameterError as exc:
        raise CLIError(f"--{exc}" if exc.field == "profile" else f"--param {exc}") from None


def _output(text: str) -> str:
    from model.system import output_name
    try:
        return output_name(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _emit(args, payload: dict, text: str) -> None:
    print(json.dumps(payload, indent=2) if args.json else text)


# --- model modes / frf ----------------------------------------------------------------

def cmd_modes(args) -> int:
    from model.modal import modes, normal_modes
    params = _params(args)
    normal, damped = normal_modes(params), modes(params)
    payload = {
        "profile": params.name,
        "undamped_modes": [{"label": m.label, "frequency_hz": m.frequency_hz} for m in normal],
        "damped_modes": [{"label": m.label, "damped_frequency_hz": m.frequency_hz,
                          "natural_frequency_hz": m.natural_frequency_hz,
                          "damping_ratio": m.damping_ratio} for m in damped],
        "definitions": {
            "undamped_modes.frequency_hz": "w / 2 pi with K phi = w^2 M phi (dampers removed)",
            "damped_modes.damped_frequency_hz": "Im(lambda) / 2 pi, lambda an eigenvalue of A",
            "damped_modes.natural_frequency_hz": "|lambda| / 2 pi (not an undamped frequency: "
                                                 "the damping is not proportional)",
            "damped_modes.damping_ratio": "-Re(lambda) / |lambda|"}}
    lines = ["undamped modes: eigenvalues of (K, M), the car with its dampers removed",
             f"  {'mode':<22} {'f [Hz]':>8}"]
    lines += [f"  {m.label:<22} {m.frequency_hz:>8.3f}" for m in normal]
    lines += ["damped modes: eigenvalues lambda of the state matrix A",
              f"  {'mode':<22} {'Im(lambda)/2pi [Hz]':>19} {'|lambda|/2pi [Hz]':>17} "
              f"{'zeta = -Re(lambda)/|lambda|':>27}"]
    lines += [f"  {m.label:<22} {m.frequency_hz:>19.3f} {m.natural_frequency_hz:>17.3f} "
              f"{m.damping_ratio:>27.3f}" for m in damped]
    _emit(args, payload, "\n".join(lines))
    return 0


def profile_summary(name: str) -> dict:
    """A profile's description, key numbers (undamped modes, static loads) and ranges."""
    from model.modal import normal_modes
    from model.parameters import DEFAULT_PROFILE, PROFILE_DESCRIPTIONS, PROFILES
    from model.profiles import DESIGNED_PROFILES, parameter_ranges
    p = PROFILES[name]
    normal = normal_modes(p)
    loads = p.static_corner_load_n
    spec = {s.name: s for s in DESIGNED_PROFILES}.get(name)
    return {
        "name": name, "default": name == DEFAULT_PROFILE, "description": PROFILE_DESCRIPTIONS[name],
        "key_numbers": {
            "kerb_mass_kg": p.m_s + sum(p.m_u), "sprung_mass_kg": p.m_s,
            "wheelbase_m": p.wheelbase_m, "track_front_m": p.w_f, "track_rear_m": p.w_r,
            "front_axle_load_share": float(loads[:2].sum() / loads.sum()),
            "pitch_gyration_radius_m": (p.I_p / p.m_s) ** 0.5,
            "roll_gyration_radius_m": (p.I_r / p.m_s) ** 0.5,
            "tyre_stiffness_front_n_per_m": p.k_t[0],
            "static_tyre_deflection_front_m": float(p.static_tyre_deflection_m[0]),
            "static_tyre_deflection_rear_m": float(p.static_tyre_deflection_m[2]),
            "undamped_body_modes_hz": {m.label: m.frequency_hz for m in normal[:3]},
            "undamped_wheel_modes_hz": [normal[3].frequency_hz, normal[-1].frequency_hz]},
        "design_ranges": {k: list(v) for k, v in spec.ranges.items()} if spec else {},
        "parameter_ranges": ({k: list(v) for k, v in parameter_ranges(spec).items()}
                             if spec else {}),
    }


def _number(value: float) -> str:
    """Whole units from 100 up, three significant digits below."""
    return f"{value:.0f}" if abs(value) >= 100 else f"{value:.3g}"


def cmd_profiles(args) -> int:
    from model.parameters import PROFILES
    summaries = [profile_summary(name) for name in PROFILES]
    lines = []
    for s in summaries:
        k = s["key_numbers"]
        body = ", ".join(f"{label} {f:.2f}" for label, f in k["undamped_body_modes_hz"].items())
        lines += [f"{s['name']}{' (default)' if s['default'] else ''}: {s['description']}",
                  f"  kerb {k['kerb_mass_kg']:.0f} kg, wheelbase {k['wheelbase_m']:.3f} m, track "
                  f"{k['track_front_m']:.3f}/{k['track_rear_m']:.3f} m, front axle "
                  f"{100 * k['front_axle_load_share']:.0f} %, radii of gyration pitch "
                  f"{k['pitch_gyration_radius_m']:.2f} m roll {k['roll_gyration_radius_m']:.2f} m",
                  f"  undamped body modes [Hz] {body}; wheel modes "
                  f"{k['undamped_wheel_modes_hz'][0]:.2f}-{k['undamped_wheel_modes_hz'][1]:.2f} Hz;"
                  f" static tyre deflection {1e3 * k['static_tyre_deflection_front_m']:.1f}/"
                  f"{1e3 * k['static_tyre_deflection_rear_m']:.1f} mm"]
        if s["parameter_ranges"]:
            r = s["parameter_ranges"]
            lines.append("  ranges: " + ", ".join(
                f"{n} {_number(r[n][0])}-{_number(r[n][1])}"
                for n in ("m_s", "I_p", "I_r", "l1", "m_uf", "m_ur", "k_f", "k_r", "c_f", "c_r",
                          "k_tf")))
    _emit(args, {"profiles": summaries}, "\n".join(lines))
    return 0


def cmd_frf(args) -> int:
    from app.tools.figures import tyre_scale_label
    from model.frf import frequency_response
    from model.parameters import pressure_drop_pct
    from model.system import state_space
    params = _params(args)
    if args.f_max_hz <= args.f_min_hz:
        raise CLIError("--f-min-hz must be below --f-max-hz")
    if args.input == "road" and args.speed_kmh is None:
        raise CLIError("--input road needs --speed-kmh (the rear axle's delay)")
    f = np.linspace(args.f_min_hz, args.f_max_hz, args.n_freq)
    scales = args.tyre_stiffness_scale
    systems = [state_space(params.replace(k_t=tuple(s * k for k in params.k_t))) for s in scales]
    fr = frequency_response(systems, f, [args.output], [args.input], speed_kmh=args.speed_kmh)
    curves = []
    for i, s in enumerate(scales):
        h = fr.H[i, :, 0, 0]
        k = int(np.argmax(np.abs(h)))
        curves.append({"tyre_stiffness_scale": s,
                       "pressure_drop_pct": float(pressure_drop_pct(s, params.tyre_carcass_share)),
                       "peak_frequency_hz": float(f[k]),
                       "peak_magnitude": float(abs(h[k])),
                       "magnitude": np.abs(h).tolist(), "phase_rad": np.angle(h).tolist()})
    note = under_inflation_note(params.tyre_carcass_share)
    payload = {"output": fr.outputs[0], "input": args.input, "frequency_hz": f.tolist(),
               "curves": curves, "under_inflation": note}
    labels = [tyre_scale_label(s, params.tyre_carcass_share) for s in scales]
    if args.plot:
        from app.tools.figures import plot_frf
        plot_frf(fr, labels, args.plot, title=f"{fr.outputs[0]} / {args.input}", note=note)
    text = "\n".join(f"{label}: peak {c['peak_magnitude']:.4g} at {c['peak_frequency_hz']:.3f} Hz"
                     for label, c in zip(labels, curves)) + f"\n({note})"
    _emit(args, payload, text)
    return 0


# --- simulate bump --------------------------------------------------------------------

def cmd_simulate_bump(args) -> int:
    from model.metrics import Seat
    from model.roads import Bump
    from model.simulate import Nonlinear
    from model.study import bump_metrics, simulate_bump
    params = _params(args)
    if args.tyre_damping_ns_per_m is not None:
        params = params.replace(c_t=(args.tyre_damping_ns_per_m,) * 4)
    nonlinear = Nonlinear(damper_rebound_ratio=args.damper_rebound_ratio,
                          bump_stop_clearance_m=args.bump_stop_clearance_m,
                          bump_stop_stiffness_n_per_m=args.bump_stop_stiffness_n_per_m)
    bump = Bump(args.height_m, args.length_m, _SHAPES[args.shape])
    sim = simulate_bump(params, bump, args.speed_kmh, fs_hz=args.fs_hz,
                        tyre_contact=args.tyre_contact, nonlinear=nonlinear)
    seat = None if args.seat_x_m is None and args.seat_y_m is None else Seat(
        args.seat_x_m or 0.0, args.seat_y_m or 0.0, "seat")
    m = bump_metrics(sim, seat).as_dict()
    payload = {"bump": {"height_m": bump.height_m, "length_m": bump.length_m, "shape": args.shape},
               "speed_kmh": args.speed_kmh, "tyre_contact": args.tyre_contact,
               "tyre_damping_ns_per_m": params.c_t[0],
               "nonlinear": {"damper_rebound_ratio": nonlinear.damper_rebound_ratio,
                             "bump_stop_clearance_m": nonlinear.bump_stop_clearance_m,
                             "bump_stop_stiffness_n_per_m": nonlinear.bump_stop_stiffness_n_per_m,
                             "active": nonlinear.active}, **m}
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
              f"{m['body_acceleration_rms_ms2']:.3f} m/s^2 (W_k {m['body_acceleration_wk_rms_ms2']:.3f}"
              f" m/s^2: {m['comfort']})"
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
    _emit(args, payload, text)
    return 0


# --- study bumps ----------------------------------------------------------------------

STUDY_COLUMNS = ["bump", "reading", "height_m", "length_m", "shape", "road_peak_m", "speed_kmh",
                 *[f"wheel_deflection_peak_{c}_m" for c in
                   ("front_left", "front_right", "rear_left", "rear_right")],
                 *[f"suspension_travel_peak_{c}_m" for c in
                   ("front_left", "front_right", "rear_left", "rear_right")],
                 "body_acceleration_rms_ms2", "body_acceleration_wk_rms_ms2", "comfort",
                 *[f"{where}_{q}" for where in ("cg", "seat")
                   for q in ("wk_mtvv_ms2", "wk_vdv_ms175", "mtvv_ratio", "vdv_ratio",
                             "additional_methods_required")],
                 "seat", "seat_x_m", "seat_y_m", "seat_wk_rms_ms2", "seat_comfort",
                 "rms_window_s", "lift_off_corners"]


def study_rows(grid) -> list[dict]:
    rows = []
    for g in grid:
        m = g.metrics.as_dict()
        row = {"bump": g.bump_id, "reading": g.reading, "height_m": g.bump.height_m,
               "length_m": g.bump.length_m, "shape": g.bump.shape,
               "road_peak_m": float(g.simulation.z_r.max()), "speed_kmh": g.speed_kmh}
        row.update({f"wheel_deflection_peak_{c}_m": v for c, v in m["wheel_deflection_peak_m"].items()})
        row.update({f"suspension_travel_peak_{c}_m": v for c, v in m["suspension_travel_peak_m"].items()})
        row.update(body_acceleration_rms_ms2=m["body_acceleration_rms_ms2"],
                   body_acceleration_wk_rms_ms2=m["body_acceleration_wk_rms_ms2"],
                   comfort=m["comfort"], rms_window_s=m["rms_window_s"],
                   lift_off_corners=" ".join(c for c, v in m["lift_off"].items() if v))
        for where in ("cg", "seat"):
            row.update({f"{where}_{q}": m[f"comfort_{where}"][q]
                        for q in ("wk_mtvv_ms2", "wk_vdv_ms175", "mtvv_ratio", "vdv_ratio",
                                  "additional_methods_required")})
        seat = m["comfort_seat"]
        row.update(seat=seat["seat"], seat_x_m=seat["x_m"], seat_y_m=seat["y_m"],
                   seat_wk_rms_ms2=seat["wk_rms_ms2"], seat_comfort=seat["comfort"])
        rows.append(row)
    return rows


def under_inflation_note(carcass_share: float) -> str:
    """What "35 % under-inflation" means in the study's figures and in ridewatch."""
    from model.parameters import tyre_stiffness_ratio
    from model.study import UNDER_INFLATION_PCT
    ours = float(tyre_stiffness_ratio(UNDER_INFLATION_PCT, carcass_share))
    return (f"the study's \"35 % under-inflation\" is k_t x 0.65; ridewatch's is a "
            f"{UNDER_INFLATION_PCT:g} % drop of gauge pressure, k_t x {ours:.3f} by "
            f"k_t(p) = k_t0 ({carcass_share:g} + {1 - carcass_share:g} p/p0)")


def cmd_study_bumps(args) -> int:
    from app.tools.figures import study_figures, tyre_scale_label
    from model.study import bump_grid, frf_tyre_stiffness_scales, tyre_stiffness_frf
    params = _params(args)
    out = args.out
    print(f"simulating the study grid (3 bumps x 5 speeds x 2 readings of the bump equation, "
          f"{args.tyre_contact} tyres)...", file=sys.stderr)
    grid = bump_grid(params, tyre_contact=args.tyre_contact)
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
        print(json.dumps({"rows": rows, "table": str(out / "bump_study.csv"),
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


# --- validate bump --------------------------------------------------------------------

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
    from model.roads import Bump
    from model.study import simulate_bump
    from model.validation import compare
    params = _params(args)
    t_meas, a_meas = read_record(args.record)
    sim = simulate_bump(params, Bump(args.height_m, args.length_m, _SHAPES[args.shape]),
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
    _emit(args, payload, f"RMS error {cmp.rms_error:.4f} m/s^2, correlation {cmp.correlation:.4f}, "
                         f"peak error {cmp.peak_error:+.4f} m/s^2 (measured {cmp.peak_measured:.3f},"
                         f" predicted {cmp.peak_predicted:.3f}), time shift {cmp.lag_s:+.3f} s")
    return 0


# --- bench ----------------------------------------------------------------------------

#: Size options of benchmarks; each is passed on to the benchmarks whose run() takes it.
BENCH_SIZES = {"vehicles": (bounded(0, 100_000, integer=True),
                            "scenarios: vehicles per fault kind and size"),
               "hours": (bounded(0.0, 100_000.0, "h"), "scenarios: healthy vehicle-hours"),
               "runs": (bounded(0, 100_000, integer=True),
                        "scenarios --statistical: runs per fault case"),
               "simulators": (str, "scenarios --statistical: second,project (both by default)"),
               "minutes": (bounded(0.0, 10_000.0, "min"), "load: minutes of sustained uploads"),
               "gateways": (bounded(0, 10_000, integer=True), "load: simulated gateways")}


def run_bench(name: str, json_output: bool = False, **sizes) -> dict:
    """Run one benchmark by name and return its figures; ``sizes`` it does not take are refused."""
    from app.tools.bench import BENCHMARKS
    try:
        bench = importlib.import_module(BENCHMARKS[name]).run
    except ModuleNotFoundError as exc:  # the baselines are dev dependencies (python-control)
        raise CLIError(f"benchmark {name!r} needs {exc.name!r}: "
                       "pip install -e '.[dev]'") from None
    unknown = set(sizes) - set(inspect.signature(bench).parameters)
    if unknown:
        raise CLIError(f"benchmark {name!r} takes no --{', --'.join(sorted(unknown))}")
    return bench(json_output=json_output, **sizes)


def cmd_bench(args) -> int:
    sizes = {k: getattr(args, k) for k in BENCH_SIZES if getattr(args, k) is not None}
    if args.statistical:
        sizes["statistical"] = True
    run_bench(args.name, json_output=args.json, **sizes)
    return 0


def _bump_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--height-m", type=BUMP_HEIGHT_M, required=True, help="(0, 0.3]")
    p.add_argument("--length-m", type=BUMP_LENGTH_M, required=True, help="[0.05, 50]")
    p.add_argument("--speed-kmh", type=SPEED_KMH, required=True, help="(0, 250]")
    p.add_argument("--shape", choices=list(_SHAPES), default="paper")
    p.add_argument("--tyre-contact", choices=["linear", "one-sided"], default="linear")
    p.add_argument("--fs-hz", type=SIMULATION_RATE_HZ, default=1000.0,
                   help="simulation rate, [100, 100000]")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", type=output_file, metavar="FILE.png")


def register(subparsers) -> None:
    model = subparsers.add_parser("model", help="modes and transfer functions of the 7-DOF model")
    msub = model.add_subparsers(dest="model_command", required=True)
    p = msub.add_parser("modes", help="natural frequencies, damping ratios, labels")
    _vehicle_options(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_modes)
    p = msub.add_parser("profiles", help="built-in vehicle profiles: description, key numbers, "
                                         "ranges")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_profiles)
    from model.frf import INPUTS
    p = msub.add_parser("frf", help="frequency response of a named output to a named input")
    _vehicle_options(p)
    p.add_argument("--output", required=True, type=_output,
                   help="e.g. heave, z_s1, tyre_deflection_front_left")
    p.add_argument("--input", required=True, choices=INPUTS)
    p.add_argument("--tyre-stiffness-scale", type=TYRE_STIFFNESS_SCALES, default=[1.0],
                   help="comma-separated, each in (0, 2]")
    p.add_argument("--speed-kmh", type=SPEED_KMH, help="speed for the 'road' input's rear delay")
    p.add_argument("--f-min-hz", type=RESPONSE_FREQUENCY_HZ, default=0.1, help="(0, 1000]")
    p.add_argument("--f-max-hz", type=RESPONSE_FREQUENCY_HZ, default=20.0, help="(0, 1000]")
    p.add_argument("--n-freq", type=FREQUENCY_COUNT, default=800, help="at least 2")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", type=output_file, metavar="FILE.png")
    p.set_defaults(func=cmd_frf)

    sim = subparsers.add_parser("simulate", help="time simulation")
    ssub = sim.add_subparsers(dest="simulate_command", required=True)
    p = ssub.add_parser("bump", help="one crossing of a full-width speed bump")
    _vehicle_options(p)
    _bump_options(p)
    p.add_argument("--damper-rebound-ratio", type=DAMPER_RATIO, default=1.0,
                   help="rebound / compression damping, mean rate kept (1 = linear), [0.2, 5]")
    p.add_argument("--bump-stop-clearance-m", type=BUMP_STOP_CLEARANCE_M, default=0.05,
                   help="suspension compression from static before the bump stop, m")
    p.add_argument("--bump-stop-stiffness-n-per-m", type=BUMP_STOP_STIFFNESS, default=0.0,
                   help="bump-stop spring rate, N/m (0 = no bump stop)")
    p.add_argument("--tyre-damping-ns-per-m", type=TYRE_DAMPING,
                   help="tyre damping c_t at every corner, N s/m (default: the profile's)")
    p.add_argument("--seat-x-m", type=SEAT_OFFSET_M,
                   help="comfort seat forward of the CG, m (default: the driver's, 1.4 m behind "
                        "the front axle)")
    p.add_argument("--seat-y-m", type=SEAT_OFFSET_M,
                   help="comfort seat left of the centre line, m (default: the driver's of a "
                        "right-hand-drive car, -0.37)")
    p.set_defaults(func=cmd_simulate_bump)
    from app.cli.analysis_commands import register_simulate_drive
    register_simulate_drive(ssub)

    study = subparsers.add_parser("study", help="reproduce the study")
    stsub = study.add_subparsers(dest="study_command", required=True)
    p = stsub.add_parser("bumps", help="bumps 1-3 at 8-32 km/h: table and figures")
    _vehicle_options(p)
    p.add_argument("--out", type=output_directory, default=Path("study"),
                   help="output directory (created)")
    p.add_argument("--tyre-contact", choices=["linear", "one-sided"], default="linear")
    p.add_argument("--json", action="store_true",
                   help="the table's rows (bump_study.csv's columns) and the files as JSON")
    p.set_defaults(func=cmd_study_bumps)

    val = subparsers.add_parser("validate", help="compare a recording with the model")
    vsub = val.add_subparsers(dest="validate_command", required=True)
    p = vsub.add_parser("bump", help="strut-top acceleration over a bump (CSV time_s,acceleration_ms2)")
    _vehicle_options(p)
    _bump_options(p)
    p.add_argument("--record", type=input_file, required=True, metavar="FILE.csv")
    p.set_defaults(func=cmd_validate_bump)

    from app.tools.bench import BENCHMARKS
    bench = subparsers.add_parser("bench", help="benchmarks (figures, not tests)")
    bench.add_argument("name", choices=sorted(BENCHMARKS))
    bench.add_argument("--json", action="store_true")
    for size, (kind, text) in BENCH_SIZES.items():
        bench.add_argument(f"--{size}", type=kind, help=text)
    bench.add_argument("--statistical", action="store_true",
                       help="scenarios: rates with confidence intervals on both simulators, in process")
    bench.set_defaults(func=cmd_bench)
