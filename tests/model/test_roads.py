"""Road inputs against closed forms (bump shapes, band integrals of ISO 8608 PSDs),
second methods (Welch PSD and coherence estimates, finite differences) and symmetry."""

import numpy as np
import pytest
from scipy import signal

from model.parameters import ParameterError
from model.roads import (
    BUMP_SHAPES,
    FIELD_BUMP,
    FIELD_BUMP_WIDTH_M,
    FIELD_SPEED_KMH,
    STUDY_BUMPS,
    STUDY_SPEEDS_KMH,
    Bump,
    bump_inputs,
    bump_profile,
    distance_from_speed,
    iso8608_gd_n0_m3,
    road_inputs_from_tracks,
    road_psd,
    synthesize_tracks,
    track_coherence,
)

WHEELBASE_M = 4.13  # l1 + l2 of the study's car
N0 = 0.1
BAND = (0.01, 5.0)
DX_M = 0.05
LONG_M = 20_000.0  # a long track: 400k points, Welch with ~200 segments of 205 m


# --- bumps ----------------------------------------------------------------------------

def test_study_grid_is_the_spec():
    assert [(b.length_m, b.height_m, b.shape) for b in STUDY_BUMPS.values()] == [
        (0.5, 0.050, "paper"), (0.5, 0.070, "paper"), (0.5, 0.100, "paper")]
    assert STUDY_SPEEDS_KMH == (8, 11, 16, 24, 32)
    field = (FIELD_BUMP.length_m, FIELD_BUMP.height_m, FIELD_BUMP_WIDTH_M, FIELD_SPEED_KMH)
    assert field == (0.5, 0.05, 5.8, 8)


@pytest.mark.parametrize("speed_kmh", STUDY_SPEEDS_KMH)
def test_paper_bump_is_the_studys_half_period_sine(speed_kmh):
    """u(t) = (a/2) sin(2 pi F_p t), F_p = v / (2L), for t in [0, L/v): peak a/2, duration L/v."""
    bump, t_front = STUDY_BUMPS[3], 0.3
    v = speed_kmh / 3.6
    t = np.linspace(0.0, 3.0, 300_001)
    z_r, _ = bump_inputs(t, bump, speed_kmh, WHEELBASE_M, t_front_s=t_front)
    tau = t - t_front
    on = (tau >= 0) & (tau < bump.length_m / v)
    phase = 2 * np.pi * v / (2 * bump.length_m) * tau
    expected = np.where(on, bump.height_m / 2 * np.sin(phase), 0.0)
    np.testing.assert_allclose(z_r[0], expected, atol=1e-12)
    assert z_r[0].max() == pytest.approx(bump.height_m / 2, rel=1e-6)
    support = t[z_r[0] > 0]
    assert support[-1] - support[0] == pytest.approx(bump.length_m / v, abs=2 * (t[1] - t[0]))


@pytest.mark.parametrize("shape", BUMP_SHAPES)
def test_axles_see_the_same_bump_rear_later_by_wheelbase_over_v(shape):
    bump, speed_kmh = Bump(0.07, 0.5, shape), 16.0
    delay_s = WHEELBASE_M / (speed_kmh / 3.6)
    t = np.linspace(0.0, 2.0, 4001)
    z_r, dz_r = bump_inputs(t, bump, speed_kmh, WHEELBASE_M, t_front_s=0.1)
    z_shifted, dz_shifted = bump_inputs(t - delay_s, bump, speed_kmh, WHEELBASE_M, t_front_s=0.1)
    for out in (z_r, dz_r):
        np.testing.assert_array_equal(out[0], out[1])
        np.testing.assert_array_equal(out[2], out[3])
    np.testing.assert_allclose(z_r[2], z_shifted[0], atol=1e-12)
    np.testing.assert_allclose(dz_r[2], dz_shifted[0], atol=1e-9)
    assert t[z_r[2] > 0][0] == pytest.approx(0.1 + delay_s, abs=t[1] - t[0])


