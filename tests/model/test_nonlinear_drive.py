"""Drives with the nonlinear options (fixed-step RK4, chunks side by side, model.fixed_step)
against independent references: the exact linear recursion, scipy.signal.lsim, scipy's
adaptive RK45, one sequential integration, the mean of the equations of motion, an impact's
scaling and the linear frequency response."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal
import scipy.stats

from model import fixed_step
from model.frf import frequency_response
from model.modal import modes
from model.parameters import CORNERS, ZAFIRA_2001
from model.roads import KMH_TO_MS, distance_from_speed, road_psd, track_coherence
from model.sensors import RoadSegment, SensorNoise, drive_road, envelopment_gain, simulate_drive
from model.simulate import Nonlinear, simulate, with_tyre_damping
from model.system import second_order, state_space, suspension_selector

QUIET = SensorNoise(accelerometer_ms2_rthz=0.0, dtps_kpa_rthz=0.0)
#: A bump stop no road here reaches (1 m of compression) keeps the RK4 path, not the linear one.
NEVER_REACHED = Nonlinear(bump_stop_clearance_m=1.0, bump_stop_stiffness_n_per_m=1e5)


def _road(duration_s: float, fs_hz: float, road_class: str = "D", speed_kmh: float = 60.0,
          seed: int = 5, params=ZAFIRA_2001):
    """t, z_r, dz_r of a drive on one ISO 8608 road (model.sensors' road, enveloped)."""
    t = np.arange(int(duration_s * fs_hz)) / fs_hz
    v = np.full(t.size, speed_kmh)
    x = distance_from_speed(t, v)
    road = drive_road(t, x, [RoadSegment(0.0, road_class, seed=seed)], params.wheelbase_m,
                      0.2, 10.0)
    return (t, *road.inputs(x, v, params.wheelbase_m))


def _compression(sim) -> np.ndarray:
    """Suspension compression z_u - z_s,corner (4, n), m."""
    return -np.array([sim[f"suspension_travel_{c}"] for c in CORNERS])


# --- the integrator on a one-degree-of-freedom oscillator --------------------------------------

def _oscillator(omega: float = 2 * np.pi * 2.0, zeta: float = 0.3):
    """x = [q, q'], q'' = -w^2 q - 2 zeta w q' + w^2 u: A (2, 2), B (2, 1)."""
    A = np.array([[0.0, 1.0], [-omega**2, -2 * zeta * omega]])
    B = np.array([[0.0], [omega**2]])
    return A, B


def test_rk4_without_extra_forces_is_lsim_within_the_steps_error():
    """Against scipy.signal.lsim (matrix exponential, input linear between samples, as here):
    the relative error of a forced mode is about |z|^4 / (120 zeta), z = |lambda| h."""
    A, B = _oscillator()
    fs = 100.0
    t = np.arange(2000) / fs
    u = np.sin(2 * np.pi * 1.7 * t)[None, :] + 0.3 * np.sign(np.sin(2 * np.pi * 0.3 * t))[None, :]
    _, y, x_exact = scipy.signal.lsim((A, B, np.eye(2), np.zeros((2, 1))), u[0], t)
    n_sub = fixed_step.substeps(1 / fs, 2 * np.pi * 2.0)
    x, report = fixed_step.integrate(A, B, lambda x, u: np.zeros((1, x.shape[1])), u,
                                     np.zeros(2), np.zeros((2, t.size)), 1 / fs, n_sub, 300)
    z = 2 * np.pi * 2.0 * report.step_s
    bound = z**4 / (120 * 0.3)
    error = np.abs(x[0] - x_exact[:, 0]).max() / np.abs(x_exact[:, 0]).max()
    assert report.step_s == pytest.approx(1 / fixed_step.MIN_STEP_HZ)
    assert 0 < error < 3 * bound, (error, bound)  # the estimate, to a factor of 3


@pytest.mark.slow
def test_chunks_side_by_side_are_one_sequential_integration():
    """A stop (ten times the spring beyond 0.3 m of compression) and a damper twice as stiff
    moving down on the oscillator: chunked (several passes) against one chunk (sequential),
    to the junction tolerance."""
    A, B = _oscillator()
    omega = 2 * np.pi * 2.0

    def extra(x, u):
        compression = u[0] - x[0]
        return (10 * omega**2 * np.maximum(compression - 0.3, 0.0)
                - 2 * 0.3 * omega * np.minimum(x[1], 0.0))[None]

    fs = 100.0
    t = np.arange(3000) / fs
    u = np.sin(2 * np.pi * 0.9 * t)[None, :] + 0.4 * np.sin(2 * np.pi * 2.3 * t)[None, :]
    guess = scipy.signal.lsim((A, B, np.eye(2), np.zeros((2, 1))), u[0], t)[2].T  # linear
    one, sequential = fixed_step.integrate(A, B, extra, u, np.zeros(2), guess, 1 / fs, 20,
                                           t.size - 1)
    side, chunked = fixed_step.integrate(A, B, extra, u, np.zeros(2), guess, 1 / fs, 20, 150)
    assert (sequential.chunks, sequential.passes) == (1, 1)
    assert chunked.chunks == 20 and 2 < chunked.passes < 20
    scale = np.ptp(one, axis=1)[:, None]
    assert np.abs(side - one).max() > 0  # the passes really ran from other start states
    assert np.all(np.abs(side - one) < fixed_step.JUNCTION_RTOL * scale)


# --- the ride model --------------------------------------------------------------------------

def _rk4_error_bound(params, fs_hz: float) -> float:
    """max over modes of |z|^4 / (120 zeta) at RK4's step (model.fixed_step's estimate)."""
    h = 1.0 / (fs_hz * fixed_step.substeps(1.0 / fs_hz, 0.0))
    return max((2 * np.pi * m.natural_frequency_hz * h) ** 4 / (120 * m.damping_ratio)
               for m in modes(params))


@pytest.mark.slow
@pytest.mark.parametrize("case", ["rebound ratio 1, stop never reached",
                                  "one-sided tyres that keep contact, tyre damping"])
def test_inactive_options_on_the_rk4_path_are_the_linear_drive(case):
    """A 40 s drive (several chunks) through RK4 against the exact linear recursion: both see
    the same piecewise linear road, so they differ by RK4's error, bounded from the step."""
    if case.startswith("rebound"):
        params, kwargs, road = ZAFIRA_2001, {"nonlinear": NEVER_REACHED}, "D"
    else:  # class B: the front tyres' dynamic load stays far below their static load
        params, kwargs, road = (with_tyre_damping(ZAFIRA_2001, 300.0),
                                {"tyre_contact": "one-sided"}, "B")
    drive = dict(duration_s=40.0, speed_kmh=60.0, roads=[RoadSegment(0.0, road, seed=2)],
                 positions=CORNERS, noise=QUIET)
    linear = simulate_drive(params, **drive)
    rk4 = simulate_drive(params, **drive, **kwargs)
    if "tyre_contact" in kwargs:
        assert all(s == 0.0 for s in rk4.lift_off_s.values())
    bound = _rk4_error_bound(params, 1000.0)
    assert bound < 1e-8
    for a, b in zip(linear.channels[1:], rk4.channels[1:]):
        error = np.abs(b.samples - a.samples).max() / np.abs(a.samples).max()
        assert 0 < error < 3 * bound, (a.sensor, a.position, error, bound)


@pytest.mark.slow
def test_rk4_agrees_with_adaptive_rk45_with_every_option_on():
    """3 s of a class E road at 70 km/h with a 3:1 damper, a bump stop it reaches, one-sided
    tyres that lift off and tyre damping: the drive's RK4 against solve_ivp's RK45 (rtol 1e-8),
    the bump simulation's integrator, within 3e-5 of each output's range (model.fixed_step)."""
    params = with_tyre_damping(ZAFIRA_2001, 200.0)
    t, z_r, dz_r = _road(3.0, 1000.0, "E", 70.0)
    options = dict(outputs=["body_acceleration_front_left", "tyre_deflection_front_left",
                            "suspension_travel_rear_right"], tyre_contact="one-sided",
                   nonlinear=Nonlinear(3.0, 0.02, 2e5))
    rk45 = simulate(params, t, z_r, dz_r, **options)
    rk4 = simulate(params, t, z_r, dz_r, **options, integrator="rk4")
    assert rk45.lift_off["front_left"].lifted
    assert (-rk45["suspension_travel_rear_right"]).max() > 0.02  # the bump stop was reached
    for name in options["outputs"]:
        assert np.abs(rk4[name] - rk45[name]).max() < 3e-5 * np.ptp(rk45[name]), name


@pytest.mark.slow
def test_asymmetric_damper_moves_the_body_by_the_mean_force_balance():
    """Averaged over a drive, M q'' and C q' vanish, so K q_mean = K_r z_r_mean + Q_mean: the
    damper's mean force F_i = c_c E[v+] + c_r E[v-] = (c_c - c_r) E|v| / 2 (E v = 0) moves the
    mean compression by S K^-1 (-S' F). Stiffer in rebound (r = 3) the car sits lower on its
    springs (compression > 0), softer (r = 1/3) higher; the travel's skew follows."""
    t, z_r, dz_r = _road(120.0, 500.0)
    outputs = ([f"suspension_travel_{c}" for c in CORNERS]
               + [f"{q}_velocity_{c}" for q in ("wheel", "body") for c in CORNERS])
    linear = _compression(simulate(ZAFIRA_2001, t, z_r, dz_r, outputs=outputs))
    K, S = second_order(ZAFIRA_2001).K, suspension_selector(ZAFIRA_2001)
    c = ZAFIRA_2001.corner_array("c")
    skew = {1.0: scipy.stats.skew(linear, axis=1)}
    for r in (3.0, 1 / 3):
        sim = simulate(ZAFIRA_2001, t, z_r, dz_r, outputs=outputs, nonlinear=Nonlinear(r),
                       integrator="rk4")
        d = _compression(sim)
        v = np.array([sim[f"wheel_velocity_{k}"] - sim[f"body_velocity_{k}"] for k in CORNERS])
        c_c = 2 * c / (1 + r)
        mean_force = (c_c - r * c_c) * np.abs(v).mean(axis=1) / 2
        expected = S @ np.linalg.solve(K, -S.T @ mean_force)
        offset = d.mean(axis=1) - linear.mean(axis=1)
        np.testing.assert_allclose(offset, expected, rtol=0.01)
        assert np.all(np.sign(offset) == np.sign(r - 1)) and np.abs(offset).min() > 0.005
        skew[r] = scipy.stats.skew(d, axis=1)
    assert np.all(skew[3.0] > skew[1.0]) and np.all(skew[1.0] > skew[1 / 3])


@pytest.mark.slow
def test_a_bump_stop_holds_the_suspension_near_its_clearance():
    """A class D road compresses the linear suspension to 57-60 mm; with a 20 mm clearance the
    stop is reached, and how far it is overrun falls with its stiffness k_b between a steady
    load's law, overrun ~ 1 / (k + k_b), and an impact's, ~ sqrt(1 / (k + k_t + k_b)) (a wheel
    landing on the stop, held by its spring and tyre too); at 3.2e6 N/m (90 springs) the
    suspension stays within 6 mm of the clearance."""
    t, z_r, dz_r = _road(60.0, 500.0)
    outputs = [f"suspension_travel_{c}" for c in CORNERS]
    clearance = 0.02
    linear = _compression(simulate(ZAFIRA_2001, t, z_r, dz_r, outputs=outputs)).max(axis=1)
    assert np.all(linear > 2.5 * clearance)
    overrun = {}
    for k_b in (2e5, 8e5, 3.2e6):
        sim = simulate(ZAFIRA_2001, t, z_r, dz_r, outputs=outputs,
                       nonlinear=Nonlinear(1.0, clearance, k_b), integrator="rk4")
        overrun[k_b] = _compression(sim).max(axis=1) - clearance
    assert np.all(overrun[2e5] > 0)
    k, k_t = ZAFIRA_2001.corner_array("k"), ZAFIRA_2001.corner_array("k_t")
    for soft, stiff in ((2e5, 8e5), (8e5, 3.2e6)):
        ratio = overrun[stiff] / overrun[soft]
        steady, impact = (k + soft) / (k + stiff), np.sqrt((k + k_t + soft) / (k + k_t + stiff))
        assert np.all((ratio > steady) & (ratio < impact)), (ratio, steady, impact)
    assert np.all(overrun[3.2e6] < 0.006)
    assert np.all(overrun[3.2e6] < 0.15 * (linear - clearance))


def _dtps_model_psd(params, f_hz, speed_kmh, road_class, waviness=2.0):
    """H S_rr H^H of the front-left tyre deflection on a drive's road (as test_sensors)."""
    v = speed_kmh * KMH_TO_MS
    H = frequency_response(state_space(params), f_hz, outputs=["tyre_deflection_front_left"]
                           ).H[0][:, 0]
    n = f_hz / v
    G = road_psd(n, road_class, waviness) / v * envelopment_gain(n) ** 2
    delay = np.exp(-2j * np.pi * f_hz * params.wheelbase_m / v)
    left, right = H[:, 0] + delay * H[:, 2], H[:, 1] + delay * H[:, 3]
    gamma = track_coherence(n, 0.1)
    return G * (abs(left) ** 2 + abs(right) ** 2 + 2 * gamma * np.real(left * np.conj(right)))


@pytest.mark.parametrize("path", ["linear", pytest.param("rk4", marks=pytest.mark.slow)])
def test_tyre_damping_lowers_the_dtps_wheel_hop_peak_as_the_frf_predicts(path):
    """Welch spectra of the DTPS on the same road with c_t = 0 and 500 N s/m: about the wheel
    hop (+-1 Hz about the undamped car's peak in 5-12 Hz, 6.75 Hz on this road) the spectrum
    falls by the ratio of the linear model's spectra H S_rr H^H there (the road's spectrum
    cancels: one road, two cars), within 1 %."""
    fs, speed, c_t = 200.0, 60.0, 500.0
    kwargs = {} if path == "linear" else {"nonlinear": NEVER_REACHED}
    measured, model = [], []
    for params in (ZAFIRA_2001, with_tyre_damping(ZAFIRA_2001, c_t)):
        drive = simulate_drive(params, 300.0, speed, rate_hz=fs,
                               roads=[RoadSegment(0.0, "C", seed=4)], noise=QUIET, **kwargs)
        f, P = scipy.signal.welch(drive.channel("tyre_pressure", "front_left").samples, fs=fs,
                                  nperseg=int(8 * fs))
        measured.append(P[1:])
        model.append(_dtps_model_psd(params, f[1:], speed, "C"))
    f = f[1:]
    band = (f >= 5.0) & (f <= 12.0)
    hop = np.abs(f - f[band][np.argmax(model[0][band])]) <= 1.0
    drop = measured[1][hop].mean() / measured[0][hop].mean()
    predicted = model[1][hop].mean() / model[0][hop].mean()
    assert drop == pytest.approx(predicted, rel=0.01)
    assert predicted < 0.85  # the damping shows


def test_options_that_are_all_off_keep_the_exact_linear_recursion():
    """Rebound ratio 1 and no bump-stop spring, linear tyres: not one sample differs from the
    default drive's (the linear path, not RK4, which would differ at 1e-9)."""
    drive = dict(duration_s=10.0, speed_kmh=60.0, roads=[RoadSegment(0.0, "D")], seed=2)
    default = simulate_drive(ZAFIRA_2001, **drive)
    off = simulate_drive(ZAFIRA_2001, **drive, tyre_contact="linear",
                         nonlinear=Nonlinear(damper_rebound_ratio=1.0, bump_stop_clearance_m=0.01,
                                             bump_stop_stiffness_n_per_m=0.0))
    for a, b in zip(default.channels, off.channels):
        np.testing.assert_array_equal(a.samples, b.samples)
    stop = simulate_drive(ZAFIRA_2001, **drive, nonlinear=NEVER_REACHED)
    assert not np.array_equal(default.channels[1].samples, stop.channels[1].samples)


def test_one_sided_tyres_in_the_air_read_as_free_tyres():
    """A rough road at speed lifts the front tyres: with linear tyres the DTPS reads the
    tension a tyre cannot carry, one-sided tyres never read below their free shape,
    -g_p F_static / k_t; the stream says how long each tyre was off the road."""
    drive = dict(duration_s=5.0, speed_kmh=90.0, roads=[RoadSegment(0.0, "F", seed=1)],
                 noise=QUIET)
    linear = simulate_drive(ZAFIRA_2001, **drive)
    one_sided = simulate_drive(ZAFIRA_2001, **drive, tyre_contact="one-sided")
    free_kpa = -(ZAFIRA_2001.dtps_gain_kpa_per_m() * ZAFIRA_2001.static_corner_load_n[0]
                 / ZAFIRA_2001.k_t[0])
    pressure = [s.channel("tyre_pressure", "front_left").samples for s in (linear, one_sided)]
    assert pressure[0].min() < free_kpa - 1.0
    assert pressure[1].min() == pytest.approx(free_kpa, rel=1e-9)
    assert linear.lift_off_s["front_left"] > 0 and one_sided.lift_off_s["front_left"] > 0
