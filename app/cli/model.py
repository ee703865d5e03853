"""`ridewatch model modes|profiles|frf`: the 7-DOF model's modes, its built-in vehicle
profiles and its transfer functions."""

from __future__ import annotations

import argparse

import numpy as np

from app.cli import CLIError
from app.cli.options import bounded, number_list, output_file
from app.cli.physics import (
    SPEED_KMH,
    add_vehicle_options,
    print_figures,
    under_inflation_note,
    vehicle_parameters,
)

#: Frequencies of a response are those of a road input to a car body and wheels (the model
#: holds nothing above a few hundred Hz). A tyre stiffness scale beyond 0-2 is not a tyre.
RESPONSE_FREQUENCY_HZ = bounded(0.0, 1000.0, "Hz")
FREQUENCY_COUNT = bounded(2, 100_000, low_open=False, integer=True)
TYRE_STIFFNESS_SCALES = number_list(0.0, 2.0)


def _output(text: str) -> str:
    from model.system import output_name
    try:
        return output_name(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def cmd_modes(args) -> int:
    from model.modal import modes, normal_modes
    params = vehicle_parameters(args)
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
    print_figures(args, payload, "\n".join(lines))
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
    print_figures(args, {"profiles": summaries}, "\n".join(lines))
    return 0


def cmd_frf(args) -> int:
    from app.tools.figures import tyre_scale_label
    from detectors.vocabulary import TYRE
    from model.frf import frequency_response
    from model.parameters import CORNERS, pressure_drop_pct, scale_parameters
    from model.system import state_space
    params = vehicle_parameters(args)
    if args.f_max_hz <= args.f_min_hz:
        raise CLIError("--f-min-hz must be below --f-max-hz")
    if args.input == "road" and args.speed_kmh is None:
        raise CLIError("--input road needs --speed-kmh (the rear axle's delay)")
    f = np.linspace(args.f_min_hz, args.f_max_hz, args.n_freq)
    scales = args.tyre_stiffness_scale
    systems = [state_space(scale_parameters(params, {TYRE.symbol: dict.fromkeys(CORNERS, s)}))
               for s in scales]
    fr = frequency_response(systems, f, [args.output], [args.input], speed_kmh=args.speed_kmh)
    curves = []
    for i, s in enumerate(scales):
        h = fr.H[i, :, 0, 0]
        k = int(np.argmax(np.abs(h)))
        curves.append({"tyre_stiffness_scale": s,
                       TYRE.quantity: float(pressure_drop_pct(s, params.tyre_carcass_share)),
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
    print_figures(args, payload, text)
    return 0


def register(subparsers) -> None:
    model = subparsers.add_parser("model", help="modes and transfer functions of the 7-DOF model")
    msub = model.add_subparsers(dest="model_command", required=True)
    p = msub.add_parser("modes", help="natural frequencies, damping ratios, labels")
    add_vehicle_options(p)
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_modes)
    p = msub.add_parser("profiles", help="built-in vehicle profiles: description, key numbers, "
                                         "ranges")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_profiles)
    from model.frf import INPUTS
    p = msub.add_parser("frf", help="frequency response of a named output to a named input")
    add_vehicle_options(p)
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