@pytest.mark.parametrize("shape, peak, area", [
    ("paper", 0.5, 1 / np.pi),          # (a/2) sin: area a L / pi
    ("half_sine", 1.0, 2 / np.pi),      # a sin: area 2 a L / pi
    ("haversine", 1.0, 0.5),            # a/2 (1 - cos): area a L / 2
    ("plateau", 1.0, 1 - 0.2),          # trapezoid, ramps r L: area a L (1 - r)
])
def test_bump_shapes_peak_area_and_analytic_slope(shape, peak, area):
    """Peak (units of a) and area (units of a L) in closed form; slope against a central
    difference."""
    bump = Bump(0.1, 0.6, shape, ramp_fraction=0.2)
    x = np.linspace(-0.2, 0.8, 200_001)
    z, dz_dx = bump_profile(x, bump)
    assert z.max() == pytest.approx(peak * bump.height_m, rel=1e-6)
    assert np.trapezoid(z, x) == pytest.approx(area * bump.height_m * bump.length_m, rel=1e-6)
    assert z[x < 0].max() == z[x >= bump.length_m].max() == 0.0
    dx = x[1] - x[0]
    # away from the slope's jumps (ends of the bump, ends of the plateau ramps)
    kinks = np.array([0.0, 0.2, 0.8, 1.0]) * bump.length_m
    smooth = np.min(np.abs(x[:, None] - kinks), axis=1) > 3 * dx
    np.testing.assert_allclose(np.gradient(z, dx)[smooth], dz_dx[smooth], atol=1e-6)
    if shape == "plateau":  # flat top of length (1 - 2 r) L
        assert np.ptp(x[z == bump.height_m]) == pytest.approx(0.6 * bump.length_m, abs=2 * dx)


@pytest.mark.parametrize("field, kwargs", [
    ("height_m", dict(height_m=-0.05, length_m=0.5)),
    ("length_m", dict(height_m=0.05, length_m=0.0)),
    ("shape", dict(height_m=0.05, length_m=0.5, shape="sinus")),
    ("ramp_fraction", dict(height_m=0.05, length_m=0.5, shape="plateau", ramp_fraction=0.7)),
])
def test_bad_bump_names_the_field(field, kwargs):
    with pytest.raises(ParameterError) as err:
        Bump(**kwargs)
    assert err.value.field == field


# --- ISO 8608 -------------------------------------------------------------------------

def test_class_geometric_means_are_iso8608s():
    """ISO 8608 road classification table (geometric means of G_d(n0), 10^-6 m^3): A 16 ...
    H 262 144."""
    table = [16, 64, 256, 1024, 4096, 16384, 65536, 262144]
    assert [iso8608_gd_n0_m3(c) / 1e-6 for c in "ABCDEFGH"] == pytest.approx(table, rel=1e-12)
    assert road_psd(N0, "C") == pytest.approx(256e-6)
    assert road_psd(1.0, "C", waviness=2.0) == pytest.approx(256e-6 / 100)  # (1 / 0.1)^-2
    with pytest.raises(ParameterError, match="road_class"):
        iso8608_gd_n0_m3("J")


@pytest.fixture(scope="module")
def long_tracks():
    return synthesize_tracks(LONG_M, "C", seed=7, dx_m=DX_M, band_cpm=BAND)


def _welch(z, nperseg=4096):
    return signal.welch(z, fs=1 / DX_M, nperseg=nperseg)  # one-sided, m^2 / (cycles/m)


def test_welch_psd_of_both_tracks_matches_gd_over_the_band(long_tracks):
    """Welch estimate averaged in 1/3-octave bands within 10 % of G_d(n) from 0.05 to 4 cycles/m."""
    n, psd = _welch(long_tracks.z_m)
    edges = 0.05 * 2.0 ** (np.arange(19) / 3)
    edges = edges[edges <= 4.0]
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (n >= lo) & (n < hi)
        ratio = psd[:, sel].mean(axis=1) / road_psd(n[sel], "C").mean()
        np.testing.assert_allclose(ratio, 1.0, atol=0.10,
                                   err_msg=f"band {lo:.3g}-{hi:.3g} cycles/m")


def _band_variance(gd_n0, w, n1, n2):
    """Integral of G_d(n0) (n/n0)^-w over [n1, n2]: G_d(n0) n0^w (n2^(1-w) - n1^(1-w)) / (1 - w)."""
    if w == 2:
        return gd_n0 * N0**2 * (1 / n1 - 1 / n2)
    return gd_n0 * N0**w * (n2 ** (1 - w) - n1 ** (1 - w)) / (1 - w)


@pytest.mark.parametrize("waviness", [1.5, 2.0, 2.5])
def test_variance_is_the_integral_of_the_psd_over_the_band(waviness, long_tracks):
    tracks = long_tracks if waviness == 2.0 else synthesize_tracks(
        LONG_M, "C", waviness, seed=3, dx_m=DX_M, band_cpm=BAND)
    expected = _band_variance(256e-6, waviness, *BAND)
    left, right = tracks.z_m.var(axis=1)
    assert left == pytest.approx(expected, rel=0.005)  # pure random phase: the Riemann sum
    assert right == pytest.approx(expected, rel=0.05)  # mixed phases scatter about it


@pytest.mark.parametrize("waviness", [1.5, 2.5])
def test_waviness_recovered_by_log_log_fit(waviness):
    tracks = synthesize_tracks(LONG_M, "B", waviness, seed=11, dx_m=DX_M, band_cpm=BAND)
    n, psd = _welch(tracks.z_m[0])
    sel = (n >= 0.05) & (n <= 4.0)
    slope, intercept = np.polyfit(np.log10(n[sel]), np.log10(psd[sel]), 1)
    assert -slope == pytest.approx(waviness, abs=0.05)
    assert 10 ** (intercept + slope * np.log10(N0)) == pytest.approx(64e-6, rel=0.1)


