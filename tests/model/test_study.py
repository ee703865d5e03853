"""The study's bump grid, ride metrics and validation against independent references."""

import numpy as np
import pytest

from model.metrics import METRIC_OUTPUTS, Seat, ride_metrics, seat_acceleration
from model.parameters import CORNERS, ZAFIRA_2001
from model.roads import STUDY_BUMPS, Bump, bump_inputs
from model.simulate import simulate
from model.study import RMS_WINDOW_S, bump_grid, bump_metrics, simulate_bump, tyre_stiffness_frf
from model.validation import compare


def test_slow_crossing_is_quasi_static_the_wheels_follow_the_road():
    """Limiting case: a long smooth hump (20 m haversine at 5 km/h, ~0.07 Hz) deflects nothing."""
    bump = Bump(0.025, 20.0, shape="haversine")
    sim = simulate_bump(ZAFIRA_2001, bump, 5.0, fs_hz=100.0)
    for c in CORNERS:
        assert np.max(np.abs(sim[f"tyre_deflection_{c}"])) < 0.02 * 0.025
        assert np.max(sim[f"wheel_displacement_{c}"]) == pytest.approx(0.025, rel=0.03)


def test_bump_response_scales_linearly_with_height():
    """Linear model: bump 3 (100 mm) gives exactly twice bump 1's (50 mm) deflections."""
    m1 = bump_metrics(simulate_bump(ZAFIRA_2001, STUDY_BUMPS[1], 16.0))
    m3 = bump_metrics(simulate_bump(ZAFIRA_2001, STUDY_BUMPS[3], 16.0))
    for c in CORNERS:
        assert m3.wheel_deflection_peak_m[c] == pytest.approx(2 * m1.wheel_deflection_peak_m[c])
        assert m3.suspension_travel_peak_m[c] == pytest.approx(2 * m1.suspension_travel_peak_m[c])
    assert m3.comfort.rms_ms2 == pytest.approx(2 * m1.comfort.rms_ms2)


def test_full_width_bump_is_left_right_symmetric():
    m = bump_metrics(simulate_bump(ZAFIRA_2001, STUDY_BUMPS[2], 24.0))
    assert m.wheel_deflection_peak_m["front_left"] == pytest.approx(
        m.wheel_deflection_peak_m["front_right"], rel=1e-9)
    assert m.suspension_travel_peak_m["rear_left"] == pytest.approx(
        m.suspension_travel_peak_m["rear_right"], rel=1e-9)


@pytest.mark.slow
def test_lift_off_at_the_front_when_dynamic_load_exceeds_static_load():
    """Spec: static front tyre deflection ~22 mm; the 100 mm bump at 32 km/h asks for more."""
    sim = simulate_bump(ZAFIRA_2001, STUDY_BUMPS[3], 32.0)
    m = bump_metrics(sim)
    static_defl = ZAFIRA_2001.static_tyre_deflection_m[0]
    assert m.wheel_deflection_peak_m["front_left"] > static_defl
    assert m.lift_off["front_left"] and m.time_without_contact_s["front_left"] > 0
    one = bump_metrics(simulate_bump(ZAFIRA_2001, STUDY_BUMPS[3], 32.0, tyre_contact="one-sided"))
    assert one.lift_off["front_left"]
    # the wheel flies instead of being pulled down: it spends time off the road
    assert one.time_without_contact_s["front_left"] > 0.01


def test_metrics_window_and_rms_closed_form():
    """RMS over a stated window of a known signal: a 2 Hz road sine at the front axle only."""
    fs = 500.0
    t = np.arange(0, 20, 1 / fs)
    z = np.zeros((4, t.size))
    z[:2] = 0.01 * np.sin(2 * np.pi * 2.0 * t)
    sim = simulate(ZAFIRA_2001, t, z, outputs=METRIC_OUTPUTS)
    m = ride_metrics(sim, (10.0, 20.0))
    a = sim["heave_acceleration"][t >= 10.0]
    assert m.comfort.rms_ms2 == pytest.approx(np.sqrt(np.mean(a**2)), rel=1e-3)
    # steady sine: RMS = peak / sqrt(2)
    assert m.comfort.rms_ms2 == pytest.approx(np.max(np.abs(a)) / np.sqrt(2), rel=5e-3)
    assert m.window_s[0] == pytest.approx(10.0)
    # DLC of a sine tyre force: amplitude / sqrt(2) / static
    f = sim["tyre_force_front_left"][t >= 10.0]
    assert m.dynamic_load_coefficient["front_left"] == pytest.approx(
        np.max(np.abs(f)) / np.sqrt(2) / ZAFIRA_2001.static_corner_load_n[0], rel=5e-3)


def test_rms_window_is_fixed_across_speeds():
    for v in (8.0, 32.0):
        m = bump_metrics(simulate_bump(ZAFIRA_2001, STUDY_BUMPS[1], v))
        assert m.window_s[1] - m.window_s[0] == pytest.approx(RMS_WINDOW_S, abs=2e-3)


