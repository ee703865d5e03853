"""The Kalman filter against closed forms (Van Loan, ISO 8608 spectra, coherence), a second method
(stationary Lyapunov covariance, filterpy's KalmanFilter and rts_smoother, scipy's multivariate
normal log-density) and simulated data with known truth (model.simulate on model.roads tracks
seen through the tyre's enveloping, :func:`model.kalman.envelope_tracks`).

Healthy record: class C road, 60 km/h, 60 s at 1 kHz, front-left accelerometer and DTPS with
the default noise, analysed at 200 Hz (the detectors' default) unless said otherwise.
"""

import functools

import numpy as np
import pytest
import scipy.linalg
import scipy.stats
from scipy import signal

from model.comfort import wk_rms
from model.kalman import (
    AntiAlias,
    RoadModel,
    Sensors,
    augmented_system,
    decimate,
    decimated,
    decimation_factor,
    envelope_tracks,
    filter_model,
    filter_window,
    fit_parameters,
    log_likelihood,
    log_likelihood_grid,
    ride_metrics,
    road_block,
    run_filterpy,
    run_kalman,
    run_steady_state,
    speed_segments,
    steady_state,
    track_coherence,
    track_psd_m3,
    van_loan,
    with_parameters,
)
from model.kalman.filters import BLOCK_COLUMNS, recursion, smooth_steady_state
from model.parameters import ZAFIRA_2001, Faults, ParameterError, apply_faults
from model.roads import distance_from_speed, road_inputs_from_tracks, road_psd, synthesize_tracks
from model.simulate import simulate

PARAMS = ZAFIRA_2001
SENSORS = Sensors()
FS_NODE_HZ = 1000.0
SPEED_KMH = 60.0
RECORD_S = 60.0
SOFT_TYRE_SCALE = 0.65
SOFT_TYRE = Faults(tyre_stiffness_scale={"front_left": SOFT_TYRE_SCALE})
TRUTH = ("tyre_deflection_front_left", "suspension_travel_front_left",
         "body_acceleration_front_left", "tyre_force_front_left")


@functools.cache
def drive(tyre_scale: float = 1.0, speed_kmh=SPEED_KMH, record_s=RECORD_S, fs_hz=FS_NODE_HZ, seed=1,
          road_class="C", tyre_damping=0.0):
    """(y (2, N) at fs_hz with sensor noise, Simulation): the car on an enveloped ISO 8608 road.

    ``tyre_scale``: front-left k_t over nominal; ``speed_kmh``: a number, or a tuple of
    (duration_s, speed_kmh) legs; ``tyre_damping``: c_t at every corner, N s/m.
    """
    params = apply_faults(PARAMS.replace(c_t=(tyre_damping,) * 4),
                          Faults(tyre_stiffness_scale={"front_left": tyre_scale}))
    t = np.arange(int(round(record_s * fs_hz))) / fs_hz
    if isinstance(speed_kmh, tuple):
        speed = np.concatenate([np.full(int(round(d * fs_hz)), v) for d, v in speed_kmh])[:t.size]
    else:
        speed = speed_kmh
    x = distance_from_speed(t, speed) + PARAMS.wheelbase_m + 1.0
    tracks = synthesize_tracks(x[-1] + 10.0, road_class, 2.0, seed=seed, dx_m=0.005,
                               band_cpm=(0.01, 50.0))
    z_r, dz_r = road_inputs_from_tracks(x, envelope_tracks(tracks), PARAMS.wheelbase_m, speed)
    sim = simulate(params, t, z_r, dz_r, outputs=SENSORS.measurements + TRUTH)
    y = np.vstack([sim[m] for m in SENSORS.measurements])
    rng = np.random.default_rng(seed + 100)
    noise = SENSORS.noise_std(fs_hz)[:, None] * rng.standard_normal(y.shape)
    return y + noise, sim


def rel_rms(estimate, truth):
    return float(np.sqrt(np.mean((estimate - truth) ** 2) / np.mean(truth**2)))


# --- Van Loan --------------------------------------------------------------------------------

