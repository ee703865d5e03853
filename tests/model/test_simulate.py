"""Time simulation against a second method, conservation, linearity and the FRF."""

import numpy as np
import pytest
import scipy.integrate
import scipy.linalg

from model.frf import frequency_response
from model.metrics import METRIC_OUTPUTS
from model.parameters import CORNERS, ZAFIRA_2001, ParameterError
from model.roads import Bump, bump_inputs
from model.simulate import (
    ONE_SIDED_ATOL,
    ONE_SIDED_RTOL,
    Nonlinear,
    bump_stop_force_n,
    damper_force_n,
    simulate,
)
from model.system import second_order, state_space, suspension_selector

FS_HZ = 500.0


def smooth_road(t):
    """A smooth, asymmetric four-wheel road (m) and its rate (m/s)."""
    f = np.array([[0.7], [1.3], [2.9], [6.1]])
    a = np.array([[0.01], [0.007], [0.004], [0.002]])
    return a * np.sin(2 * np.pi * f * t), a * 2 * np.pi * f * np.cos(2 * np.pi * f * t)


@pytest.mark.slow
def test_exact_discretisation_matches_adaptive_integration():
    """Second method: solve_ivp on x' = A x + B u with the road linear between samples (FOH's
    premise)."""
    t = np.arange(0, 4, 1 / FS_HZ)
    z, _ = smooth_road(t)
    sim = simulate(ZAFIRA_2001, t, z, outputs=["heave"])
    ss = state_space(ZAFIRA_2001)

    def rhs(tt, x):
        return ss.A @ x + ss.B @ np.array([np.interp(tt, t, zi) for zi in z])

    ref = scipy.integrate.solve_ivp(rhs, (0, t[-1]), np.zeros(14), t_eval=t, rtol=1e-11,
                                    atol=1e-14, max_step=1 / FS_HZ)
    scale = np.max(np.abs(ref.y), axis=1, keepdims=True)
    assert np.max(np.abs(sim.x - ref.y) / scale) < 1e-6


@pytest.mark.slow
def test_tyre_damping_rate_inputs_converge_with_sampling():
    """With c_t > 0 the rate input enters too; the FOH error on a smooth road falls as h^2."""
    p = ZAFIRA_2001.replace(c_t=(150.0,) * 4)
    ss = state_space(p)

    def rhs(tt, x):
        zz, dd = smooth_road(np.array([tt]))
        return ss.A @ x + ss.B @ np.concatenate([zz[:, 0], dd[:, 0]])

    errors = []
    for fs in (250.0, 1000.0):
        t = np.arange(0, 2, 1 / fs)
        z, dz = smooth_road(t)
        x = simulate(p, t, z, dz).x
        ref = scipy.integrate.solve_ivp(rhs, (0, t[-1]), np.zeros(14), t_eval=t, rtol=1e-11,
                                        atol=1e-14).y
        errors.append(np.max(np.abs(x - ref)) / np.max(np.abs(ref)))
    assert errors[1] < 3e-4
    assert errors[0] / errors[1] == pytest.approx(16, rel=0.25)


def test_energy_is_conserved_without_damping():
    """Undamped, road at rest: T + V = q'Mq/2 + qKq/2 stays at its initial value."""
    p = ZAFIRA_2001.replace(c=(0.0,) * 4)
    t = np.arange(0, 10, 1 / FS_HZ)
    x0 = np.zeros(14)
    x0[[0, 1, 3]] = [0.02, 0.01, -0.005]
    sim = simulate(p, t, np.zeros((4, t.size)), x0=x0)
    sys2 = second_order(p)
    q, dq = sim.x[:7], sim.x[7:]
    energy = 0.5 * np.einsum("in,ij,jn->n", dq, sys2.M, dq) + 0.5 * np.einsum(
        "in,ij,jn->n", q, sys2.K, q)
    assert np.max(np.abs(energy / energy[0] - 1)) < 1e-9


