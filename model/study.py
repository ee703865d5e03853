"""The study reproduced: speed bumps at 8-32 km/h and transfer functions against tyre stiffness.

A bump crossing starts ``lead_s`` before the front wheels reach the bump and
runs until ``settle_s`` after the rear wheels leave it. The performance
measures are taken over a fixed window of ``RMS_WINDOW_S`` from the moment the
front wheels reach the bump, the same at every speed, so that RMS values at
different speeds compare the same exposure time (a window that shrinks with
speed would inflate the RMS of fast crossings).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .frf import FrequencyResponse, frequency_response
from .metrics import METRIC_OUTPUTS, RideMetrics, ride_metrics
from .parameters import VehicleParameters
from .roads import STUDY_BUMPS, STUDY_SPEEDS_KMH, Bump, bump_inputs
from .simulate import Simulation, TyreContact, simulate
from .system import state_space

#: Ride metrics window from the front wheels reaching the bump, s (covers the rear
#: axle's crossing at 8 km/h, 1.9 s later, and 4 s of decay).
RMS_WINDOW_S = 6.0
#: Outputs every bump simulation records (the study's pictures).
BUMP_OUTPUTS = METRIC_OUTPUTS + ("heave", "pitch", "body_acceleration_front_left") + tuple(
    f"wheel_displacement_{c}" for c in ("front_left", "front_right", "rear_left", "rear_right"))
#: The study's amplitude-frequency curves: body displacement and velocity, front and rear wheel.
STUDY_FRF_OUTPUTS = ("heave", "heave_velocity", "wheel_displacement_front_left",
                     "wheel_displacement_rear_left")
STUDY_TYRE_STIFFNESS_SCALES = (1.0, 0.8, 0.65)


def simulate_bump(params: VehicleParameters, bump: Bump, speed_kmh: float, *, fs_hz: float = 1000.0,
                  tyre_contact: TyreContact = "linear", lead_s: float = 0.5,
                  settle_s: float = 3.0, outputs=BUMP_OUTPUTS) -> Simulation:
    """One crossing of a full-width bump at constant speed; front wheels reach it at t = 0.

    The record runs until ``settle_s`` after the rear wheels leave the bump, and at
    least through the metrics window [0, RMS_WINDOW_S].
    """
    crossing_s = (bump.length_m + params.wheelbase_m) / (speed_kmh / 3.6)
    t = np.arange(-lead_s, max(RMS_WINDOW_S + 0.1, crossing_s + settle_s), 1.0 / fs_hz)
    z_r, dz_r = bump_inputs(t, bump, speed_kmh, params.wheelbase_m, t_front_s=0.0)
    return simulate(params, t, z_r, dz_r, outputs=outputs, tyre_contact=tyre_contact)


def bump_metrics(sim: Simulation) -> RideMetrics:
    """:func:`ride_metrics` over the study window [0, RMS_WINDOW_S]."""
    return ride_metrics(sim, (0.0, RMS_WINDOW_S))


@dataclass(frozen=True)
class GridPoint:
    """One cell of the study grid."""

    bump_id: int
    bump: Bump
    speed_kmh: float
    simulation: Simulation
    metrics: RideMetrics


def bump_grid(params: VehicleParameters, *, bumps: dict[int, Bump] = STUDY_BUMPS,
              speeds_kmh=STUDY_SPEEDS_KMH, fs_hz: float = 1000.0,
              tyre_contact: TyreContact = "linear") -> list[GridPoint]:
    """Every bump at every speed, in (bump, speed) order."""
    out = []
    for bump_id, bump in bumps.items():
        for v in speeds_kmh:
            sim = simulate_bump(params, bump, v, fs_hz=fs_hz, tyre_contact=tyre_contact)
            out.append(GridPoint(bump_id, bump, v, sim, bump_metrics(sim)))
    return out


def tyre_stiffness_frf(params: VehicleParameters, scales=STUDY_TYRE_STIFFNESS_SCALES,
                       f_hz=None, outputs=STUDY_FRF_OUTPUTS, input: str = "all") -> FrequencyResponse:
    """Amplitude-frequency curves for all tyres' stiffness scaled by each of ``scales``.

    The input ``all`` lifts the four wheels together (unit road displacement), the
    amplitude-frequency characteristic of the study.
    """
    f_hz = np.linspace(0.1, 20.0, 2000) if f_hz is None else f_hz
    systems = [state_space(params.replace(k_t=tuple(s * k for k in params.k_t))) for s in scales]
    return frequency_response(systems, f_hz, outputs, [input])
