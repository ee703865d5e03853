"""ISO 2631-1 comfort figures against the standard's published table, closed forms for
sines (RMS, running RMS, crest factor) and the analogue response as second method."""

import numpy as np
import pytest
from scipy import signal

from model.comfort import (
    comfort_band,
    comfort_report,
    crest_factor,
    mtvv,
    rms,
    running_rms,
    vdv,
    wk_response,
    wk_rms,
    wk_sos,
    wk_weight,
)
from model.parameters import ParameterError

# ISO 2631-1:1997, Table 3 "Principal frequency weightings in one-third octaves", column W_k
# (factor x 1000), one-third-octave bands 0.1 to 400 Hz at their nominal centre frequencies.
# Kept as printed: the number of digits sets the rounding unit of each entry.
ISO2631_TABLE3_WK = {
    0.1: "31.2", 0.125: "48.6", 0.16: "79.0", 0.2: "121", 0.25: "182", 0.315: "263", 0.4: "352",
    0.5: "418", 0.63: "459", 0.8: "477", 1.0: "482", 1.25: "484", 1.6: "494", 2.0: "531",
    2.5: "631", 3.15: "804", 4.0: "967", 5.0: "1039", 6.3: "1054", 8.0: "1036", 10.0: "988",
    12.5: "902", 16.0: "768", 20.0: "636", 25.0: "513", 31.5: "405", 40.0: "314", 50.0: "246",
    63.0: "186", 80.0: "132", 100.0: "88.7", 125.0: "54.0", 160.0: "28.5", 200.0: "15.2",
    250.0: "7.90", 315.0: "3.98", 400.0: "1.95",
}


def test_wk_matches_iso2631_table3():
    """|W_k| within one unit of the table's last printed digit, and within 0.03 dB, at all 37
    bands."""
    f_hz = np.array(list(ISO2631_TABLE3_WK))
    table = np.array([float(v) for v in ISO2631_TABLE3_WK.values()])
    unit = np.array([10.0 ** -len(v.partition(".")[2]) for v in ISO2631_TABLE3_WK.values()])
    exact = 1000 * np.abs(wk_response(f_hz))
    assert np.all(np.abs(exact - table) <= unit), dict(zip(f_hz, exact - table))
    assert np.max(np.abs(20 * np.log10(exact / table))) < 0.03


@pytest.mark.parametrize("fs_hz, f_max_hz, max_db, max_deg", [
    (1000.0, 80.0, 0.15, 1.5),   # the simulator's rate: good over the whole comfort band
    (400.0, 20.0, 0.05, 4.0),
])
def test_sos_filter_follows_the_analogue_weighting(fs_hz, f_max_hz, max_db, max_deg):
    f = np.geomspace(0.1, f_max_hz, 300)
    _, h = signal.sosfreqz(wk_sos(fs_hz), f, fs=fs_hz)
    ratio = h / wk_response(f)
    assert np.max(np.abs(20 * np.log10(np.abs(ratio)))) < max_db
    assert np.max(np.abs(np.degrees(np.angle(ratio)))) < max_deg


SINE_HZ = np.array([0.5, 1.0, 2.0, 4.0, 8.0, 12.5, 20.0, 40.0])


@pytest.mark.parametrize("fs_hz, rel", [(100.0, 1e-4), (1000.0, 1e-6)])
def test_weighted_rms_of_sines_is_amplitude_over_root2_times_wk(fs_hz, rel):
    """a_w = A / sqrt(2) |W_k(f)|, in the steady state (after 10 s), for sines up to 0.4 fs."""
    t = np.arange(int(60 * fs_hz)) / fs_hz
    amplitude = np.linspace(0.5, 2.0, SINE_HZ.size)[:, None]
    acc = amplitude * np.sin(2 * np.pi * SINE_HZ[:, None] * t)
    steady = wk_weight(acc, fs_hz)[:, t >= 10.0]
    expected = amplitude[:, 0] / np.sqrt(2) * np.abs(wk_response(SINE_HZ))
    np.testing.assert_allclose(rms(steady), expected, rtol=rel)
    # the whole record, start-up included, differs only by the transient's share
    np.testing.assert_allclose(wk_rms(acc, fs_hz), expected, rtol=0.02)