def test_softer_tyres_lower_the_wheel_hop_peak_of_the_transfer_function():
    """The study's comparison: wheel-hop resonance falls with tyre stiffness.

    Tyre deflection / road peaks near the wheel-hop mode; for a fixed body the
    undamped frequency scales as sqrt(k + k_t), a bound the coupled car follows.
    """
    fr = tyre_stiffness_frf(ZAFIRA_2001, scales=(1.0, 0.65), f_hz=np.linspace(3, 15, 1201),
                            outputs=["tyre_deflection_front_left"], input="front_axle")
    peaks = fr.f_hz[np.argmax(np.abs(fr.H[:, :, 0, 0]), axis=1)]
    assert 7.5 < peaks[0] < 9.0
    k, kt = ZAFIRA_2001.k[0], ZAFIRA_2001.k_t[0]
    assert peaks[1] / peaks[0] == pytest.approx(np.sqrt((k + 0.65 * kt) / (k + kt)), rel=0.03)


def test_validation_recovers_a_time_shift_and_reports_errors():
    """A recording made from the model itself, shifted by 0.8 s, with known noise."""
    bump = Bump(0.05, 0.5)
    sim = simulate_bump(ZAFIRA_2001, bump, 8.0, outputs=("body_acceleration_front_left",))
    pred = sim["body_acceleration_front_left"]
    rng = np.random.default_rng(3)
    noise_rms = 0.05
    t_rec = sim.t_s + 0.8  # the logger's clock
    measured = pred + noise_rms * rng.standard_normal(pred.size)
    cmp = compare(t_rec[::2], measured[::2], sim.t_s, pred)  # recorded at half the rate
    assert cmp.lag_s == pytest.approx(-0.8, abs=1e-3)
    # linear interpolation of the half-rate record onto the full-rate clock: every other
    # sample is a mean of two independent noise samples, so RMS = sigma sqrt((1 + 1/2) / 2)
    assert cmp.rms_error == pytest.approx(noise_rms * np.sqrt(0.75), rel=0.05)
    assert cmp.correlation > 0.95
    with pytest.raises(ValueError, match="increase"):
        compare(t_rec[::-1], measured, sim.t_s, pred)


def test_seat_acceleration_at_a_corner_is_the_corner_output_of_the_state_space():
    """z'' + x theta'' + y phi'' at (l1, w_f/2) against the state space's own output row for the
    body above the front-left corner (and (-l2, -w_r/2) for the rear right), on a road that
    excites roll: a bump under the left wheels only."""
    p = ZAFIRA_2001
    t = np.arange(0, 4, 1e-3)
    z_r, _ = bump_inputs(t, Bump(0.05, 0.5), 16.0, p.wheelbase_m)
    z_r[[1, 3]] = 0.0  # right wheels on the flat
    sim = simulate(p, t, z_r, outputs=METRIC_OUTPUTS + ("body_acceleration_front_left",
                                                         "body_acceleration_rear_right"))
    for seat, corner in ((Seat(p.l1, p.w_f / 2), "front_left"),
                         (Seat(-p.l2, -p.w_r / 2), "rear_right")):
        a = seat_acceleration(sim["heave_acceleration"], sim["pitch_acceleration"],
                              sim["roll_acceleration"], seat)
        np.testing.assert_allclose(a, sim[f"body_acceleration_{corner}"], atol=1e-9)
    assert np.max(np.abs(sim["roll_acceleration"])) > 0.1


def test_comfort_where_the_driver_sits_differs_from_the_cg():
    """The driver sits ahead of the study car's CG: pitch adds to heave there over a bump."""
    m = bump_metrics(simulate_bump(ZAFIRA_2001, STUDY_BUMPS[1], 16.0))
    assert m.seat.x_m == pytest.approx(ZAFIRA_2001.l1 - 1.4) and m.seat.y_m == -0.37
    assert m.seat_comfort.wk_rms_ms2 > 1.05 * m.comfort.wk_rms_ms2
    assert m.comfort.additional_methods_required and m.seat_comfort.additional_methods_required


def test_both_readings_of_the_bump_equation_side_by_side():
    """Peak a/2 (the figures) and peak a (the text): linear tyres respond exactly twice as much
    to the second (superposition)."""
    grid = bump_grid(ZAFIRA_2001, bumps={3: STUDY_BUMPS[3]}, speeds_kmh=(32.0,))
    figures, text = grid
    assert (figures.reading, text.reading) == ("figures", "text")
    assert np.max(figures.simulation.z_r) == pytest.approx(0.05, rel=1e-4)
    assert np.max(text.simulation.z_r) == pytest.approx(0.10, rel=1e-4)
    for c in CORNERS:
        assert text.metrics.wheel_deflection_peak_m[c] == pytest.approx(
            2 * figures.metrics.wheel_deflection_peak_m[c], rel=1e-9)
    assert text.metrics.comfort.wk_rms_ms2 == pytest.approx(2 * figures.metrics.comfort.wk_rms_ms2)