@pytest.mark.parametrize("dt_s", [1e-4, 5e-3, 0.1])
def test_van_loan_against_closed_forms(dt_s):
    """Integrator Q = q h; double integrator q [[h^3/3, h^2/2], [h^2/2, h]]; OU x' = -a x + w:
    Phi = e^{-a h}, Q = q (1 - e^{-2 a h}) / (2 a)."""
    q, a, h = 0.7, 3.0, dt_s
    Phi, Q = van_loan(np.zeros((1, 1)), np.array([[q]]), h)
    assert Phi[0, 0] == pytest.approx(1.0) and Q[0, 0] == pytest.approx(q * h, rel=1e-12)
    Phi, Q = van_loan(np.array([[0.0, 1.0], [0.0, 0.0]]), np.diag([0.0, q]), h)
    np.testing.assert_allclose(Phi, [[1.0, h], [0.0, 1.0]], rtol=1e-12)
    np.testing.assert_allclose(Q, q * np.array([[h**3 / 3, h**2 / 2], [h**2 / 2, h]]), rtol=1e-10)
    Phi, Q = van_loan(np.array([[-a]]), np.array([[q]]), h)
    assert Phi[0, 0] == pytest.approx(np.exp(-a * h), rel=1e-12)
    assert Q[0, 0] == pytest.approx(q * (1 - np.exp(-2 * a * h)) / (2 * a), rel=1e-10)


@pytest.mark.parametrize("fs_hz", [100.0, 1000.0, 10000.0])
def test_van_loan_of_the_full_model_is_the_stationary_covariance_step(fs_hz):
    """Second method for a stable system: Q = P - Phi P Phi', A P + P A' + W = 0 (Lyapunov)."""
    system = augmented_system(PARAMS, RoadModel(), 80.0)
    W = system.G @ system.Qc @ system.G.T
    Phi, Q = van_loan(system.A, W, 1.0 / fs_hz)
    P = scipy.linalg.solve_continuous_lyapunov(system.A, -W)
    np.testing.assert_allclose(Phi, scipy.linalg.expm(system.A / fs_hz), atol=1e-12)
    scale = np.sqrt(np.outer(np.diag(P), np.diag(P)))
    assert np.max(np.abs(Q - (P - Phi @ P @ Phi.T)) / scale) < 1e-8


# --- the road model ---------------------------------------------------------------------------

@pytest.mark.parametrize("waviness", [1.5, 2.0, 2.5])
def test_road_shaping_psd_is_iso8608_in_the_band(waviness):
    """Spatial PSD of one wheel's track within 10 % of G_d(n0) (n/n0)^-w over
    [5 n_min, n_max / 5]."""
    road = RoadModel(gd_n0_m3=256e-6, waviness=waviness)
    n = np.logspace(np.log10(0.05), np.log10(1.0), 200)
    ratio = track_psd_m3(road, n) / road_psd(n, 256e-6, waviness)
    assert np.all(np.abs(ratio - 1.0) < 0.10), (ratio.min(), ratio.max())