def test_superposition():
    t = np.arange(0, 3, 1 / FS_HZ)
    z1, _ = smooth_road(t)
    z2 = np.roll(z1, 1, axis=0) * 0.5
    s1, s2 = simulate(ZAFIRA_2001, t, z1), simulate(ZAFIRA_2001, t, z2)
    s12 = simulate(ZAFIRA_2001, t, 2 * z1 - 3 * z2)
    assert np.allclose(s12.x, 2 * s1.x - 3 * s2.x, atol=1e-12)


@pytest.mark.parametrize("f_hz, output", [(1.2, "heave"), (8.0, "wheel_displacement_front_left"),
                                          (8.0, "body_acceleration_front_left"),
                                          (4.0, "tyre_force_rear_right")])
def test_steady_state_sine_matches_frequency_response(f_hz, output):
    """Least-squares amplitude and phase of the steady-state response = H(j 2 pi f)."""
    fs = 2000.0
    t = np.arange(0, 12, 1 / fs)
    z = np.zeros((4, t.size))
    z[0] = 0.01 * np.sin(2 * np.pi * f_hz * t)
    z[3] = 0.004 * np.sin(2 * np.pi * f_hz * t + 0.3)
    y = simulate(ZAFIRA_2001, t, z, outputs=[output])[output]
    tail = t > 8
    omega_t = 2 * np.pi * f_hz * t[tail]
    basis = np.column_stack([np.sin(omega_t), np.cos(omega_t)])
    (a_s, a_c), *_ = np.linalg.lstsq(basis, y[tail], rcond=None)
    measured = a_s + 1j * a_c  # y = Im(measured e^{j w t}) with sin/cos coefficients
    H = frequency_response(state_space(ZAFIRA_2001), [f_hz], [output], ["z_r1", "z_r4"]).H[0, 0, 0]
    expected = 0.01 * H[0] + 0.004 * np.exp(0.3j) * H[1]
    assert measured == pytest.approx(expected, rel=2e-4)


def test_modal_frequencies_match_frequency_response_peaks_when_lightly_damped():
    """Second method: FRF peaks of a lightly damped car sit at the damped modal frequencies."""
    from model.modal import modes
    p = ZAFIRA_2001.replace(c=tuple(0.05 * c for c in ZAFIRA_2001.c))
    f = np.linspace(5, 10, 20001)
    hop = [m for m in modes(p) if m.label == "front_axle_hop"][0]
    r = frequency_response(state_space(p), f, ["z_u1"], ["front_axle"])
    f_peak = f[np.argmax(np.abs(r("z_u1", "front_axle")))]
    # peak of displacement response: f_d sqrt(1 - 2 zeta^2) / sqrt(1 - zeta^2) for a single mode
    assert f_peak == pytest.approx(hop.natural_frequency_hz, rel=5e-3)


@pytest.mark.slow
def test_lift_off_reported_against_static_load_and_one_sided_tyre_never_pulls():
    """A 10 cm step at the front wheels throws them off: the linear tyre pulls, the one-sided
    not."""
    fs = 2000.0
    t = np.arange(0, 1.5, 1 / fs)
    z = np.zeros((4, t.size))
    ramp = np.clip((t - 0.2) / 0.02, 0, 1) - np.clip((t - 0.24) / 0.02, 0, 1)
    z[:2] = 0.1 * ramp
    lin = simulate(ZAFIRA_2001, t, z)
    one = simulate(ZAFIRA_2001, t, z, tyre_contact="one-sided")
    static = ZAFIRA_2001.static_corner_load_n
    for i, c in enumerate(CORNERS[:2]):
        f = lin[f"tyre_force_{c}"]
        assert lin.lift_off[c].lifted == bool(np.any(f <= -static[i]))
        assert lin.lift_off[c].lifted
        assert lin.lift_off[c].min_contact_force_n < 0
        assert one.lift_off[c].min_contact_force_n >= -1e-9
        assert one.lift_off[c].time_without_contact_s > 0
    assert not lin.lift_off["rear_left"].lifted


