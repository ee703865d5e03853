"""Checks of the independently written second simulator (tests/support/second_sim.py).

Physics against independent references (closed forms, energy, the chi-square band of Welch
estimates) and, on a linear case, against the project's own linear model (``model.frf``), which
is the only place this file imports ``model/``. Tolerances are derived beside each assertion.
"""

from __future__ import annotations

import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy import signal, stats

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # tests/, for the support package

from support import second_sim as ss  # noqa: E402
from support.second_sim_stream import to_sensor_stream  # noqa: E402

FS_HZ = 2000.0
STEP_S = 1.0 / FS_HZ
WHEELBASE_M = ss.CarParameters().wheelbase_m


def run_raw(vehicles, duration_s, chunk_s=None):
    """Concatenated raw integration-rate arrays of a batch over [0, duration_s)."""
    sim = ss.BatchSimulator(vehicles, record_raw=True)
    chunks = [sim.run(chunk_s or duration_s).raw
              for _ in range(int(round(duration_s / (chunk_s or duration_s))))]
    return sim, {name: np.concatenate([getattr(c, name) for c in chunks])
                 for name in ss.RawChunk.__dataclass_fields__}


def quiet(**changes) -> ss.VehicleConfig:
    """A vehicle on a flat road unless told otherwise."""
    return ss.VehicleConfig(road_input=changes.pop("road_input", ss.zero_road_input), **changes)


def haversine_bump_input(height_m: float, length_m: float, speed_kmh: float,
                         start_s: float = 0.5, wheelbase_m: float = WHEELBASE_M):
    """A full-width haversine bump crossed at constant speed: rear corners one wheelbase later."""
    v = speed_kmh / 3.6

    def road(t_s):
        z = np.zeros((t_s.size, 4))
        dz = np.zeros((t_s.size, 4))
        for corner in range(4):
            delay = start_s + (wheelbase_m / v if corner in ss.REAR_CORNERS else 0.0)
            u = (t_s - delay) * v / length_m
            on = (u >= 0) & (u <= 1)
            z[on, corner] = 0.5 * height_m * (1 - np.cos(2 * np.pi * u[on]))
            dz[on, corner] = 0.5 * height_m * 2 * np.pi * v / length_m * np.sin(2 * np.pi * u[on])
        return z, dz
    return road


# --- static and limit checks ---------------------------------------------------------------

def test_zero_road_keeps_the_state_exactly_zero():
    options = ss.NonlinearOptions(damper_ratio=2.0, bump_stop_clearance_m=0.07,
                                  rebound_stop_clearance_m=0.08, tyre_lift_off=True)
    _, raw = run_raw([quiet(), quiet(nonlinear=options, payload_kg=300.0)], 1.0)
    assert not raw["state"].any() and not raw["derivative"].any()  # exact: 0 in, 0 out


def test_static_loads_balance_weight_and_pitch_moment():
    p = ss.CarParameters()
    payload_kg, payload_x_m = 250.0, -0.3
    load = p.static_tyre_load_n(payload_kg, payload_x_m)
    total_kg = p.m_s_kg + payload_kg + sum(p.m_u_kg)
    assert load.sum() == pytest.approx(total_kg * ss.GRAVITY_M_S2, rel=1e-12)
    sprung = p.static_sprung_load_n(payload_kg, payload_x_m)
    moment = np.sum(sprung * p.corner_x_m) - payload_kg * ss.GRAVITY_M_S2 * payload_x_m
    assert moment == pytest.approx(0.0, abs=1e-9)
    # the spec's "about 22 mm" static front tyre deflection
    assert p.static_tyre_deflection_m()[0] == pytest.approx(0.022, abs=0.001)


def test_wheel_hop_frequency_on_a_locked_body():
    """Free decay of the four wheels under a body 1e7 times heavier: f = sqrt((k+k_t)/m_u)/2pi."""
    heavy = ss.CarParameters(m_s_kg=1e9, I_p_kg_m2=1e9, I_r_kg_m2=1e9, c_ns_per_m=(0.0,) * 4)
    start = np.zeros(ss.N_STATES)
    start[ss.WHEELS] = [0.010, 0.008, 0.006, 0.004]
    _, raw = run_raw([quiet(params=heavy, initial_state=tuple(start))], 4.0)
    z_u = raw["state"][:, 0, ss.POS, ss.WHEELS]
    for corner in range(4):
        y = z_u[:, corner]
        i = np.nonzero(np.sign(y[1:]) != np.sign(y[:-1]))[0]
        crossings_s = (i + y[i] / (y[i] - y[i + 1])) * STEP_S
        half_period_s = np.polyfit(np.arange(crossings_s.size), crossings_s, 1)[0]
        # RK4 frequency error (w h)^4 / 120 ~ 3e-9, body coupling m_u / m_s ~ 1e-7, linear
        # interpolation of the crossings ~ (w h)^2 / 6 * (h / T) per crossing: 1e-6 covers all.
        assert 1 / (2 * half_period_s) == pytest.approx(heavy.wheel_hop_hz()[corner], rel=1e-6)


