"""Ride metrics of one window at one corner from the Kalman filter (model.kalman).

The window's decimated channels ``y = [a_i, dp_i]`` (m/s^2, kPa at 200 Hz) run through the
steady-state Kalman filter of the 7-DOF model (:func:`model.kalman.run_kalman`, causal: the
smoother doubles the cost and barely moves these metrics, whose channels are zero-phase
filtered before)
with the window's *identified* vehicle: the corner's tyre stiffness and damper ratios and the
DTPS gain ``g_p`` from :mod:`detectors.identification`, on a road
of the identified level ``G_d(n0)`` and waviness, at the window's mean speed (measured, or
estimated by the identification for a car without a speed channel). So the filter is
not biased by a fault, a payload or a road change that the identification has already seen.
For cost, the filter runs at ``KALMAN_RATE_HZ`` and its model is rounded to coarse grids
(below) so that like windows share a cached model: building one (Van Loan, DARE, smoother
gains) costs more than filtering a window.

Per corner (:func:`model.kalman.ride_metrics`, after the filter's 2 s burn-in):

* ``comfort_wk_rms_ms2``: ISO 2631-1 W_k-weighted RMS of the estimated vertical body
  acceleration above the corner (and ``body_acceleration_rms_ms2`` unweighted);
* ``suspension_travel_peak_m``, ``tyre_deflection_peak_m``: peaks of the estimated |z_s - z_u|
  and |z_r - z_u|;
* ``dynamic_load_coefficient``: RMS(F_t) / F_static; ``near_lift_off_s``: time with the
  estimated contact force below 10 % of the static load; ``min_contact_force_n``;
* ``nis_mean``: the filter's mean normalised innovation squared (about 1 per channel when the
  model fits the window).
"""

from __future__ import annotations

import numpy as np
import scipy.signal

from model.kalman import RoadModel, Sensors, ride_metrics, run_kalman
from model.parameters import VehicleParameters

from .identification import CornerIdentification, Theta, corner_parameters
from .windows import Window

#: Rate the filter runs at, Hz (the window's 200 Hz decimated by 4: ride content is below 20 Hz).
KALMAN_RATE_HZ = 50.0
#: Grids the filter's model is rounded to (log steps), so that windows of one vehicle in like
#: conditions share one cached model (model.kalman caches models and gains by their arguments):
#: the corner's tyre stiffness and damper ratios and g_p 10 % (the spring and the sprung mass
#: stay the profile's: they shape the body band, little of the metrics), road level a factor
#: 2, waviness 0.25, speed 10 % (the metrics follow the measured channels, not these settings).
RATIO_GRID = 0.1
ROAD_GRID = np.log(2.0)
WAVINESS_GRID = 0.25
SPEED_GRID = 0.1
_WAVINESS_RANGE = (1.0, 3.0)


def _rounded(x: float, step: float) -> float:
    return float(step * np.round(x / step))


def corner_ride_metrics(window: Window, params: VehicleParameters,
                        result: CornerIdentification) -> dict[str, float] | None:
    """The module's metrics at ``result.position`` for a usable identification, else None."""
    if not result.usable:
        return None
    # a usable identification carries its fit, its speed and every estimate (identify_corner)
    assert (result.theta is not None and result.mean_speed_kmh is not None
            and result.dtps_gain_kpa_per_mm is not None and result.road_gd_n0_m3 is not None
            and result.waviness is not None)
    p = result.position
    theta = [_rounded(result.theta[Theta.LOG_TYRE_STIFFNESS_RATIO], RATIO_GRID),
             _rounded(result.theta[Theta.LOG_DAMPER_RATIO], RATIO_GRID), 0.0, 0.0]
    g_p = float(np.exp(_rounded(np.log(result.dtps_gain_kpa_per_mm.value), RATIO_GRID)))
    vehicle = corner_parameters(params, p, theta).replace(dtps_gain_kpa_per_mm=g_p)
    waviness = float(np.clip(_rounded(result.waviness.value, WAVINESS_GRID), *_WAVINESS_RANGE))
    gd_n0_m3 = float(np.exp(_rounded(np.log(result.road_gd_n0_m3.value), ROAD_GRID)))
    road = RoadModel(gd_n0_m3=gd_n0_m3, waviness=waviness)
    factor = int(round(window.rate_hz / KALMAN_RATE_HZ))
    sensors = window.sensors_at(p)
    y = scipy.signal.decimate(np.stack([window.channel(sensor, p) for sensor in sensors]),
                              factor, ftype="fir", axis=1, zero_phase=True)
    speed = float(np.exp(_rounded(np.log(max(result.mean_speed_kmh, 1.0)), SPEED_GRID)))
    kf = run_kalman(y, window.rate_hz / factor, speed, vehicle,
                    Sensors(accelerometers=(p,) if "accelerometer" in sensors else (),
                            dtps=(p,) if "tyre_pressure" in sensors else ()), road, smooth=False)
    m = ride_metrics(kf)
    comfort = m.comfort[p]
    return {"comfort_wk_rms_ms2": float(comfort.wk_rms_ms2),
            "body_acceleration_rms_ms2": float(comfort.rms_ms2),
            "suspension_travel_peak_m": m.suspension_travel_peak_m[p],
            "tyre_deflection_peak_m": m.tyre_deflection_peak_m[p],
            "dynamic_load_coefficient": m.dynamic_load_coefficient[p],
            "near_lift_off_s": m.near_lift_off_s[p],
            "min_contact_force_n": m.min_contact_force_n[p],
            "nis_mean": float(kf.nis[kf.burn_in:].mean())}