def test_one_sided_equals_linear_while_tyres_keep_contact():
    t = np.arange(0, 3, 1 / FS_HZ)
    z, _ = smooth_road(t)
    lin = simulate(ZAFIRA_2001, t, z * 0.5)
    one = simulate(ZAFIRA_2001, t, z * 0.5, tyre_contact="one-sided")
    assert not any(corner.lifted for corner in lin.lift_off.values())
    # (2.7e-5 here, states up to 5.7e-2; seen: 5e-7-8e-7.)
    assert np.max(np.abs(lin.x - one.x)) <= rk45_error_bound(lin)


def rk45_error_bound(lin) -> float:
    """Bound on |RK45 - exact| for the same linear ODE with the road linear between samples.

    RK45's local error per step is at most delta = atol + rtol max|x| in each state. Each
    local error then propagates through e^{A t}, so after N steps the global error is at
    most N sup_t ||e^{A t}||_inf delta; max_step = dt makes N = t.size steps.
    """
    A = state_space(lin.params).A
    growth = max(np.abs(scipy.linalg.expm(A * (tk - lin.t_s[0]))).sum(axis=1).max()
                 for tk in lin.t_s[::25])
    delta = ONE_SIDED_ATOL + ONE_SIDED_RTOL * np.max(np.abs(lin.x))
    return lin.t_s.size * growth * delta


def test_bad_inputs_are_refused():
    t = np.arange(0, 1, 0.01)
    with pytest.raises(ValueError, match="shape"):
        simulate(ZAFIRA_2001, t, np.zeros((3, t.size)))
    with pytest.raises(ValueError, match="road rates"):
        simulate(ZAFIRA_2001.replace(c_t=(10.0,) * 4), t, np.zeros((4, t.size)))
    with pytest.raises(ValueError, match="tyre_contact"):
        simulate(ZAFIRA_2001, t, np.zeros((4, t.size)), tyre_contact="sticky")


def bump_crossing(height_m=0.05, speed_kmh=16.0):
    """The study's bump under all four wheels, 3 s at 1 kHz: (t, z_r)."""
    t = np.arange(-0.2, 3.0, 1e-3)
    z_r, _ = bump_inputs(t, Bump(height_m, 0.5, "half_sine"), speed_kmh, ZAFIRA_2001.wheelbase_m)
    return t, z_r


def test_each_nonlinear_option_off_is_the_linear_result_exactly():
    """Neutral options (ratio 1, no bump-stop stiffness, an infinite clearance) are the linear
    model: the same arrays, bit for bit."""
    t, z_r = bump_crossing()
    lin = simulate(ZAFIRA_2001, t, z_r, outputs=METRIC_OUTPUTS)
    for off in (Nonlinear(), Nonlinear(damper_rebound_ratio=1.0),
                Nonlinear(bump_stop_clearance_m=0.01, bump_stop_stiffness_n_per_m=0.0),
                Nonlinear(bump_stop_stiffness_n_per_m=1e6)):
        assert not off.active
        sim = simulate(ZAFIRA_2001, t, z_r, outputs=METRIC_OUTPUTS, nonlinear=off)
        assert np.array_equal(sim.x, lin.x)
        assert all(np.array_equal(sim[o], lin[o]) for o in METRIC_OUTPUTS)


def test_a_bump_stop_that_is_never_reached_leaves_the_integration_at_the_linear_result():
    """Second method: the nonlinear integrator (RK45) with a stop beyond the largest travel
    against the exact discretisation, within RK45's error bound."""
    t, z_r = bump_crossing()
    lin = simulate(ZAFIRA_2001, t, z_r)
    travel = np.max(suspension_selector(ZAFIRA_2001) @ lin.x[:7])
    far = simulate(ZAFIRA_2001, t, z_r, nonlinear=Nonlinear(
        bump_stop_clearance_m=1.5 * travel, bump_stop_stiffness_n_per_m=1e6))
    assert np.max(np.abs(far.x - lin.x)) <= rk45_error_bound(lin)