def mechanical_energy_j(params: ss.CarParameters, state: np.ndarray) -> np.ndarray:
    """E = 1/2 dq' M dq + 1/2 sum k s^2 + 1/2 sum k_t z_u^2 (flat road), state (..., 2, 7)."""
    q, dq = state[..., ss.POS, :], state[..., ss.VEL, :]
    mass = np.array([params.m_s_kg, params.I_p_kg_m2, params.I_r_kg_m2, *params.m_u_kg])
    body = (q[..., ss.HEAVE, None] + params.corner_x_m * q[..., ss.PITCH, None]
            + params.corner_y_m * q[..., ss.ROLL, None])
    stroke = body - q[..., ss.WHEELS]
    return 0.5 * (np.sum(mass * dq ** 2, axis=-1)
                  + np.sum(np.asarray(params.k_n_per_m) * stroke ** 2, axis=-1)
                  + np.sum(np.asarray(params.k_t_n_per_m) * q[..., ss.WHEELS] ** 2, axis=-1))


def test_energy_is_conserved_without_damping_to_the_rk4_bound():
    params = ss.CarParameters(c_ns_per_m=(0.0,) * 4)
    start = np.random.default_rng(3).normal(scale=[0.01] * 7 + [0.1] * 7)
    duration_s = 10.0
    sim, raw = run_raw([quiet(params=params, initial_state=tuple(start))], duration_s)
    energy = mechanical_energy_j(params, raw["state"][:, 0])
    omega_max = np.abs(np.linalg.eigvals(sim.state_matrix())).max()
    # RK4 on an undamped mode: |R(i w h)|^2 = 1 - (w h)^6 / 72 + O((w h)^8) per step, so the
    # relative energy drift over N steps is at most N (w_max h)^6 / 72 (~9e-8 here), + rounding.
    bound = energy.size * (omega_max * STEP_S) ** 6 / 72
    drift = np.abs(energy / energy[0] - 1).max()
    assert drift <= 2 * bound + 1e-11
    assert energy[-1] <= energy[0] * (1 + 1e-12)  # RK4 never gains energy on a linear system


# --- agreement with the project's linear model ---------------------------------------------

def model_frequency_response(params: ss.CarParameters, f_hz, outputs):
    """H (n_f, n_out, 4 inputs z_r1..z_r4) from model.frf for the same parameters."""
    from model.frf import frequency_response
    from model.parameters import VehicleParameters
    from model.system import state_space

    vp = VehicleParameters(
        m_s=params.m_s_kg, I_p=params.I_p_kg_m2, I_r=params.I_r_kg_m2, l1=params.l1_m,
        l2=params.l2_m, w_f=params.w_f_m, w_r=params.w_r_m, m_u=params.m_u_kg,
        k=params.k_n_per_m, c=params.c_ns_per_m, k_t=params.k_t_n_per_m, c_t=params.c_t_ns_per_m)
    response = frequency_response(state_space(vp), f_hz, outputs=outputs,
                                  inputs=["z_r1", "z_r2", "z_r3", "z_r4"])
    return response.H[0]


