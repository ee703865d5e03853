"""The study reproduced: speed bumps at 8-32 km/h and transfer functions against tyre stiffness.

Two readings of the study's bump equation are run side by side
(:data:`BUMP_READINGS`): its text writes the input as ``u(t) = (a/2) sin(2 pi F_p t)``
over ``t in [0, L/v]`` with ``F_p = v / (2 L)``, a half sine of peak ``a/2``, which is
what its figures show; a bump "of height a" read literally is a half sine of
peak ``a``. With linear tyres the second is exactly twice the first; with
one-sided tyres, bump stops or a comfort band it is not.

"35 % under-inflation": the study's figures lower the tyre stiffness to
``k_t x 0.65``. ridewatch states tyre faults as a drop of gauge pressure (as
tyre-pressure monitors do) and maps it through ``k_t(p) = k_t0 (alpha + (1 - alpha) p/p0)``
(:func:`model.parameters.tyre_stiffness_ratio`): a 35 % pressure drop is
``k_t x 0.755`` and ``k_t x 0.65`` is a 50 % drop. The tyre-stiffness curves
(:func:`tyre_stiffness_frf`) show the study's scales and ridewatch's 35 %.

A bump crossing starts ``lead_s`` before the front wheels reach the bump and
runs until ``settle_s`` after the rear wheels leave it. The performance
measures are taken over a fixed window of ``RMS_WINDOW_S`` from the moment the
front wheels reach the bump, the same at every speed, so that RMS values at
different speeds compare the same exposure time (a window that shrinks with
speed would inflate the RMS of fast crossings).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from .frf import FrequencyResponse, frequency_response
from .metrics import METRIC_OUTPUTS, RideMetrics, Seat, ride_metrics
from .parameters import VehicleParameters, tyre_stiffness_ratio
from .roads import STUDY_BUMPS, STUDY_SPEEDS_KMH, Bump, bump_inputs
from .simulate import LINEAR, Integrator, Nonlinear, Simulation, TyreContact, simulate
from .system import state_space

#: Ride metrics window from the front wheels reaching the bump, s (covers the rear
#: axle's crossing at 8 km/h, 1.9 s later, and 4 s of decay).
RMS_WINDOW_S = 6.0
#: Outputs every bump simulation records (the study's pictures).
BUMP_OUTPUTS = METRIC_OUTPUTS + ("heave", "pitch", "body_acceleration_front_left") + tuple(
    f"wheel_displacement_{c}" for c in ("front_left", "front_right", "rear_left", "rear_right"))
#: The study's amplitude-frequency curves (body displacement and velocity, front and rear
#: wheel) and the DTPS output, the tyre deflection the pressure sensor sees.
STUDY_FRF_OUTPUTS = ("heave", "heave_velocity", "wheel_displacement_front_left",
                     "wheel_displacement_rear_left", "dtps_pressure_front_left")
#: The study's tyre stiffness scales; its "35 % under-inflation" is k_t x 0.65.
STUDY_TYRE_STIFFNESS_SCALES = (1.0, 0.8, 0.65)
#: ridewatch's 35 % under-inflation: a 35 % drop of gauge pressure.
UNDER_INFLATION_PCT = 35.0
#: The readings of the study's bump equation: name -> (bump shape, what it is).
BUMP_READINGS: dict[str, tuple[str, str]] = {
    "figures": ("paper", "peak a/2, as the study's equation and figures have it"),
    "text": ("half_sine", "peak a, a bump of height a as the study's text says"),
}


def simulate_bump(params: VehicleParameters, bump: Bump, speed_kmh: float, *, fs_hz: float = 1000.0,
                  tyre_contact: TyreContact = "linear", lead_s: float = 0.5,
                  settle_s: float = 3.0, outputs=BUMP_OUTPUTS,
                  nonlinear: Nonlinear = LINEAR, integrator: Integrator = "rk45") -> Simulation:
    """One crossing of a full-width bump at constant speed; front wheels reach it at t = 0.

    The record runs until ``settle_s`` after the rear wheels leave the bump, and at
    least through the metrics window [0, RMS_WINDOW_S]. ``tyre_contact``, ``nonlinear``,
    ``integrator``: :func:`model.simulate.simulate`.
    """
    crossing_s = (bump.length_m + params.wheelbase_m) / (speed_kmh / 3.6)
    t = np.arange(-lead_s, max(RMS_WINDOW_S + 0.1, crossing_s + settle_s), 1.0 / fs_hz)
    z_r, dz_r = bump_inputs(t, bump, speed_kmh, params.wheelbase_m, t_front_s=0.0)
    return simulate(params, t, z_r, dz_r, outputs=outputs, tyre_contact=tyre_contact,
                    nonlinear=nonlinear, integrator=integrator)


def bump_metrics(sim: Simulation, seat: Seat | None = None) -> RideMetrics:
    """:func:`ride_metrics` over the study window [0, RMS_WINDOW_S] (seat: the driver's)."""
    return ride_metrics(sim, (0.0, RMS_WINDOW_S), seat)


@dataclass(frozen=True)
class GridPoint:
    """One cell of the study grid: a bump, a speed and a reading of the bump equation."""

    bump_id: int
    bump: Bump
    speed_kmh: float
    simulation: Simulation
    metrics: RideMetrics
    reading: str = "figures"  #: a key of BUMP_READINGS


def bump_grid(params: VehicleParameters, *, bumps: dict[int, Bump] = STUDY_BUMPS,
              speeds_kmh=STUDY_SPEEDS_KMH, readings=tuple(BUMP_READINGS), fs_hz: float = 1000.0,
              tyre_contact: TyreContact = "linear", nonlinear: Nonlinear = LINEAR,
              integrator: Integrator = "rk4") -> list[GridPoint]:
    """Every bump at every speed in every reading, in (bump, speed, reading) order.

    A bump's ``shape`` is replaced by each reading's (:data:`BUMP_READINGS`). With a nonlinear
    option the 30 crossings are integrated by fixed-step RK4 (measured 1.5 s each, 42 s for
    the grid; ``solve_ivp``'s RK45, ``simulate bump``'s, takes 3.5 s), which agrees with RK45
    to 1e-5 of each output's range (:mod:`model.fixed_step`).
    """
    out = []
    for bump_id, bump in bumps.items():
        for v in speeds_kmh:
            for reading in readings:
                read = dataclasses.replace(bump, shape=BUMP_READINGS[reading][0])
                sim = simulate_bump(params, read, v, fs_hz=fs_hz, tyre_contact=tyre_contact,
                                    nonlinear=nonlinear, integrator=integrator)
                out.append(GridPoint(bump_id, read, v, sim, bump_metrics(sim), reading))
    return out


def frf_tyre_stiffness_scales(params: VehicleParameters) -> tuple[float, ...]:
    """The study's k_t scales and ridewatch's 35 % pressure drop (k_t(p)), descending."""
    ours = float(tyre_stiffness_ratio(UNDER_INFLATION_PCT, params.tyre_carcass_share))
    return tuple(sorted(set(STUDY_TYRE_STIFFNESS_SCALES) | {ours}, reverse=True))


def tyre_stiffness_frf(params: VehicleParameters, scales=None, f_hz=None,
                       outputs=STUDY_FRF_OUTPUTS, input: str = "all") -> FrequencyResponse:
    """Amplitude-frequency curves for all tyres' stiffness scaled by each of ``scales``.

    ``scales`` default :func:`frf_tyre_stiffness_scales`. The input ``all`` lifts the
    four wheels together (unit road displacement), the amplitude-frequency
    characteristic of the study.
    """
    scales = frf_tyre_stiffness_scales(params) if scales is None else scales
    f_hz = np.linspace(0.1, 20.0, 2000) if f_hz is None else f_hz
    systems = [state_space(params.replace(k_t=tuple(s * k for k in params.k_t))) for s in scales]
    return frequency_response(systems, f_hz, outputs, [input])
