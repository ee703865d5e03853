"""What the physics commands (``model``, ``simulate``, ``study``, ``validate``) share: the
vehicle options (a profile and parameter overrides), the bump options and their ranges, the
note on what "under-inflation" means, and how they print their figures.
"""

from __future__ import annotations

import argparse

from app.cli import CLIError
from app.cli.options import assignment, bounded, output_file
from app.cli.output import print_result

#: Ranges of the physical options. A bump is a road feature a wheel rolls over: up to 0.3 m
#: high (about a wheel radius; the study's are 50-100 mm) and 5 cm to 50 m long; speeds up
#: to 250 km/h. The simulation rate must resolve the wheel hop (8 Hz) and the bump's own
#: frequency v / (2 L).
BUMP_HEIGHT_M = bounded(0.0, 0.3, "m")
BUMP_LENGTH_M = bounded(0.05, 50.0, "m", low_open=False)
SPEED_KMH = bounded(0.0, 250.0, "km/h")
SIMULATION_RATE_HZ = bounded(100.0, 100_000.0, "Hz", low_open=False)

#: Road dampers run 1:1 to about 4:1 rebound to compression; bump stops engage within a
#: suspension's travel and are a few times to a hundred times its spring; a tyre's damping is a
#: few hundred N s/m.
DAMPER_RATIO = bounded(0.2, 5.0, low_open=False)
BUMP_STOP_CLEARANCE_M = bounded(0.0, 0.3, "m", low_open=False)
BUMP_STOP_STIFFNESS = bounded(0.0, 1e7, "N/m", low_open=False)
TYRE_DAMPING = bounded(0.0, 1e4, "N s/m", low_open=False)

#: The bump shapes by their option names, and model.roads' names for them.
SHAPES = {"paper": "paper", "half-sine": "half_sine", "haversine": "haversine",
          "plateau": "plateau"}


def add_vehicle_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", default="vauxhall-zafira-2001",
                   help="built-in parameter set (ridewatch model profiles lists them)")
    p.add_argument("--param", type=assignment, action="append", default=[],
                   metavar="NAME=VALUE",
                   help="override a model parameter by its spec name (k_tf=150000), repeatable")


def vehicle_parameters(args):
    """The :class:`model.parameters.VehicleParameters` of ``--profile`` and ``--param``."""
    from model.parameters import ParameterError, load_profile
    try:
        return load_profile(args.profile, dict(args.param))
    except ParameterError as exc:
        raise CLIError(f"--{exc}" if exc.field == "profile" else f"--param {exc}") from None


def add_bump_options(p: argparse.ArgumentParser) -> None:
    """One crossing of a bump: its size and shape, the speed, the tyres, the rate; the
    figures as JSON or a plot."""
    p.add_argument("--height-m", type=BUMP_HEIGHT_M, required=True, help="(0, 0.3]")
    p.add_argument("--length-m", type=BUMP_LENGTH_M, required=True, help="[0.05, 50]")
    p.add_argument("--speed-kmh", type=SPEED_KMH, required=True, help="(0, 250]")
    p.add_argument("--shape", choices=list(SHAPES), default="paper")
    add_tyre_contact_option(p)
    p.add_argument("--fs-hz", type=SIMULATION_RATE_HZ, default=1000.0,
                   help="simulation rate, [100, 100000]")
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", type=output_file, metavar="FILE.png")


def add_tyre_contact_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--tyre-contact", choices=["linear", "one-sided"], default="linear",
                   help="one-sided: a tyre pushes but cannot pull, and lifts off")


def add_nonlinear_options(p: argparse.ArgumentParser) -> None:
    """The nonlinear options of a time simulation (model.simulate) besides ``--tyre-contact``,
    each off by default: an asymmetric damper, bump stops, tyre damping."""
    p.add_argument("--damper-rebound-ratio", type=DAMPER_RATIO, default=1.0,
                   help="rebound / compression damping, mean rate kept (1 = linear), [0.2, 5]")
    p.add_argument("--bump-stop-clearance-m", type=BUMP_STOP_CLEARANCE_M, default=0.05,
                   help="suspension compression from static before the bump stop, m")
    p.add_argument("--bump-stop-stiffness-n-per-m", type=BUMP_STOP_STIFFNESS, default=0.0,
                   help="bump-stop spring rate, N/m (0 = no bump stop)")
    p.add_argument("--tyre-damping-ns-per-m", type=TYRE_DAMPING,
                   help="tyre damping c_t at every corner, N s/m (default: the profile's)")


def nonlinear_options(args):
    """The :class:`model.simulate.Nonlinear` of the damper and bump-stop options."""
    from model.simulate import Nonlinear
    return Nonlinear(damper_rebound_ratio=args.damper_rebound_ratio,
                     bump_stop_clearance_m=args.bump_stop_clearance_m,
                     bump_stop_stiffness_n_per_m=args.bump_stop_stiffness_n_per_m)


def tyre_damped(args, params):
    """``params`` with ``--tyre-damping-ns-per-m`` at every corner, if given."""
    from model.simulate import with_tyre_damping
    return with_tyre_damping(params, args.tyre_damping_ns_per_m)


def nonlinear_payload(tyre_contact: str, tyre_damping_ns_per_m: float, nonlinear) -> dict:
    """The nonlinear options as a result states them (``--json``)."""
    return {"tyre_contact": tyre_contact, "tyre_damping_ns_per_m": tyre_damping_ns_per_m,
            "nonlinear": {"damper_rebound_ratio": nonlinear.damper_rebound_ratio,
                          "bump_stop_clearance_m": nonlinear.bump_stop_clearance_m,
                          "bump_stop_stiffness_n_per_m": nonlinear.bump_stop_stiffness_n_per_m,
                          "active": nonlinear.active}}


def road_bump(args):
    """The :class:`model.roads.Bump` of the bump options."""
    from model.roads import Bump
    return Bump(args.height_m, args.length_m, SHAPES[args.shape])


def under_inflation_note(carcass_share: float) -> str:
    """What "35 % under-inflation" means in the study's figures and in ridewatch."""
    from model.parameters import tyre_stiffness_ratio
    from model.study import UNDER_INFLATION_PCT
    ours = float(tyre_stiffness_ratio(UNDER_INFLATION_PCT, carcass_share))
    return (f"the study's \"35 % under-inflation\" is k_t x 0.65; ridewatch's is a "
            f"{UNDER_INFLATION_PCT:g} % drop of gauge pressure, k_t x {ours:.3f} by "
            f"k_t(p) = k_t0 ({carcass_share:g} + {1 - carcass_share:g} p/p0)")


def print_figures(args, payload: dict, text: str) -> None:
    """A physics result: indented JSON (``--json``; the figures are read by people too) or
    ``text``."""
    print_result(args, payload, text, indent=2)