def test_steady_sine_response_matches_the_project_linear_model():
    frequencies_hz = [0.8, 1.5, 4.0, 8.0, 12.0]
    amplitude_m = 0.01
    params = ss.CarParameters()
    vehicles = [quiet(road_input=ss.sine_road_input(amplitude_m, f)) for f in frequencies_hz]
    sim = ss.BatchSimulator(vehicles)
    decay = np.min(-np.linalg.eigvals(sim.state_matrix()).real)
    settle_s = 20.0
    assert math.exp(-decay * settle_s) < 1e-6  # transients below 1e-6 of their start
    sim.run(settle_s)
    sim.record_raw = True
    raw = sim.run(4.0).raw
    t = raw.time_s
    basis = np.stack([np.sin(2 * np.pi * np.outer(t, frequencies_hz)),
                      np.cos(2 * np.pi * np.outer(t, frequencies_hz))], axis=-1)
    H_model = model_frequency_response(
        params, frequencies_hz, ["body_acceleration_front_left", "tyre_deflection_front_left"])
    # model tyre deflection is z_u - z_r; the simulator's raw one is z_r - z_u (compression)
    for out, (series, sign) in enumerate([(raw.body_acceleration_m_s2, 1.0),
                                          (raw.tyre_deflection_m, -1.0)]):
        for i in range(len(frequencies_hz)):
            (a, b), *_ = np.linalg.lstsq(basis[:, i], sign * series[:, i, ss.FRONT_LEFT],
                                         rcond=None)
            H_sim = (a + 1j * b) / amplitude_m
            # RK4 steady-state error ~ (w h)^4 / 120 <= 2e-8 at 12 Hz (h = 0.5 ms); transients
            # decayed to < 1e-6 of their start: 1e-6 relative on the complex response bounds
            # the amplitude error (1e-6) and the phase error (1e-6 rad). Observed: <= 6e-8.
            assert abs(H_sim / H_model[i, out, 0] - 1) < 1e-6, (out, frequencies_hz[i])


def chi2_band(dof: float, coverage: float = 0.999) -> tuple[float, float]:
    """Band of (Welch estimate / true PSD) holding with probability ``coverage``."""
    tail = (1 - coverage) / 2
    return stats.chi2.ppf(tail, dof) / dof, stats.chi2.ppf(1 - tail, dof) / dof


