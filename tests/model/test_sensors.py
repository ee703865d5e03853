"""Sensor-stream simulator: against the frequency-domain model (a second method), the DTPS gain
law, the contact-patch filter's closed form, clipping and the channel layout of the contract."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from model.frf import frequency_response
from model.parameters import ZAFIRA_2001, Faults, apply_faults
from model.roads import KMH_TO_MS, road_psd, track_coherence
from model.sensors import Phase, RoadSegment, SensorNoise, envelopment_gain, simulate_drive
from model.simulate import simulate
from model.system import state_space

QUIET = SensorNoise(accelerometer_ms2_rthz=0.0, dtps_kpa_rthz=0.0)


def _psd(x, fs, seg_s=8.0):
    return scipy.signal.welch(x, fs=fs, nperseg=int(seg_s * fs))


def test_channels_follow_the_contract_layout():
    s = simulate_drive(ZAFIRA_2001, 20.0, ([0, 10, 20], [40, 0, 0]), rate_hz=500.0,
                       positions=("front_left", "rear_right"), start_s=1000.0)
    assert s.positions == ("front_left", "rear_right")
    speed = s.channel("speed")
    assert (speed.sample_rate_hz, speed.unit, speed.samples.size) == (10.0, "km/h", 200)
    assert speed.samples[0] == 40.0 and np.all(speed.samples[100:] == 0.0)
    acc = s.channel("accelerometer", "rear_right")
    assert (acc.sample_rate_hz, acc.unit, acc.samples.size) == (500.0, "m/s2", 10000)
    assert s.channel("tyre_pressure", "front_left").unit == "kPa"
    with pytest.raises(KeyError):
        s.channel("accelerometer", "front_right")


def test_accelerometer_and_dtps_spectra_match_the_frf_model():
    """Time simulation vs H S_rr H^H (model.frf, ISO 8608 PSD / v, coherence, rear delay)."""
    v_kmh, fs = 60.0, 200.0
    s = simulate_drive(ZAFIRA_2001, 600.0, v_kmh, rate_hz=fs, roads=[RoadSegment(0.0, "C", 2.3, 4)],
                       noise=QUIET, seed=3)
    v = v_kmh * KMH_TO_MS
    f, Pa = _psd(s.channel("accelerometer", "front_left").samples, fs)
    _, Pp = _psd(s.channel("tyre_pressure", "front_left").samples, fs)
    band = (f >= 0.5) & (f <= 20)
    f = f[band]
    H = frequency_response(state_space(ZAFIRA_2001), f, outputs=["body_acceleration_front_left",
                                                                "dtps_pressure_front_left"]).H[0]
    n = f / v
    G = road_psd(n, "C", 2.3) / v * envelopment_gain(n) ** 2
    d = np.exp(-2j * np.pi * f * ZAFIRA_2001.wheelbase_m / v)
    hL, hR = H[:, :, 0] + d[:, None] * H[:, :, 2], H[:, :, 1] + d[:, None] * H[:, :, 3]
    g = track_coherence(n, 0.1)
    model = G[:, None] * (abs(hL) ** 2 + abs(hR) ** 2 + 2 * g[:, None] * np.real(hL * np.conj(hR)))
    for measured, k in ((Pa[band], 0), (Pp[band], 1)):
        # Welch with ~149 segments: each bin within ~12 % (1 sigma); average over 1 Hz bands
        ratio = measured / model[:, k]
        blocks = ratio[: ratio.size // 8 * 8].reshape(-1, 8).mean(axis=1)
        assert np.all(np.abs(blocks - 1) < 0.15), blocks


def test_dtps_gain_falls_with_absolute_pressure():
    """dp = g_p(p) (z_r - z_u), g_p proportional to gauge + 101.325 kPa (spec section 6)."""
    faults = Faults(tyre_pressure_drop_pct={"front_left": 20.0})
    s = simulate_drive(ZAFIRA_2001, 30.0, 50.0, rate_hz=200.0, phases=[Phase(0.0, faults)],
                       noise=QUIET)
    dp = s.channel("tyre_pressure", "front_left").samples
    # the same road through the plain simulator: tyre deflection of the faulted car
    from model.roads import distance_from_speed
    from model.sensors import drive_road
    t = np.arange(dp.size) / 200.0
    x = distance_from_speed(t, 50.0)
    z_r, dz_r = drive_road(t, x, [RoadSegment(0.0)], ZAFIRA_2001.wheelbase_m, 0.2, 10.0).inputs(
        x, np.full(t.size, 50.0), ZAFIRA_2001.wheelbase_m)
    defl = simulate(apply_faults(ZAFIRA_2001, faults), t, z_r, dz_r,
                    outputs=["tyre_deflection_front_left"])["tyre_deflection_front_left"]
    g_p = -np.polyfit(defl[400:], dp[400:], 1)[0]  # kPa per m, past the start
    expected = 300.0 * (2.3 * 0.8 + 1.01325) / (2.3 + 1.01325)
    assert g_p == pytest.approx(expected, rel=1e-3)


def test_contact_patch_swallows_short_waves_at_low_speed():
    """DTPS PSD near the wheel hop at 12 km/h over that of a point contact = sinc^2(n L_p)."""
    runs = [simulate_drive(ZAFIRA_2001, 300.0, 12.0, rate_hz=200.0, noise=QUIET, contact_patch_m=L)
            for L in (0.2, 1e-6)]
    f, P02 = _psd(runs[0].channel("tyre_pressure", "front_left").samples, 200.0)
    _, P0 = _psd(runs[1].channel("tyre_pressure", "front_left").samples, 200.0)
    band = (f > 6) & (f < 9)
    expected = envelopment_gain(f[band] / (12 * KMH_TO_MS), 0.2) ** 2
    np.testing.assert_allclose(P02[band] / P0[band], expected, rtol=0.02)
    assert expected.mean() < 0.5  # a real loss, not a rounding


def test_noise_level_and_clipping():
    noise = SensorNoise(accelerometer_ms2_rthz=0.01, accelerometer_full_scale_ms2=1.5)
    s = simulate_drive(ZAFIRA_2001, 10.0, 0.0, rate_hz=800.0, noise=noise)  # parked: noise only
    a = s.channel("accelerometer", "front_left").samples
    assert a.std() == pytest.approx(0.01 * np.sqrt(400.0), rel=0.03)
    loud = simulate_drive(ZAFIRA_2001, 10.0, 80.0, rate_hz=800.0, roads=[RoadSegment(0, "E")],
                          noise=noise)
    assert np.abs(loud.channel("accelerometer", "front_left").samples).max() == 1.5


def test_phases_after_the_end_of_the_drive_change_nothing():
    """A payload or fault scheduled past the drive's end (a drive cut short) is ignored, the
    stream is the same sample for sample."""
    plain = simulate_drive(ZAFIRA_2001, 20.0, 50.0, rate_hz=200.0, seed=3)
    late = simulate_drive(ZAFIRA_2001, 20.0, 50.0, rate_hz=200.0, seed=3,
                          phases=[Phase(0.0), Phase(20.0, Faults(payload_kg=200.0)),
                                  Phase(35.0, Faults(tyre_pressure_drop_pct={"front_left": 30.0}))])
    for a, b in zip(plain.channels, late.channels):
        np.testing.assert_array_equal(a.samples, b.samples)


def test_a_part_of_a_stream_cuts_every_channel_at_the_same_times():
    """SensorStream.part: each channel's samples from the same offsets at its own rate, the start
    moved by the first offset; two parts end to end give the whole back."""
    s = simulate_drive(ZAFIRA_2001, 20.0, 50.0, rate_hz=200.0)
    head, tail = s.part(0.0, 7.5), s.part(7.5, 20.0)
    assert (head.start_s, tail.start_s) == (s.start_s, s.start_s + 7.5)
    for whole, a, b in zip(s.channels, head.channels, tail.channels, strict=True):
        assert a.duration_s == pytest.approx(7.5) and b.duration_s == pytest.approx(12.5)
        np.testing.assert_array_equal(np.concatenate([a.samples, b.samples]), whole.samples)