@pytest.mark.slow
def test_bump_stop_force_only_beyond_its_clearance_and_newton_on_the_body():
    """F_b = k_b max(d - clearance, 0): the car is the linear one until a corner's compression
    first reaches the clearance, and less compressed after; the body's heave acceleration is
    (sum of suspension forces, the stop's included) / m_s, by hand from the states."""
    p = ZAFIRA_2001
    t, z_r = bump_crossing(height_m=0.10)
    lin = simulate(p, t, z_r)
    S = suspension_selector(p)
    d_lin = S @ lin.x[:7]
    clearance = 0.5 * d_lin.max()
    nl = Nonlinear(bump_stop_clearance_m=clearance, bump_stop_stiffness_n_per_m=2e5)
    sim = simulate(p, t, z_r, outputs=("heave_acceleration",), nonlinear=nl)
    d, v = S @ sim.x[:7], S @ sim.x[7:]
    first = np.argmax((d_lin > clearance).any(axis=0))
    assert np.max(np.abs(sim.x[:, :first] - lin.x[:, :first])) <= rk45_error_bound(lin)
    assert d.max() < d_lin.max()
    f_stop = bump_stop_force_n(d, clearance, 2e5)
    assert np.all(f_stop[d <= clearance] == 0) and np.all(f_stop[d > clearance] > 0)
    f_s = p.corner_array("k")[:, None] * d + p.corner_array("c")[:, None] * v + f_stop
    np.testing.assert_allclose(p.m_s * sim["heave_acceleration"], f_s.sum(axis=0),
                               atol=1e-6 * np.abs(f_s).max())


def test_asymmetric_damper_cycle_energy_closed_form():
    """Over a cycle v = X w cos(w t): E = int F v dt = pi w X^2 (c_c + c_r) / 2 = pi w c X^2 for
    any ratio (the mean rate is kept), with the rebound half r times the compression half."""
    c, r, x_m, w = 3000.0, 3.0, 0.02, 2 * np.pi * 1.5
    t = np.linspace(0, 2 * np.pi / w, 200_001)
    v = x_m * w * np.cos(w * t)
    power = damper_force_n(c, v, r) * v
    energy = scipy.integrate.trapezoid(power, t)
    assert energy == pytest.approx(np.pi * w * c * x_m ** 2, rel=1e-6)
    rebound = scipy.integrate.trapezoid(np.where(v < 0, power, 0.0), t)
    assert rebound / (energy - rebound) == pytest.approx(r, rel=1e-4)


def test_asymmetric_damper_in_the_car_follows_its_law():
    """Rebound 3x compression at the same mean rate: Newton on the body with the damper's law
    by hand, and a response that differs from the linear car's."""
    p = ZAFIRA_2001
    t, z_r = bump_crossing()
    nl = Nonlinear(damper_rebound_ratio=3.0)
    sim = simulate(p, t, z_r, outputs=("heave_acceleration",), nonlinear=nl)
    S = suspension_selector(p)
    d, v = S @ sim.x[:7], S @ sim.x[7:]
    f_s = p.corner_array("k")[:, None] * d + damper_force_n(p.corner_array("c")[:, None], v, 3.0)
    np.testing.assert_allclose(p.m_s * sim["heave_acceleration"], f_s.sum(axis=0),
                               atol=1e-6 * np.abs(f_s).max())
    lin = simulate(p, t, z_r)
    assert np.max(np.abs(sim.x[0] - lin.x[0])) > 0.05 * np.max(np.abs(lin.x[0]))


def test_nonlinear_options_refuse_unphysical_values_naming_the_field():
    with pytest.raises(ParameterError, match="damper_rebound_ratio"):
        Nonlinear(damper_rebound_ratio=0.0)
    with pytest.raises(ParameterError, match="bump_stop_stiffness_n_per_m"):
        Nonlinear(bump_stop_stiffness_n_per_m=-1.0)
