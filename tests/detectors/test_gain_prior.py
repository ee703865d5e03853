"""The DTPS gain prior: u = log g_p - log(k_t ratio) is a constant of the corner that no fault
moves (closed form, and measured on simulated drives), conditioning on it is the Gaussian
posterior (a second method: the normal equations), and it sharpens the tyre stiffness."""

from __future__ import annotations

import numpy as np
import pytest

from detectors.baseline import Baseline, update_baseline
from detectors.identification import GAIN_TO_TYRE, GainPrior, conditioned, identify_corner
from detectors.windows import analysis_windows
from model.parameters import ZAFIRA_2001, Faults, tyre_stiffness_ratio
from model.sensors import Phase, RoadSegment, simulate_drive


def test_u_is_invariant_to_pressure_by_the_closed_forms():
    """k_t = k_t0 (alpha + (1 - alpha) p / p0), g_p = g_p0 (p + p_atm) / (p0 + p_atm): over
    drops of 0-50 %, u moves by under 1.5 % of the tyre stiffness's log change."""
    drop = np.linspace(1.0, 50.0, 50)
    log_kt = np.log(tyre_stiffness_ratio(drop, ZAFIRA_2001.tyre_carcass_share))
    p0 = ZAFIRA_2001.tyre_pressure_bar
    gain_at = ZAFIRA_2001.dtps_gain_kpa_per_m
    log_gp = np.log([gain_at(p0 * (1 - d / 100)) / gain_at() for d in drop])
    assert np.all(np.abs(log_gp - log_kt) < 0.015 * np.abs(log_kt))


def test_conditioning_is_the_gaussian_posterior():
    """Second method: argmin (x - m)^T C^-1 (x - m) + (a^T x - y)^2 / v by the normal
    equations, and the posterior covariance (C^-1 + a a^T / v)^-1."""
    rng = np.random.default_rng(0)
    n = GAIN_TO_TYRE.size
    L = rng.normal(size=(n, n))
    C = L @ L.T + n * np.eye(n)
    m = rng.normal(size=n)
    y, v = 0.3, 0.05
    x, P = conditioned(m, C, GAIN_TO_TYRE, y, v)
    info = np.linalg.inv(C) + np.outer(GAIN_TO_TYRE, GAIN_TO_TYRE) / v
    x_ref = np.linalg.solve(info, np.linalg.inv(C) @ m + GAIN_TO_TYRE * y / v)
    np.testing.assert_allclose(x, x_ref, rtol=1e-10)
    np.testing.assert_allclose(P, np.linalg.inv(info), rtol=1e-9, atol=1e-12)


def _windows(faults: Faults, seed: int, duration_s: float):
    s = simulate_drive(ZAFIRA_2001, duration_s, 60.0, rate_hz=200.0, seed=seed,
                       roads=[RoadSegment(0.0, "C", 2.0, 40 + seed)], phases=[Phase(0.0, faults)])
    return analysis_windows(s)


def _fits(windows, gain_prior=None):
    return [identify_corner(w, ZAFIRA_2001, "front_left", gain_prior=gain_prior) for w in windows]


@pytest.fixture(scope="module")
def healthy():
    return _fits(_windows(Faults(), 1, 600.0))  # a whole baseline


@pytest.fixture(scope="module")
def low_tyre_windows():
    return _windows(Faults(tyre_pressure_drop_pct={"front_left": 35.0}), 2, 300.0)


@pytest.fixture(scope="module")
def low_tyre(low_tyre_windows):
    return _fits(low_tyre_windows)


def _u(fits):
    v = np.array([f.monitored()[0] for f in fits])
    return v[:, 3], v[:, 0]


@pytest.mark.slow
def test_no_fault_moves_u_and_the_prior_sharpens_k_t(healthy, low_tyre, low_tyre_windows):
    """Measured: u of a 35 % low tyre equals the healthy one's within 3 standard errors while
    k_t falls by 0.28 in log; conditioned on the healthy baseline's u, the k_t stds shrink and
    the low tyre's k_t estimate stays where the data put it (within its std)."""
    u_h, kt_h = _u(healthy)
    u_l, kt_l = _u(low_tyre)
    se = np.hypot(u_h.std(ddof=1) / np.sqrt(u_h.size), u_l.std(ddof=1) / np.sqrt(u_l.size))
    assert abs(u_l.mean() - u_h.mean()) < 3 * se
    assert kt_l.mean() - kt_h.mean() == pytest.approx(np.log(tyre_stiffness_ratio(35.0)), abs=0.05)
    baseline = Baseline()
    for f in healthy:
        baseline = update_baseline(baseline, {"front_left": f}, 30.0)
    assert baseline.ready
    prior = baseline.gain_prior("front_left")
    assert isinstance(prior, GainPrior) and prior.mean == pytest.approx(u_h.mean(), abs=3 * se)
    for f, c in zip(low_tyre, _fits(low_tyre_windows, prior)):
        assert np.array_equal(c.warm_theta, f.theta)  # the next fit starts where it would without
        assert c.tyre_stiffness_ratio.std < f.tyre_stiffness_ratio.std
        assert abs(c.theta[0] - f.theta[0]) < 1.5 * np.sqrt(f.covariance[0][0])


@pytest.mark.slow
def test_the_baseline_round_trips_with_its_gain_levels(healthy):
    baseline = Baseline()
    for f in healthy:
        baseline = update_baseline(baseline, {"front_left": f}, 30.0)
    back = Baseline.from_dict(baseline.to_dict())
    assert back.gain_prior("front_left") == baseline.gain_prior("front_left")
    assert back.levels == baseline.levels
