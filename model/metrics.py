"""The study's three performance measures of a simulated record, plus road holding.

* road holding: peak wheel (tyre) deflection ``|z_ui - z_ri|`` per corner, the
  dynamic load coefficient ``DLC_i = RMS(F_ti) / F_static,i`` and the time
  without contact;
* suspension travel (rattle space): peak ``|z_si - z_ui|`` per corner;
* ride comfort: RMS vertical body acceleration, unweighted and ISO 2631-1
  ``W_k``-weighted, with its verbal band, MTVV, VDV and ISO 2631-1's verdict on
  the basic method; at the centre of gravity and where a passenger sits.

A seat at ``(x, y)`` on the body (x forward of the CG, y left of the centre
line, m) moves as the body above a corner does (:mod:`model.system`: a
positive pitch lifts the front, a positive roll the left side)::

    z_seat'' = z_s'' + x theta'' + y phi''

(the same as ``z'' - x theta''`` with x measured rearward of the CG).

Every measure is taken over one stated window ``[t0, t1]`` of the record.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .comfort import ComfortReport, comfort_report
from .parameters import CORNERS, VehicleParameters
from .simulate import Simulation

#: The study's reference levels (spec section 5).
REFERENCE_TYRE_DEFLECTION_M = 0.0508
REFERENCE_SUSPENSION_TRAVEL_M = 0.127
REFERENCE_COMFORT_RMS_MS2 = 0.315


#: Hip point of a front seat behind the front axle, m: 1.3-1.5 m in compact cars and MPVs.
FRONT_SEAT_BEHIND_FRONT_AXLE_M = 1.4
#: Half the distance between the front seats' centres, m (0.7-0.8 m apart).
FRONT_SEAT_HALF_SPACING_M = 0.37


@dataclass(frozen=True)
class Seat:
    """Where a passenger sits on the body: x forward of the CG, y left of the centre line, m."""

    x_m: float
    y_m: float
    name: str = "seat"


def driver_seat(params: VehicleParameters) -> Seat:
    """The driver's seat of a right-hand-drive car (the study's is a UK Vauxhall)."""
    return Seat(params.l1 - FRONT_SEAT_BEHIND_FRONT_AXLE_M, -FRONT_SEAT_HALF_SPACING_M,
                "driver (right-hand drive)")


def seat_acceleration(heave_ms2, pitch_rads2, roll_rads2, seat: Seat) -> np.ndarray:
    """Vertical acceleration at the seat, m/s^2: z_s'' + x theta'' + y phi'' (module doc)."""
    return (np.asarray(heave_ms2) + seat.x_m * np.asarray(pitch_rads2)
            + seat.y_m * np.asarray(roll_rads2))


@dataclass(frozen=True)
class RideMetrics:
    """Performance measures of one record over ``window_s``."""

    window_s: tuple[float, float]
    wheel_deflection_peak_m: Mapping[str, float]
    suspension_travel_peak_m: Mapping[str, float]
    dynamic_load_coefficient: Mapping[str, float]
    time_without_contact_s: Mapping[str, float]
    lift_off: Mapping[str, bool]
    comfort: ComfortReport  #: of the heave acceleration at the CG
    seat: Seat
    seat_comfort: ComfortReport  #: of the vertical acceleration at ``seat``

    def as_dict(self) -> dict:
        """A JSON-ready dict with unit-suffixed keys."""
        return {
            "comfort_cg": self.comfort.as_dict(),
            "comfort_seat": {"seat": self.seat.name, "x_m": self.seat.x_m, "y_m": self.seat.y_m,
                             **self.seat_comfort.as_dict()},
            "wheel_deflection_peak_m": dict(self.wheel_deflection_peak_m),
            "suspension_travel_peak_m": dict(self.suspension_travel_peak_m),
            "body_acceleration_rms_ms2": self.comfort.rms_ms2,
            "body_acceleration_wk_rms_ms2": self.comfort.wk_rms_ms2,
            "comfort": self.comfort.band.label,
            "body_acceleration_wk_mtvv_ms2": self.comfort.mtvv_ms2,
            "crest_factor": self.comfort.crest_factor,
            "rms_window_s": self.window_s[1] - self.window_s[0],
            "rms_window_start_s": self.window_s[0],
            "dynamic_load_coefficient": dict(self.dynamic_load_coefficient),
            "time_without_contact_s": dict(self.time_without_contact_s),
            "lift_off": dict(self.lift_off),
        }


METRIC_OUTPUTS = (tuple(f"tyre_deflection_{c}" for c in CORNERS)
                  + tuple(f"suspension_travel_{c}" for c in CORNERS)
                  + ("heave_acceleration", "pitch_acceleration", "roll_acceleration"))


def ride_metrics(sim: Simulation, window_s: tuple[float, float] | None = None,
                 seat: Seat | None = None) -> RideMetrics:
    """Measures of ``sim`` (simulated with :data:`METRIC_OUTPUTS`) over ``window_s`` (default: all).

    ``seat`` defaults to :func:`driver_seat` of the simulated car.
    """
    t = sim.t_s
    t0, t1 = (t[0], t[-1]) if window_s is None else window_s
    w = (t >= t0) & (t <= t1)
    if w.sum() < 2:
        raise ValueError(f"window {window_s} holds fewer than two samples of the record")
    static = sim.params.static_corner_load_n
    fs_hz = 1.0 / (t[1] - t[0])
    off = {c: (static[i] + sim[f"tyre_force_{c}"][w]) <= 0 for i, c in enumerate(CORNERS)}
    seat = driver_seat(sim.params) if seat is None else seat
    report_window = (float(t[w][0] - t[0]), float(t[w][-1] - t[0]) + 0.5 / fs_hz)
    return RideMetrics(
        window_s=(float(t[w][0]), float(t[w][-1])),
        wheel_deflection_peak_m={c: float(np.max(np.abs(sim[f"tyre_deflection_{c}"][w])))
                                 for c in CORNERS},
        suspension_travel_peak_m={c: float(np.max(np.abs(sim[f"suspension_travel_{c}"][w])))
                                  for c in CORNERS},
        dynamic_load_coefficient={c: float(np.sqrt(np.mean(sim[f"tyre_force_{c}"][w] ** 2))
                                           / static[i]) for i, c in enumerate(CORNERS)},
        time_without_contact_s={c: float(off[c].sum() / fs_hz) for c in CORNERS},
        lift_off={c: bool(off[c].any()) for c in CORNERS},
        comfort=comfort_report(sim["heave_acceleration"], fs_hz, report_window),
        seat=seat,
        seat_comfort=comfort_report(seat_acceleration(
            sim["heave_acceleration"], sim["pitch_acceleration"], sim["roll_acceleration"], seat),
            fs_hz, report_window),
    )