def test_each_class_is_four_times_the_variance_of_the_last():
    """Same seed: amplitudes scale with sqrt(G_d(n0)) = 2 per class, variance with 4."""
    tracks = [synthesize_tracks(500.0, c, seed=5, dx_m=DX_M) for c in "ABCDEFGH"]
    for lower, upper in zip(tracks[:-1], tracks[1:]):
        np.testing.assert_allclose(upper.z_m, 2 * lower.z_m, rtol=1e-12, atol=1e-15)
        assert upper.z_m.var() / lower.z_m.var() == pytest.approx(4.0)


def test_track_coherence_is_the_documented_model(long_tracks):
    """Welch magnitude-squared coherence of the tracks against gamma(n)^2 = exp(-2 n / n_c)."""
    n, coh = signal.coherence(*long_tracks.z_m, fs=1 / DX_M, nperseg=4096)
    sel = (n >= 0.02) & (n <= 1.0)
    np.testing.assert_allclose(coh[sel], track_coherence(n[sel], 0.1) ** 2, atol=0.1)
    assert coh[sel & (n < 0.03)].mean() > 0.45 and coh[sel & (n > 0.5)].mean() < 0.02


@pytest.mark.parametrize("cutoff, low, high", [(np.inf, 1.0, 1.0), (0.0, 0.0, 0.0)])
def test_coherence_limits_identical_and_independent_tracks(cutoff, low, high):
    tracks = synthesize_tracks(5000.0, "C", seed=2, dx_m=DX_M, coherence_cutoff_cpm=cutoff)
    n, coh = signal.coherence(*tracks.z_m, fs=1 / DX_M, nperseg=2048)
    sel = (n >= 0.02) & (n <= 4.0)
    assert coh[sel & (n < 0.2)].mean() == pytest.approx(low, abs=0.05)
    assert coh[sel & (n > 1.0)].mean() == pytest.approx(high, abs=0.05)


def test_track_slope_is_the_derivative_of_the_height():
    tracks = synthesize_tracks(200.0, "D", seed=1, dx_m=0.01)
    fd = np.gradient(tracks.z_m, tracks.dx_m, axis=1)
    rel = np.sqrt(np.mean((fd - tracks.dz_dx) ** 2)) / tracks.dz_dx.std()
    assert rel < 0.01  # central differences lose (2 pi n dx)^2 / 6 < 1.7 % at 5 cycles/m


# --- tracks under the wheels ----------------------------------------------------------

def test_constant_speed_is_the_time_shifted_track():
    """At 36 km/h and 100 Hz the 4 m wheelbase is 40 samples; front wheels on grid points."""
    tracks = synthesize_tracks(1000.0, "C", seed=4, dx_m=0.1)
    t = np.arange(5000) / 100.0
    x = distance_from_speed(t, 36.0)
    np.testing.assert_allclose(x, 10.0 * t, rtol=1e-12)
    z_r, dz_r = road_inputs_from_tracks(x, tracks, 4.0, 36.0)
    np.testing.assert_allclose(z_r[:2], tracks.z_m[:, :5000], atol=1e-12)
    np.testing.assert_allclose(dz_r[:2], 10.0 * tracks.dz_dx[:, :5000], rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(z_r[2:, 40:], z_r[:2, :-40], atol=1e-12)
    # before the rear axle reaches x = 0 it is on the end of the periodic track
    np.testing.assert_allclose(z_r[2:, :40], tracks.z_m[:, -40:], atol=1e-12)


def test_speed_ramp_maps_distance_and_rates():
    """v = 20 -> 80 km/h linearly: x = v0 t + a t^2 / 2 (trapezoid exact), dz_r/dt vs finite
    differences."""
    tracks = synthesize_tracks(200.0, "C", seed=9)
    t = np.arange(60_000) / 10_000.0
    v_kmh = 20.0 + 10.0 * t
    x = distance_from_speed(t, v_kmh)
    np.testing.assert_allclose(x, (20.0 * t + 5.0 * t**2) / 3.6, rtol=1e-12, atol=1e-12)
    z_r, dz_r = road_inputs_from_tracks(x, tracks, WHEELBASE_M, v_kmh)
    z_track, _ = tracks.at(x[20_000])
    np.testing.assert_allclose(z_r[:2, 20_000], z_track, atol=1e-15)
    # central differences lose (2 pi n v dt)^2 / 6 < 0.8 % at 5 cycles/m
    fd = np.gradient(z_r, t, axis=1)
    assert np.sqrt(np.mean((fd - dz_r) ** 2)) / dz_r.std() < 0.005