def test_sos_weighting_of_sines_at_1khz():
    fs_hz = 1000.0
    t = np.arange(int(30 * fs_hz)) / fs_hz
    acc = np.sin(2 * np.pi * SINE_HZ[:, None] * t)
    steady = wk_weight(acc, fs_hz, method="sos")[:, t >= 10.0]
    np.testing.assert_allclose(rms(steady), np.abs(wk_response(SINE_HZ)) / np.sqrt(2), rtol=0.01)


@pytest.mark.parametrize("a_w, label", [
    (0.0, "not uncomfortable"),
    (0.3149, "not uncomfortable"),
    (0.315, "a little uncomfortable"),
    (0.5, "a little uncomfortable to fairly uncomfortable"),
    (0.62, "a little uncomfortable to fairly uncomfortable"),
    (0.63, "fairly uncomfortable"),
    (0.8, "fairly uncomfortable to uncomfortable"),
    (1.0, "uncomfortable"),
    (1.25, "uncomfortable to very uncomfortable"),
    (1.6, "very uncomfortable"),
    (2.0, "very uncomfortable to extremely uncomfortable"),
    (2.5, "extremely uncomfortable"),
    (30.0, "extremely uncomfortable"),
])
def test_comfort_bands_of_iso2631_c23(a_w, label):
    """Bands [low, high): < 0.315, 0.315-0.63, 0.5-1, 0.8-1.6, 1.25-2.5, > 2 m/s^2."""
    band = comfort_band(a_w)
    assert band.label == label
    assert band.bands == tuple(dict.fromkeys(label.split(" to ")))


def test_comfort_band_refuses_a_negative_rms():
    with pytest.raises(ParameterError, match="rms_ms2"):
        comfort_band(-0.1)


@pytest.mark.parametrize("f_hz", [5.0, 2.3, 0.7])
def test_running_rms_and_mtvv_of_a_sine(f_hz):
    """1 s linear running mean of A^2 sin^2 peaks at A^2/2 (1 + |sin(2 pi f tau)| / (2 pi f tau)):
    at whole periods in the window, MTVV is the RMS A / sqrt(2)."""
    fs_hz, amplitude, tau = 1000.0, 1.7, 1.0
    t = np.arange(int(20 * fs_hz)) / fs_hz
    x = amplitude * np.sin(2 * np.pi * f_hz * t)
    x_rms = amplitude / np.sqrt(2)
    wt = 2 * np.pi * f_hz * tau
    expected = x_rms * np.sqrt(1 + abs(np.sin(wt)) / wt)
    assert mtvv(x, fs_hz, tau) == pytest.approx(expected, rel=1e-3)
    assert running_rms(x, fs_hz, tau).shape == (t.size - 999,)
    if f_hz == 5.0:
        assert mtvv(x, fs_hz) == pytest.approx(rms(x), rel=1e-9)
        np.testing.assert_allclose(running_rms(x, fs_hz), x_rms, rtol=1e-9)


def test_crest_factor_of_sine_and_square_wave():
    t = np.arange(10_000) / 1000.0
    assert crest_factor(np.sin(2 * np.pi * 5 * t)) == pytest.approx(np.sqrt(2), rel=1e-6)
    assert crest_factor(np.sign(np.sin(2 * np.pi * 5 * t + 0.1))) == pytest.approx(1.0)