@pytest.mark.parametrize("speed_kmh", [30.0, 90.0])
def test_road_states_in_time_have_the_iso_spectrum_and_coherence(speed_kmh):
    """The time-domain road block at speed v: one-sided PSD of z_r1 equals G(f / v) / v of the
    spatial shaping filter (to 1e-9) and is within 10 % of ISO 8608 in the band; the coherence of
    z_r1 and z_r2 is 1 / (1 + (n / n_c)^2) at n = f / v; the front and rear axles are
    independent."""
    road = RoadModel()
    v = speed_kmh / 3.6
    block = road_block(road)
    f = np.logspace(np.log10(5 * 0.01 * v), np.log10(5.0 * v / 5), 60)
    s = 2j * np.pi * f
    # transfer from the four white inputs (intensity v) to the four wheels: C (s I - v A)^-1 B
    T = np.array([block.C @ np.linalg.solve(si * np.eye(block.n_states) - v * block.A, block.B)
                  for si in s])
    cross = 2 * v * np.einsum("fik,fjk->fij", T, T.conj())  # one-sided cross-spectral matrix
    psd = cross[:, 0, 0].real
    np.testing.assert_allclose(psd, track_psd_m3(road, f / v) / v, rtol=1e-9)
    assert np.all(np.abs(psd / (road_psd(f / v, road.gd_n0_m3) / v) - 1) < 0.10)
    coherence = cross[:, 0, 1].real / psd
    np.testing.assert_allclose(coherence, track_coherence(road, f / v), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(cross[:, 0, 2], 0.0, atol=1e-12 * psd.max())


# --- decimation --------------------------------------------------------------------------------

def test_decimation_factors():
    rates_hz = (100.0, 200.0, 500.0, 1000.0, 10000.0)
    assert [decimation_factor(fs) for fs in rates_hz] == [1, 1, 2, 5, 50]


def test_decimated_model_is_the_source_rate_model_kept_every_qth_sample():
    """Vehicle and road block of the decimated model = Van Loan at the decimated step (the low-pass
    states do not feed back); and the model's low-pass readout run on a signal (scipy dlsim) gives
    exactly the samples :func:`decimate` keeps (timing and filter identical)."""
    aa = AntiAlias(source_fs_hz=1000.0, factor=5, cutoff_hz=80.0)
    system = augmented_system(PARAMS, RoadModel(), 60.0)
    W = system.G @ system.Qc @ system.G.T
    Phi1, Q1 = van_loan(system.A, W, 1e-3)
    H = system.C[[system.outputs.index(m) for m in SENSORS.measurements]]
    Phi_q, Q_q, H_q = decimated(Phi1, Q1, H, SENSORS.noise_std(1000.0) ** 2, aa)
    Phi5, Q5 = van_loan(system.A, W, 5e-3)
    n = Phi1.shape[0]
    np.testing.assert_allclose(Phi_q[:n, :n], Phi5, atol=1e-12)
    assert np.max(np.abs(Q_q[:n, :n] - Q5)) < 1e-9 * np.max(np.abs(Q5))
    u = np.random.default_rng(0).standard_normal(1003)
    A_g, B_g, C_g = aa.state_space()
    _, out, _ = signal.dlsim((A_g, B_g, C_g, np.zeros((1, 1)), 1e-3), u)
    np.testing.assert_allclose(decimate(u[None], 1000.0).y[0], out[::5, 0], atol=1e-13)


# --- estimates against the truth ----------------------------------------------------------------

@pytest.mark.slow
def test_estimates_track_tyre_deflection_and_suspension_travel_at_the_instrumented_corner():
    """Smoothed estimates at 200 Hz: tyre deflection within 10 % of the truth's RMS (reached 6.7 %),
    suspension travel within 3 % (1.6 %); the filter's own standard deviation matches the actual
    error within 15 %; the causal filter is worse on tyre deflection (the decimator's lag), at the
    data rate (1 kHz) the smoothed tyre deflection is within 7 % (5.1 %)."""
    y, sim = drive()
    result = filter_window(y, FS_NODE_HZ, SPEED_KMH, PARAMS)
    k = slice(result.burn_in, None)
    for name, limit in (("tyre_deflection_front_left", 0.10),
                        ("suspension_travel_front_left", 0.03)):
        truth = sim[name][::5][k]
        assert rel_rms(result[name][k], truth) < limit
        error = np.sqrt(np.mean((result[name][k] - truth) ** 2))
        assert error == pytest.approx(result.std_of(name)[0], rel=0.15)
    causal = filter_window(y, FS_NODE_HZ, SPEED_KMH, PARAMS, smooth=False)
    truth = sim["tyre_deflection_front_left"][::5][k]
    assert rel_rms(causal["tyre_deflection_front_left"][k], truth) > 2 * rel_rms(
        result["tyre_deflection_front_left"][k], truth)
    at_rate = run_kalman(y, FS_NODE_HZ, SPEED_KMH, PARAMS)
    k = slice(at_rate.burn_in, None)
    name = "tyre_deflection_front_left"
    assert rel_rms(at_rate[name][k], sim[name][k]) < 0.07


def test_ride_metrics_from_estimates_match_the_simulation():
    """W_k RMS of the estimated strut-top acceleration within 2 % of that of the true one
    (model.comfort), peak suspension travel and tyre deflection within 5 %; on a class E road at
    80 km/h the time near lift-off (contact force below 10 % of the static load) within 15 % of
    the true time."""
    y, sim = drive()
    metrics = ride_metrics(filter_window(y, FS_NODE_HZ, SPEED_KMH, PARAMS))
    k0 = int(metrics.window_s[0] * FS_NODE_HZ)
    true_wk = wk_rms(sim["body_acceleration_front_left"], FS_NODE_HZ)
    assert metrics.comfort["front_left"].wk_rms_ms2 == pytest.approx(true_wk, rel=0.02)
    assert metrics.suspension_travel_peak_m["front_left"] == pytest.approx(
        np.abs(sim["suspension_travel_front_left"][k0:]).max(), rel=0.05)
    assert metrics.tyre_deflection_peak_m["front_left"] == pytest.approx(
        np.abs(sim["tyre_deflection_front_left"][k0:]).max(), rel=0.05)
    y, sim = drive(speed_kmh=80.0, record_s=30.0, road_class="E")
    metrics = ride_metrics(filter_window(y, FS_NODE_HZ, 80.0, PARAMS))
    static = PARAMS.static_corner_load_n[0]
    k0 = int(metrics.window_s[0] * FS_NODE_HZ)
    true_near = np.sum(static + sim["tyre_force_front_left"][k0:] < 0.1 * static) / FS_NODE_HZ
    assert true_near > 1.0
    assert metrics.near_lift_off_s["front_left"] == pytest.approx(true_near, rel=0.15)


# --- consistency -------------------------------------------------------------------------------

@pytest.mark.slow
def test_nis_is_consistent_with_the_true_model():
    """Mean NIS inside the two-sided 95 % chi-square band, at 200 Hz (decimated) and at the data
    rate."""
    y, _ = drive()
    assert filter_window(y, FS_NODE_HZ, SPEED_KMH, PARAMS).nis_test().consistent
    assert run_kalman(y, FS_NODE_HZ, SPEED_KMH, PARAMS).nis_test().consistent
    y, _ = drive(SOFT_TYRE_SCALE)
    assert filter_window(y, FS_NODE_HZ, SPEED_KMH, PARAMS, faults=SOFT_TYRE).nis_test().consistent


def test_nis_rejects_the_nominal_model_when_the_front_left_tyre_is_35_percent_softer():
    y, _ = drive(SOFT_TYRE_SCALE)
    test = filter_window(y, FS_NODE_HZ, SPEED_KMH, PARAMS).nis_test()
    assert test.mean_nis > test.upper and test.p_value < 1e-6


@pytest.mark.parametrize("fs_hz, target_hz",
                         [pytest.param(10000.0, 10000.0, marks=pytest.mark.slow),
                          (10000.0, 200.0), (1000.0, 100.0)])
def test_nis_is_consistent_from_100_hz_to_10_khz(fs_hz, target_hz):
    y, _ = drive(record_s=12.0, fs_hz=fs_hz)
    result = filter_window(y, fs_hz, SPEED_KMH, PARAMS, analysis_fs_hz=target_hz)
    assert result.fs_hz == target_hz and result.nis_test().consistent


def test_tyre_damping_enters_through_the_road_rate_states():
    """With c_t > 0 the road's rate v C A xi drives the tyre dampers: the model with c_t = 150 N s/m
    is consistent on data simulated with it, the model without tyre damping is not."""
    y, _ = drive(record_s=30.0, tyre_damping=150.0)
    damped = PARAMS.replace(c_t=(150.0,) * 4)
    assert filter_window(y, FS_NODE_HZ, SPEED_KMH, damped).nis_test().consistent
    test = filter_window(y, FS_NODE_HZ, SPEED_KMH, PARAMS).nis_test()
    assert test.mean_nis > test.upper


def test_speed_channel_segments_and_a_speed_change():
    """40 then 80 km/h: two segments at model speeds within 0.5 %, the state carried across; NIS
    consistent."""
    legs = ((30.0, 40.0), (30.0, 80.0))
    y, _ = drive(speed_kmh=legs)
    speed = np.concatenate([np.full(30000, 40.0), np.full(30000, 80.0)])
    bounds, speeds = speed_segments(speed[::5], 12000, 200.0)
    assert list(bounds) == [0, 6000, 12000]
    np.testing.assert_allclose(speeds, [40.0, 80.0], rtol=0.005)
    assert filter_window(y, FS_NODE_HZ, speed, PARAMS).nis_test().consistent


# --- likelihood ----------------------------------------------------------------------------------

@pytest.mark.slow
def test_log_likelihood_is_maximal_at_the_true_tyre_stiffness_and_damping():
    """On the 60 s record: the grid maximum over k_t1 and c_1 scales lies at the truth, and the fit
    (L-BFGS-B from 15 % off) lands within 4 % (seeds 1-5: at most 1.8 % for k_t, 2.9 % for c) with
    the truth inside its 99 % interval; on the soft-tyre record it finds 0.65."""
    y, _ = drive()
    d = decimate(y, FS_NODE_HZ)
    scales = np.array([0.85, 0.9, 0.95, 1.0, 1.05, 1.1, 1.15])
    for name in ("tyre_stiffness_scale_front_left", "damper_scale_front_left"):
        ll = log_likelihood_grid(d.y, d.fs_hz, SPEED_KMH, PARAMS, [{name: s} for s in scales],
                                 anti_alias=d.anti_alias)
        assert scales[np.argmax(ll)] == 1.0
    start = {"tyre_stiffness_scale_front_left": 1.15, "damper_scale_front_left": 0.85}
    fit = fit_parameters(d.y, d.fs_hz, SPEED_KMH, PARAMS, start, anti_alias=d.anti_alias,
                         confidence=0.99)
    assert fit.converged
    np.testing.assert_allclose(fit.values, [1.0, 1.0], atol=0.04)
    assert np.all((fit.ci_low < 1.0) & (1.0 < fit.ci_high))
    assert np.all(fit.std > 0.003) and np.all(fit.std < 0.03)
    y, _ = drive(SOFT_TYRE_SCALE)
    d = decimate(y, FS_NODE_HZ)
    soft = fit_parameters(d.y, d.fs_hz, SPEED_KMH, PARAMS, {"tyre_stiffness_scale_front_left": 1.0},
                          anti_alias=d.anti_alias)
    assert soft["tyre_stiffness_scale_front_left"] == pytest.approx(0.65, abs=0.02)


@pytest.mark.slow
def test_road_level_and_waviness_are_estimated_from_the_data():
    """From a class B level and waviness 2.3 the fit finds the synthesis' class C level
    G_d(n0) = 256e-6 m^3 within 5 % and waviness 2 within 0.05, both inside their 99 %
    intervals."""
    y, _ = drive()
    d = decimate(y, FS_NODE_HZ)
    fit = fit_parameters(d.y, d.fs_hz, SPEED_KMH, PARAMS,
                         {"road_gd_n0_m3": 64e-6, "road_waviness": 2.3},
                         anti_alias=d.anti_alias, confidence=0.99)
    assert fit["road_gd_n0_m3"] == pytest.approx(256e-6, rel=0.05)
    assert fit["road_waviness"] == pytest.approx(2.0, abs=0.05)
    assert np.all((fit.ci_low < [256e-6, 2.0]) & ([256e-6, 2.0] < fit.ci_high))


def test_log_likelihood_is_the_gaussian_density_of_the_innovations():
    """Second method: sum of scipy.stats.multivariate_normal.logpdf(e_k, 0, S_k) of filterpy's own
    innovations, started at the steady state, equals log_likelihood; windows stacked on a leading
    axis give the same values as one by one."""
    y, _ = drive(record_s=10.0)
    d = decimate(y, FS_NODE_HZ)
    model = filter_model(PARAMS, SENSORS, RoadModel(), d.fs_hz, SPEED_KMH, d.anti_alias, ())
    ref = run_filterpy(model, d.y, P0=steady_state(model).P_prior)
    k0 = 400
    expected = sum(scipy.stats.multivariate_normal.logpdf(ref.innovations[:, k], cov=ref.S[k])
                   for k in range(k0, d.y.shape[1]))
    ll = log_likelihood(d.y, d.fs_hz, SPEED_KMH, PARAMS, anti_alias=d.anti_alias,
                        burn_in_s=k0 / d.fs_hz)
    assert float(ll) == pytest.approx(expected, rel=1e-10)
    windows = np.stack([d.y, 0.5 * d.y, d.y[:, ::-1]])
    batch = log_likelihood(windows, d.fs_hz, SPEED_KMH, PARAMS, anti_alias=d.anti_alias)
    one_by_one = [log_likelihood(w, d.fs_hz, SPEED_KMH, PARAMS, anti_alias=d.anti_alias)
                  for w in windows]
    np.testing.assert_allclose(batch, one_by_one, rtol=1e-12)


def test_named_parameters_change_the_model():
    params, road = with_parameters(PARAMS, RoadModel(), {
        "tyre_stiffness_scale_front_left": 0.8, "damper_scale_rear_right": 0.7,
        "dtps_gain_scale": 0.9, "road_gd_n0_m3": 1e-3, "road_waviness": 2.3,
        "road_coherence_cpm": 0.1})
    assert params.k_t[0] == pytest.approx(0.8 * PARAMS.k_t[0]) and params.k_t[1] == PARAMS.k_t[1]
    assert params.c[3] == pytest.approx(0.7 * PARAMS.c[3])
    assert params.dtps_gain_kpa_per_mm == pytest.approx(0.9 * PARAMS.dtps_gain_kpa_per_mm)
    assert (road.gd_n0_m3, road.waviness, road.coherence_cpm) == (1e-3, 2.3, 0.1)
    with pytest.raises(ParameterError, match="tyre_pressure"):
        with_parameters(PARAMS, RoadModel(), {"tyre_pressure": 2.0})


# --- fast path against the reference ---------------------------------------------------------

@pytest.mark.slow
def test_fast_path_equals_filterpy():
    """Started at the steady state, filterpy's KalmanFilter and the steady-state recursion agree
    over the whole record (1e-9 of each quantity's RMS; filterpy's rts_smoother and ours to 1e-6);
    started from the stationary prior, filterpy converges onto the fast path: the transient (the
    slowest closed-loop mode, about 30 s at 60 km/h) decays until the instrumented corner agrees
    to 1e-6."""
    y, _ = drive(record_s=20.0)
    d = decimate(y, FS_NODE_HZ)
    model = filter_model(PARAMS, SENSORS, RoadModel(), d.fs_hz, SPEED_KMH, d.anti_alias)
    ssf = steady_state(model)
    ref = run_filterpy(model, d.y, P0=ssf.P_prior, smooth=True)
    fast = run_steady_state(ssf, d.y, keep_states=True)
    rms = np.sqrt(np.mean(ref.estimates(model) ** 2, axis=1))[:, None]
    assert np.max(np.abs(fast.estimates - ref.estimates(model)) / rms) < 1e-9
    assert np.max(np.abs(fast.innovations - ref.innovations)) < 1e-9 * np.abs(ref.innovations).max()
    smoothed, _ = smooth_steady_state(ssf, fast)
    assert np.max(np.abs(smoothed - model.C_q @ ref.x_smooth) / rms) < 1e-6

    y, _ = drive(record_s=240.0)
    d = decimate(y, FS_NODE_HZ)
    ref = run_filterpy(model, d.y)
    fast = run_steady_state(ssf, d.y)
    late = slice(-int(20 * d.fs_hz), None)  # the last 20 s of 240
    corner = [model.quantities.index(q)
              for q in ("tyre_deflection_front_left", "suspension_travel_front_left")]
    diff = np.abs(fast.estimates[corner, late] - ref.estimates(model)[corner, late])
    assert np.max(diff / rms[corner]) < 1e-6
    innovation_diff = np.abs(fast.innovations[:, late] - ref.innovations[:, late])
    assert np.max(innovation_diff) < 1e-6 * np.abs(ref.innovations).max()
    early = slice(int(2 * d.fs_hz), int(22 * d.fs_hz))
    early_diff = np.abs(fast.estimates[corner, early] - ref.estimates(model)[corner, early])
    assert np.max(early_diff / rms[corner]) > 1e-5


@pytest.mark.slow
def test_batched_streams_equal_single_runs_and_runs_chain():
    """Many streams in one call (no chunks) = one stream (cut into chunks internally); a record
    split in two and continued from x_next = the whole record."""
    model = filter_model(PARAMS, SENSORS, RoadModel(), 200.0, 50.0)
    ssf = steady_state(model)
    y = np.random.default_rng(3).standard_normal((600, 2, 1500)) * np.array([[0.5], [0.2]])
    batch = run_steady_state(ssf, y)
    one = run_steady_state(ssf, y[7])
    atol = 1e-12 * np.abs(one.estimates).max()
    np.testing.assert_allclose(batch.estimates[7], one.estimates, rtol=0, atol=atol)
    first = run_steady_state(ssf, y[7, :, :777])
    second = run_steady_state(ssf, y[7, :, 777:], x0=first.x_next)
    joined = np.concatenate([first.estimates, second.estimates], axis=-1)
    np.testing.assert_allclose(joined, one.estimates, rtol=0, atol=atol)


@pytest.mark.parametrize("n, n_u, n_out", [(32, 2, 4), (9, 3, 2), (6, 2, 6 + 4)],
                         ids=["fleet-shape", "small", "states-kept"])
@pytest.mark.parametrize("streams, n_samples",
                         [(1, 1000), (3, 137), (BLOCK_COLUMNS + 88, 50), (2, 3)])
def test_recursion_equals_the_sample_by_sample_loop(n, n_u, n_out, streams, n_samples):
    """The lifted recursion (m samples a product, chunks of a stream side by side, the state at N
    carried inside the last lifted step) against ``x[k+1] = A x[k] + B u[k]``,
    ``out[k] = C x[k] + D u[k]`` one sample at a time: outputs and x[N] to 1e-12 of their size,
    for m of 11 (a fleet batch's shape), 4 and 1 (more outputs than states, as with the states
    kept), record lengths that are and are not multiples of m and of the chunks, fewer samples
    than m, and more streams than one block of columns."""
    rng = np.random.default_rng(n * 1000 + streams)
    A = rng.standard_normal((n, n))
    A *= 0.97 / np.max(np.abs(np.linalg.eigvals(A)))  # stable, as a filter's F is
    B, C = rng.standard_normal((n, n_u)), rng.standard_normal((n_out, n))
    D = rng.standard_normal((n_out, n_u))
    u = rng.standard_normal((streams, n_u, n_samples))
    x0 = rng.standard_normal((streams, n))
    out, x_next = recursion(np.hstack([A, B]), np.hstack([C, D]), u, x0)
    expected, x = np.empty_like(out), x0.T
    for k in range(n_samples):
        expected[..., k] = (C @ x + D @ u[..., k].T).T
        x = A @ x + B @ u[..., k].T
    assert np.max(np.abs(out - expected)) < 1e-12 * np.abs(expected).max()
    assert np.max(np.abs(x_next - x.T)) < 1e-12 * np.abs(x).max()


# --- errors --------------------------------------------------------------------------------------

def test_bad_input_names_the_field():
    y, _ = drive(record_s=4.0)
    with pytest.raises(ParameterError, match="^y:"):
        filter_window(y[:1], FS_NODE_HZ, SPEED_KMH, PARAMS)
    with pytest.raises(ParameterError, match="^speed_kmh:"):
        filter_window(y, FS_NODE_HZ, np.full(10, 50.0), PARAMS)
    with pytest.raises(ParameterError, match="^accelerometers:"):
        Sensors(accelerometers=("front_middle",))
    with pytest.raises(ParameterError, match="^anti_alias:"):
        filter_model(PARAMS, SENSORS, RoadModel(), 250.0, 50.0, AntiAlias(1000.0, 5, 80.0))
    with pytest.raises(ParameterError, match="^waviness:"):
        RoadModel(waviness=4.0)
