"""Ride metrics per window from the Kalman filter against the simulation's truth: the same
drive simulated twice with the same seed (identical road and response), once with the sensor
noise of the spec and once practically noise-free, whose channels are then the truth (the
accelerometer reads ddz_s above the corner, the DTPS g_p (z_r - z_u))."""

from __future__ import annotations

import numpy as np
import pytest

from detectors.identification import identify_window
from detectors.ride import corner_ride_metrics
from detectors.windows import analysis_windows
from model.comfort import comfort_report
from model.parameters import ZAFIRA_2001
from model.sensors import RoadSegment, SensorNoise, simulate_drive

SPEEDS = ([0, 75, 150], [50, 90, 70])


def _drive(road_class: str, noise: SensorNoise = SensorNoise()):
    return simulate_drive(ZAFIRA_2001, 150.0, SPEEDS, rate_hz=200.0, seed=7, noise=noise,
                          roads=[RoadSegment(0, road_class, 2.0, 3)])


@pytest.fixture(scope="module")
def rough():
    noisy = analysis_windows(_drive("D"))
    quiet = SensorNoise(accelerometer_ms2_rthz=1e-9, dtps_kpa_rthz=1e-9)
    clean = analysis_windows(_drive("D", quiet))
    metrics = [corner_ride_metrics(w, ZAFIRA_2001, identify_window(w, ZAFIRA_2001)["front_left"])
               for w in noisy]
    return metrics, clean


def test_comfort_and_tyre_deflection_agree_with_the_truth(rough):
    metrics, clean = rough
    g_p = ZAFIRA_2001.dtps_gain_kpa_per_m()
    for m, w in zip(metrics, clean):
        truth_wk = comfort_report(w.acceleration_ms2["front_left"], w.rate_hz,
                                  (2.0, w.end_s - w.start_s))
        assert m["comfort_wk_rms_ms2"] == pytest.approx(truth_wk.wk_rms_ms2, rel=0.02)
        truth_peak = np.max(np.abs(w.pressure_kpa["front_left"][400:])) / g_p
        # the filter runs at 50 Hz: sampled peaks fall up to ~20 % short of the 200 Hz truth
        assert 0.7 * truth_peak < m["tyre_deflection_peak_m"] < 1.1 * truth_peak
        assert 0.005 < m["suspension_travel_peak_m"] < 0.15
        assert 0.0 <= m["near_lift_off_s"] <= 28.0 and 0.5 < m["nis_mean"] < 2.0


def test_a_smooth_road_never_comes_near_lift_off():
    w = analysis_windows(_drive("A"))[0]
    m = corner_ride_metrics(w, ZAFIRA_2001, identify_window(w, ZAFIRA_2001)["front_left"])
    assert m["near_lift_off_s"] == 0.0
    assert m["min_contact_force_n"] > 0.5 * ZAFIRA_2001.static_corner_load_n[0]
    assert m["comfort_wk_rms_ms2"] < 0.3