def test_tyre_deflection_psd_on_a_random_road_matches_h_squared_g():
    speed_kmh, segment_s, settle_s, record_s = 72.0, 4.0, 4.0, 40.0
    road = ss.RoadConfig(segments=(ss.RoadSegment(iso_class="C", waviness=2.0),))
    vehicles = [ss.VehicleConfig(seed=s, speed=ss.SpeedProfile.constant(speed_kmh), road=road)
                for s in range(4)]
    sim = ss.BatchSimulator(vehicles)
    sim.run(settle_s)
    sim.record_raw = True
    parts = [sim.run(10.0).raw.tyre_deflection_m[:, :, ss.FRONT_LEFT]
             for _ in range(int(record_s / 10))]
    deflection = np.concatenate(parts)  # (steps, vehicles)
    nperseg = int(segment_s * FS_HZ)
    f, psd = signal.welch(deflection, FS_HZ, window="hann", nperseg=nperseg, noverlap=0, axis=0)
    psd = psd.mean(axis=1)
    dof = 2 * (deflection.shape[0] // nperseg) * deflection.shape[1]
    band = (f >= 1.0) & (f <= 20.0)
    v = speed_kmh / 3.6
    H = model_frequency_response(ss.CarParameters(), f[band], ["tyre_deflection_front_left"])
    delay = np.exp(-2j * np.pi * f[band] * WHEELBASE_M / v)
    gain = (np.abs(H[:, 0, 0] + H[:, 0, 2] * delay) ** 2
            + np.abs(H[:, 0, 1] + H[:, 0, 3] * delay) ** 2)  # independent tracks (coherence 0)
    expected = gain * ss.iso8608_psd_m3(f[band] / v, ss.ISO_8608_GD_N0_M3["C"], 2.0) / v
    ratio = psd[band] / expected
    low, high = chi2_band(dof)
    # a 99.9 % band per bin: with ~80 bins almost all inside; the mean log ratio is 20x tighter
    assert np.mean((ratio > low) & (ratio < high)) >= 0.95
    assert abs(np.mean(np.log(ratio))) < 0.1


# --- roads ---------------------------------------------------------------------------------

@pytest.mark.parametrize("iso_class, waviness", [("A", 1.5), ("C", 2.0), ("D", 3.0)])
def test_road_psd_matches_iso_8608(iso_class, waviness):
    config = ss.RoadConfig(segments=(ss.RoadSegment(iso_class=iso_class, waviness=waviness),))
    _, tracks = ss.synthesize_road(config, 10_000.0, seed=11)
    nperseg = 1 << 12
    n, psd = signal.welch(tracks, 1 / config.spacing_m, window="hann", nperseg=nperseg,
                          noverlap=0, axis=-1)
    band = (n >= 0.05) & (n <= 5.0)
    expected = ss.iso8608_psd_m3(n[band], ss.ISO_8608_GD_N0_M3[iso_class], waviness)
    dof = 2 * (tracks.shape[1] // nperseg)
    low, high = chi2_band(dof)
    for track in (ss.LEFT, ss.RIGHT):
        ratio = psd[track, band] / expected
        assert np.mean((ratio > low) & (ratio < high)) >= 0.97
        assert abs(np.mean(np.log(ratio))) < 0.05  # +-0.05: ~5 sigma of the mean over 400 bins


def track_coherence_estimate(config, seed=5, length_m=10_000.0):
    _, tracks = ss.synthesize_road(config, length_m, seed=seed)
    n, coh = signal.coherence(tracks[ss.LEFT], tracks[ss.RIGHT], 1 / config.spacing_m,
                              nperseg=1 << 12, noverlap=0)
    band = (n >= 0.05) & (n <= 5.0)
    return n[band], coh[band], tracks


def test_track_coherence_settings():
    _, coh, _ = track_coherence_estimate(ss.RoadConfig(coherence=0.0))
    # independent tracks: E[estimate] ~ 1/K (K = 122 segments), spread ~ 1/K
    assert coh.mean() < 0.02 and coh.max() < 0.1
    _, coh, tracks = track_coherence_estimate(ss.RoadConfig(coherence=0.95))
    assert coh.mean() == pytest.approx(0.95, abs=0.01) and coh.min() > 0.9
    assert np.corrcoef(tracks)[0, 1] > 0.9  # near-identical tracks
    config = ss.RoadConfig(coherence=0.9, coherence_corner_cpm=1.0)
    n, coh, _ = track_coherence_estimate(config)
    model = ss.track_coherence(n, 0.9, 1.0)
    assert np.abs(coh - model).mean() < 0.03  # long waves coherent, short waves not
    assert coh[n < 0.2].mean() > 0.85 and coh[n > 3].mean() < 0.15


def test_road_class_change_is_continuous():
    config = ss.RoadConfig(segments=(ss.RoadSegment(3000.0, "A"), ss.RoadSegment(iso_class="D")))
    x, tracks = ss.synthesize_road(config, 6000.0, seed=2)
    step = np.abs(np.diff(tracks, axis=1))
    join = (x[1:] > 2990) & (x[1:] < 3010)
    assert step[:, join].max() < 5 * step[:, x[1:] > 3100].std() + step[:, x[1:] > 3100].mean()
    smooth, rough = tracks[:, x < 2900].std(), tracks[:, x > 3100].std()
    assert 4 < rough / smooth < 16  # sqrt(1024 / 16) = 8; long waves make the estimate loose


def test_potholes_and_joints_on_a_flat_road():
    config = ss.RoadConfig(segments=(ss.RoadSegment(gd_n0_m3=0.0),), potholes_per_km=5.0,
                           joints_per_km=2.0)
    _, tracks = ss.synthesize_road(config, 10_000.0, seed=4)
    # each event is a run of negative samples in a track; a joint shows in both tracks
    starts = [np.sum(np.diff((t < 0).astype(int)) == 1) for t in tracks]
    expected = 50 + 2 * 20  # potholes split over the tracks, joints in both: 90 +- 3 sqrt(90)
    assert abs(sum(starts) - expected) < 4 * math.sqrt(expected)
    assert tracks.min() >= -0.080 and tracks.max() == 0.0  # dips of 15-40 mm (two may overlap)


def test_envelopment_kernels():
    for shape in ss.KERNEL_SHAPES:
        kernel = ss.Envelopment(shape, 0.2).kernel(0.02)
        assert kernel.sum() == pytest.approx(1.0) and kernel.size == 11
        assert np.allclose(kernel, kernel[::-1])
    flat = ss.RoadSegment(gd_n0_m3=0.0)
    raw = ss.RoadConfig(segments=(flat,), potholes_per_km=3.0, pothole_length_m=(0.3, 0.3))
    smooth = replace(raw, envelopment=ss.Envelopment("rectangular", 0.3))
    _, seen = ss.synthesize_road(smooth, 5000.0, seed=8, enveloped=True)
    _, bare = ss.synthesize_road(raw, 5000.0, seed=8)
    assert seen.min() > 0.7 * bare.min()  # a 0.3 m pothole under a 0.3 m contact: ~half depth


def test_rear_wheels_follow_the_front_track_one_wheelbase_later():
    speed_kmh = 72.0  # L / v = 4.13 / 20 = 0.2065 s = 413 steps exactly
    road = ss.RoadConfig(coherence=0.5, envelopment=ss.Envelopment("hann", 0.2),
                         potholes_per_km=20.0)
    vehicle = ss.VehicleConfig(speed=ss.SpeedProfile.constant(speed_kmh), road=road)
    _, raw = run_raw([vehicle], 2.0)
    z = raw["road_m"][:, 0]
    lag = int(round(WHEELBASE_M / (speed_kmh / 3.6) / STEP_S))
    assert lag == 413
    for front, rear in ((ss.FRONT_LEFT, ss.REAR_LEFT), (ss.FRONT_RIGHT, ss.REAR_RIGHT)):
        np.testing.assert_allclose(z[lag:, rear], z[:-lag, front], rtol=0, atol=1e-12)
    assert np.abs(z[:, ss.FRONT_LEFT] - z[:, ss.FRONT_RIGHT]).max() > 1e-4  # tracks differ


# --- speed profiles, payload, faults -------------------------------------------------------

@pytest.mark.parametrize("mix, low, high", [("urban", 15, 50), ("rural", 40, 100),
                                            ("motorway", 90, 130), ("mixed", 20, 110)])
def test_random_drives(mix, low, high):
    profile = ss.random_drive(mix, 3600.0, np.random.default_rng(1))
    moving = profile.speed_kmh[profile.speed_kmh > 0]
    assert moving.max() <= high and np.percentile(profile.speed_kmh[1:-1], 90) >= low
    assert profile.max_acceleration_m_s2 <= 2.5
    t = np.linspace(0, 3600, 720_001)
    v = profile.speed_kmh_at(t)
    # distance: exact integral vs trapezoid (error <= a dt^2 / 12 per step, ~1e-6 m in total)
    trapezoid = np.concatenate([[0], np.cumsum(0.5 * (v[1:] + v[:-1]) / 3.6 * np.diff(t))])
    np.testing.assert_allclose(profile.distance_m_at(t), trapezoid, atol=1e-3)
    # driving seconds: exact vs a sample count (error <= dt per threshold crossing)
    counted = np.sum(v > 5.0) * (t[1] - t[0])
    assert profile.driving_s_at(3600.0) == pytest.approx(counted, abs=0.005 * profile.time_s.size)
    if mix == "urban":
        stopped = 1 - profile.driving_s_at(3600.0, threshold_kmh=0.0) / 3600.0
        assert 0.2 < stopped < 0.45  # "about a third of the time stopped"


def test_payload_changes_only_while_stopped_and_faults_by_schedule():
    profile = ss.urban_drive(600.0, np.random.default_rng(2))
    changes = ss.random_payload_changes(profile, np.random.default_rng(3))
    assert changes
    ss.VehicleConfig(speed=profile, payload_changes=changes)
    moving_s = profile.time_s[np.argmax(profile.speed_kmh)]
    with pytest.raises(ValueError, match="stopped"):
        ss.VehicleConfig(speed=profile, payload_changes=((moving_s, 100.0),))
    leak = ss.Fault("tyre_pressure", "rear_right", 20.0, onset_s=10.0, ramp_s=100.0)
    sim = ss.BatchSimulator([quiet(fault=leak), quiet(fault=ss.Fault("damper", 1, 40.0, 5.0))])
    before, half, after = sim.params_at(9.9), sim.params_at(60.0), sim.params_at(200.0)
    nominal_kt = ss.CarParameters().k_t_n_per_m[ss.REAR_RIGHT]
    assert before.k_t[0, ss.REAR_RIGHT] == nominal_kt
    assert half.k_t[0, ss.REAR_RIGHT] == pytest.approx(nominal_kt * (0.3 + 0.7 * 0.9))
    assert after.k_t[0, ss.REAR_RIGHT] == pytest.approx(nominal_kt * (0.3 + 0.7 * 0.8))
    assert after.dtps_gain_kpa_per_m[0, ss.REAR_RIGHT] == pytest.approx(300.0 * 285.0 / 331.0)
    assert after.c[1, ss.FRONT_RIGHT] == pytest.approx(0.6 * ss.CarParameters().c_ns_per_m[1])
    assert before.c[1, ss.FRONT_RIGHT] == pytest.approx(0.6 * ss.CarParameters().c_ns_per_m[1])
    assert sim.truth[1].fault_onset_s == 5.0


def test_corner_offsets_are_random_per_vehicle_and_reproducible():
    sim = ss.BatchSimulator([quiet(seed=1, offset_pct=30.0), quiet(seed=1, offset_pct=30.0),
                             quiet(seed=2, offset_pct=30.0)])
    k = np.array([t.params.k_n_per_m for t in sim.truth])
    ratio = k / np.asarray(ss.CarParameters().k_n_per_m)
    assert np.all(np.abs(ratio - 1) <= 0.3) and np.array_equal(k[0], k[1])
    assert not np.array_equal(k[0], k[2])


# --- sensors -------------------------------------------------------------------------------

def test_sensor_noise_rms_and_rates():
    sensors = [ss.SensorConfig(corners=ss.CORNER_NAMES, rate_hz=rate, noise_factor=2.0,
                               speed_rate_hz=speed_hz)
               for rate, speed_hz in ((500.0, 1.0), (1000.0, 100.0))]
    sim = ss.BatchSimulator([quiet(sensors=s, seed=i) for i, s in enumerate(sensors)])
    duration_s = 10.0
    chunk = sim.run(duration_s)
    for vehicle, config in zip(chunk.vehicles, sensors):
        assert len(vehicle.channels) == 2 * 4 + 1
        for channel in vehicle.channels.values():
            rate = config.speed_rate_hz if channel.sensor == "speed" else config.rate_hz
            assert channel.rate_hz == rate and channel.samples.size == duration_s * rate
            if channel.sensor == "speed":
                continue
            density = 2e-3 * 2.0
            rms = np.sqrt(np.mean(channel.samples ** 2))
            # RMS = density sqrt(fs / 2); the estimate's relative spread is 1/sqrt(2 N) <= 1 %
            assert rms == pytest.approx(density * math.sqrt(rate / 2), rel=0.05)
        assert vehicle.channels["accelerometer/front_left"].unit == "m/s2"
        assert vehicle.channels["tyre_pressure/rear_right"].unit == "kPa"


def test_can_speed_quantisation_and_truth():
    profile = ss.urban_drive(20.0, np.random.default_rng(4))
    sensors = ss.SensorConfig(speed_quantum_kmh=1.0, speed_rate_hz=20.0)
    chunk = ss.BatchSimulator([quiet(speed=profile, sensors=sensors)]).run(20.0).vehicles[0]
    speed = chunk.channels["speed"].samples
    true = profile.speed_kmh_at(np.arange(speed.size) / 20.0)
    assert np.array_equal(speed, np.round(speed)) and np.abs(speed - true).max() <= 0.5
    assert chunk.channels["speed"].unit == "km/h"
    np.testing.assert_allclose(chunk.truth.driving_s, profile.driving_s_at(chunk.truth.time_s))


def test_high_pass_cutoff_and_chunk_continuity():
    rate_hz, cutoff_hz = 500.0, 0.3
    t = np.arange(int(200 * rate_hz)) / rate_hz
    for f_hz, gain in ((cutoff_hz, 1 / math.sqrt(2)), (10 * cutoff_hz, 1 / math.sqrt(1.01))):
        x = np.sin(2 * np.pi * f_hz * t)[:, None]
        y = ss.HighPass(cutoff_hz, rate_hz, 1)(x)[-int(50 * rate_hz):, 0]
        # bilinear with prewarping: exactly -3 dB at the cut-off; 1/sqrt(1 + (fc/f)^2) at
        # 10 fc to the warping error (f/fs)^2 ~ 4e-5; the sampled peak is within 1e-4.
        assert np.abs(y).max() == pytest.approx(gain, rel=2e-4)
    x = np.random.default_rng(0).normal(size=(1000, 3))
    whole = ss.HighPass(0.5, rate_hz, 3)(x)
    pieces = ss.HighPass(0.5, rate_hz, 3)
    np.testing.assert_allclose(np.concatenate([pieces(x[:333]), pieces(x[333:])]), whole,
                               atol=1e-14)


def test_decimator_passband_stopband_and_continuity():
    for out_hz in (500.0, 1000.0):
        t = np.arange(int(2.0 * FS_HZ)) / FS_HZ
        tone = np.sin(2 * np.pi * 12.0 * t)[:, None]
        y = ss.Decimator(FS_HZ, out_hz, 1)(tone)
        assert y.shape[0] == 2.0 * out_hz
        assert np.abs(y[y.shape[0] // 2:]).max() == pytest.approx(1.0, abs=1e-3)
        alias = np.sin(2 * np.pi * 0.6 * out_hz * t)[:, None]  # above the output Nyquist
        assert np.abs(ss.Decimator(FS_HZ, out_hz, 1)(alias)[y.shape[0] // 2:]).max() < 1e-3
        x = np.random.default_rng(1).normal(size=(4000, 2))
        whole = ss.Decimator(FS_HZ, out_hz, 2)(x)
        pieces = ss.Decimator(FS_HZ, out_hz, 2)
        np.testing.assert_allclose(np.concatenate([pieces(x[:1002]), pieces(x[1002:])]), whole,
                                   atol=1e-13)


def test_chunks_join_seamlessly():
    vehicle = ss.random_vehicle(3, "urban", duration_s=10.0,
                                sensors=ss.SensorConfig(highpass_hz=0.3, rate_hz=1000.0))
    whole = list(ss.simulate_batch([vehicle], 10.0, chunk_s=10.0))
    pieces = list(ss.simulate_batch([vehicle], 10.0, chunk_s=2.5))
    assert len(pieces) == 4
    stream_whole = to_sensor_stream([c.vehicles[0] for c in whole])
    stream_pieces = to_sensor_stream([c.vehicles[0] for c in pieces])
    for a, b in zip(stream_whole.channels, stream_pieces.channels):
        assert (a.sensor, a.position, a.sample_rate_hz) == (b.sensor, b.position, b.sample_rate_hz)
        np.testing.assert_allclose(a.samples, b.samples, rtol=0, atol=1e-12)
    assert stream_whole.positions == ("front_left",)
    assert stream_whole.channel("speed").samples.size == 100


# --- nonlinear options ---------------------------------------------------------------------

def test_tyre_lift_off_never_pulls():
    bump = haversine_bump_input(0.10, 0.5, 32.0)
    lifting = quiet(road_input=bump, nonlinear=ss.NonlinearOptions(tyre_lift_off=True))
    _, raw = run_raw([quiet(road_input=bump), lifting], 3.0)
    force = raw["tyre_force_total_n"]
    assert force[:, 0].min() < -100.0  # the linear tyre pulls on this bump...
    assert force[:, 1].min() >= 0.0  # ...the one-sided tyre never does
    assert np.any(force[:, 1, ss.FRONT_LEFT] == 0.0)  # and the wheel really leaves the road


def test_asymmetric_damper_keeps_the_mean_and_pulls_the_body_down():
    c = np.array([3924.0])
    options = ss.NonlinearOptions(damper_ratio=3.0)
    c_comp, c_reb = options.damper_coefficients(c)
    assert (c_comp + c_reb) / 2 == pytest.approx(c) and c_reb == pytest.approx(3 * c_comp)
    velocity = 0.2 * np.sin(2 * np.pi * np.arange(10_000) / 10_000)  # one period, exactly
    mean = ss.damper_force_n(velocity, c_comp, c_reb).mean()
    assert mean == pytest.approx(-(c_reb - c_comp)[0] * 0.2 / np.pi, rel=1e-6)
    assert ss.damper_force_n(velocity, c, c).mean() == pytest.approx(0.0, abs=1e-9)
    # in the car: rebound-stiff dampers pull the body down on a symmetric input (jacking down)
    road = ss.sine_road_input(0.01, 3.0, corners=range(4))
    _, raw = run_raw([quiet(road_input=road), quiet(road_input=road, nonlinear=options)], 6.0)
    travel = raw["suspension_travel_m"][int(3 / STEP_S):]
    assert abs(travel[:, 0].mean()) < 1e-6
    assert travel[:, 1].mean() < -5e-4


def test_bump_stop_engages_only_beyond_clearance():
    bump = haversine_bump_input(0.10, 0.5, 32.0)
    stops = ss.NonlinearOptions(bump_stop_clearance_m=0.06, rebound_stop_clearance_m=0.08)
    _, raw = run_raw([quiet(road_input=bump), quiet(road_input=bump, nonlinear=stops)], 3.0)
    travel = raw["suspension_travel_m"]
    free = travel[:, 0]
    beyond = np.nonzero(np.any((free < -0.06) | (free > 0.08), axis=1))[0]
    assert beyond.size  # the free suspension passes the clearance on this bump
    first = beyond[0]
    # identical (bit for bit) until then: the stop force is exactly 0 inside the clearance;
    # one step of margin for RK4 stages that look ahead within a step
    assert np.array_equal(raw["state"][:first - 1, 0], raw["state"][:first - 1, 1])
    assert not np.array_equal(raw["state"][first + 1:, 0], raw["state"][first + 1:, 1])
    assert travel[:, 1].min() > free.min()  # the stop limits the compression


# --- fast path against the reference force balance ------------------------------------------

NONLINEAR_CASES = {
    "linear": ss.NonlinearOptions(),
    "asymmetric_damper": ss.NonlinearOptions(damper_ratio=2.5),
    "bump_stops": ss.NonlinearOptions(bump_stop_clearance_m=0.02, rebound_stop_clearance_m=0.025),
    "tyre_lift_off": ss.NonlinearOptions(tyre_lift_off=True),
    "all": ss.NonlinearOptions(damper_ratio=0.5, bump_stop_clearance_m=0.02,
                               rebound_stop_clearance_m=0.025, tyre_lift_off=True),
}


@pytest.mark.parametrize("tyre_damping", [False, True])
@pytest.mark.parametrize("cases", [("linear",), pytest.param(tuple(NONLINEAR_CASES),
                                                            marks=pytest.mark.slow)])
def test_fast_path_equals_the_reference_force_balance(cases, tyre_damping):
    """5 s of a rough random road (class D, potholes, 90 km/h), faults ramping and stepping
    (matrices rebuilt per block), payload, plus a random mixed drive with corner offsets."""
    params = ss.CarParameters(c_t_ns_per_m=(150.0,) * 4 if tyre_damping else (0.0,) * 4)
    road = ss.RoadConfig(segments=(ss.RoadSegment(iso_class="D"),), potholes_per_km=20.0,
                         coherence=0.5, envelopment=ss.Envelopment("hann", 0.2))
    vehicles = [ss.VehicleConfig(seed=i, params=params, offset_pct=10.0,
                                 speed=ss.SpeedProfile.constant(90.0), road=road,
                                 payload_kg=250.0, nonlinear=NONLINEAR_CASES[name],
                                 fault=ss.Fault(ss.FAULT_KINDS[i % 3], i % 4, 40.0, 1.0, i % 2),
                                 sensors=ss.SensorConfig(corners=ss.CORNER_NAMES))
                for i, name in enumerate(cases)]
    vehicles.append(replace(ss.random_vehicle(7, "mixed", duration_s=5.0, offset_pct=10.0),
                            params=params))
    duration_s = 5.0
    runs = {}
    for reference in (True, False):
        sim = ss.BatchSimulator(vehicles, record_raw=True, reference=reference)
        runs[reference] = sim.run(duration_s), sim.state
    (ref, ref_state), (fast, fast_state) = runs[True], runs[False]
    travel, tyre = ref.raw.suspension_travel_m, ref.raw.tyre_force_total_n
    for i, name in enumerate(cases):  # every nonlinear option really acts on this road
        options = NONLINEAR_CASES[name]
        if options.bump_stop_clearance_m is not None:
            assert travel[:, i].min() < -0.02 and travel[:, i].max() > 0.025
        if options.tyre_lift_off:
            assert np.any(tyre[:, i] == 0.0)
        else:  # a two-sided tyre pulls here, so lift-off does act on this road
            assert tyre[:, i].min() < -100.0
    # Tolerance: each RK4 step of the two paths differs by rounding only, a few ulp of the
    # largest terms (<= ~10 eps max|x| with eps = 2.2e-16); the step map is stable (damped,
    # Lipschitz-continuous nonlinear forces), so these errors do not grow and over the
    # N = 1e4 steps of 5 s add to at most N * 10 eps ~ 2e-11 of each coordinate's range.
    # 1e-10 of the range leaves a factor 5 over that worst case (observed: ~1e-12).
    scale = np.abs(ref.raw.state).max(axis=(0, 1))
    assert np.all(np.abs(fast.raw.state - ref.raw.state) <= 1e-10 * scale)
    assert np.all(np.abs(fast_state - ref_state).reshape(-1, 2, 7) <= 1e-10 * scale)
    derivative_scale = np.abs(ref.raw.derivative).max(axis=(0, 1))
    assert np.all(np.abs(fast.raw.derivative - ref.raw.derivative) <= 1e-10 * derivative_scale)
    for name in ("suspension_force_n", "tyre_force_total_n", "body_acceleration_m_s2"):
        a, b = getattr(fast.raw, name), getattr(ref.raw, name)
        assert np.all(np.abs(a - b) <= 1e-10 * np.abs(b).max()), name
    for a, b in zip(fast.vehicles, ref.vehicles):  # sensor outputs (same noise draws)
        for key, channel in b.channels.items():
            np.testing.assert_allclose(a.channels[key].samples, channel.samples, rtol=0,
                                       atol=1e-10 * np.abs(channel.samples).max())


def test_fast_path_keeps_linear_and_idle_nonlinear_vehicles_bit_identical():
    """A nonlinear vehicle whose nonlinearities never engage steps exactly like a linear one."""
    idle = ss.NonlinearOptions(bump_stop_clearance_m=1.0, rebound_stop_clearance_m=1.0,
                               tyre_lift_off=True)
    vehicle = ss.VehicleConfig(speed=ss.SpeedProfile.constant(60.0))
    _, raw = run_raw([vehicle, replace(vehicle, nonlinear=idle)], 2.0)
    assert np.abs(raw["state"][:, 0]).max() > 1e-3
    assert np.array_equal(raw["state"][:, 0], raw["state"][:, 1])