def test_report_states_its_window_and_takes_every_figure_over_it():
    """A 5 Hz, 1 m/s^2 burst from 10 to 20 s of a 30 s record: inside (12, 18) s the report is the
    sine's: RMS 1/sqrt(2), a_w = |W_k(5 Hz)|/sqrt(2) = 0.735 (fairly uncomfortable), MTVV = a_w,
    crest factor sqrt(2). Over the whole record the RMS falls by sqrt(1/3)."""
    fs_hz = 100.0
    t = np.arange(int(30 * fs_hz)) / fs_hz
    acc = np.where((t >= 10) & (t < 20), np.sin(2 * np.pi * 5.0 * t), 0.0)
    a_w = abs(wk_response(5.0)) / np.sqrt(2)
    report = comfort_report(acc, fs_hz, window=(12.0, 18.0))
    assert report.window_s == (12.0, 18.0)
    assert report.rms_ms2 == pytest.approx(1 / np.sqrt(2), rel=1e-9)
    assert report.wk_rms_ms2 == pytest.approx(a_w, rel=1e-3)
    assert report.band.label == "fairly uncomfortable"
    assert report.mtvv_ms2 == pytest.approx(a_w, rel=1e-3)
    assert report.crest_factor == pytest.approx(np.sqrt(2), rel=1e-2)
    whole = comfort_report(acc, fs_hz)
    assert whole.window_s == (0.0, 30.0)
    assert whole.rms_ms2 == pytest.approx(1 / np.sqrt(6), rel=1e-9)


def test_short_window_has_no_mtvv_and_bad_window_names_the_field():
    acc = np.sin(2 * np.pi * 3.0 * np.arange(500) / 100.0)
    assert np.isnan(comfort_report(acc, 100.0, window=(1.0, 1.5)).mtvv_ms2)
    for window in [(3.0, 2.0), (0.0, 6.0), (-1.0, 2.0)]:
        with pytest.raises(ParameterError) as err:
            comfort_report(acc, 100.0, window=window)
        assert err.value.field == "window"


def test_vdv_of_a_sine_and_the_ratios_of_steady_vibration():
    """integral of A^4 sin^4 over whole periods is 3 A^4 T / 8: VDV = A (3 T / 8)^(1/4); steady
    vibration keeps both ISO 2631-1 6.3.3 ratios under their limits (VDV ratio sqrt(2) (3/8)^(1/4)
    = 1.107, MTVV ratio 1): the basic method is enough."""
    fs_hz, amplitude, duration_s = 1000.0, 0.8, 20.0
    t = np.arange(int(duration_s * fs_hz)) / fs_hz
    x = amplitude * np.sin(2 * np.pi * 4.0 * t)
    assert vdv(x, fs_hz) == pytest.approx(amplitude * (3 * duration_s / 8) ** 0.25, rel=1e-9)
    report = comfort_report(x, fs_hz, window=(5.0, 15.0))
    assert report.vdv_ratio == pytest.approx(np.sqrt(2) * (3 / 8) ** 0.25, rel=2e-3)
    assert report.mtvv_ratio == pytest.approx(1.0, rel=2e-3)
    assert not report.additional_methods_required and report.reasons == ()


def test_a_single_shock_needs_the_additional_methods():
    """One 0.2 s half sine in a 20 s window: the running RMS and the fourth power see the shock
    that a_w averages away; MTVV/a_w > 1.5 and VDV/(a_w T^1/4) > 1.75 (ISO 2631-1 6.3.3)."""
    fs_hz = 1000.0
    t = np.arange(int(20 * fs_hz)) / fs_hz
    x = np.where((t >= 10.0) & (t < 10.2), 3.0 * np.sin(np.pi * (t - 10.0) / 0.2), 0.0)
    report = comfort_report(x, fs_hz)
    assert report.mtvv_ratio > 1.5 and report.vdv_ratio > 1.75
    assert report.additional_methods_required
    assert any("MTVV/a_w" in r and "6.3.3" in r for r in report.reasons)
    assert any("VDV/(a_w T^1/4)" in r for r in report.reasons)
    # the definitions, by hand, on the weighted record over the window
    a_w = wk_weight(x, fs_hz)
    assert report.vdv_ms175 == pytest.approx((np.sum(a_w ** 4) / fs_hz) ** 0.25, rel=1e-9)
    assert report.vdv_ratio == pytest.approx(report.vdv_ms175 / (report.wk_rms_ms2 * 20 ** 0.25))
