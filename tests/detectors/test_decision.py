"""CUSUM threshold against a Monte Carlo run length (Siegmund's approximation checked by a
second method), the budget's arithmetic, robust baseline levels, no decisions while learning."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from detectors.baseline import robust_level
from detectors.decision import (
    CHAINS_PER_CORNER,
    K_REF,
    SHEWHART_SHARE,
    SHEWHART_TAIL_MARGIN,
    DetectorState,
    cusum_threshold,
    shewhart_tail_probability,
    siegmund_arl,
    step,
    thresholds,
)
from detectors.identification import CornerIdentification
from detectors.windows import WINDOW_S


def _run_lengths(h: float, k: float, n_runs: int, rng) -> np.ndarray:
    """Run length of S_n = max(0, S_{n-1} + x_n - k), x ~ N(0, 1), to S > h; vectorised over
    runs."""
    s = np.zeros(n_runs)
    length = np.zeros(n_runs, int)
    alive = np.ones(n_runs, bool)
    n = 0
    while alive.any():
        n += 1
        s[alive] = np.maximum(0.0, s[alive] + rng.standard_normal(alive.sum()) - k)
        done = alive & (s > h)
        length[done] = n
        alive &= ~done
    return length


@pytest.mark.parametrize("h", [3.0, 5.0])
def test_siegmund_arl_matches_monte_carlo(h):
    arl = _run_lengths(h, K_REF, 4000, np.random.default_rng(1)).mean()
    assert siegmund_arl(h) == pytest.approx(arl, rel=0.08)


@pytest.mark.parametrize("corners", [1, 4])
def test_threshold_spends_one_false_alarm_per_1000_vehicle_hours(corners):
    """Per vehicle: its chains (3 per monitored corner) share the budget, whatever the layout."""
    windows_per_hour = 3600 / WINDOW_S
    chains = CHAINS_PER_CORNER * corners
    h, h_shewhart = thresholds(corners)
    arl0 = siegmund_arl(h)
    assert arl0 == pytest.approx(chains * 1000 / (1 - SHEWHART_SHARE) * windows_per_hour, rel=1e-6)
    # the two rules' shares add up to the budget (union bound), per vehicle-hour
    tail = scipy.stats.norm.cdf(-h_shewhart) * SHEWHART_TAIL_MARGIN
    per_hour = chains * windows_per_hour * (1 / arl0 + tail)
    assert per_hour == pytest.approx(1e-3, rel=1e-6)
    # a larger budget or fewer chains means a lower threshold
    assert cusum_threshold(10.0, chains=chains) < h
    assert thresholds(1)[0] < thresholds(4)[0] and thresholds(1)[1] < thresholds(4)[1]


def test_shewhart_threshold_matches_its_tail_by_monte_carlo():
    """P(z < -h_S) for z ~ N(0, 1) by importance sampling (z ~ N(-h_S, 1), weights
    exp(h_S^2 / 2 + h_S z)) against p / margin: a second method for Phi^-1."""
    rng = np.random.default_rng(3)
    h_shewhart = thresholds(4)[1]
    z = rng.standard_normal(200_000) - h_shewhart
    weights = np.exp(h_shewhart**2 / 2 + h_shewhart * z)
    p_hat = np.mean(weights * (z < -h_shewhart))
    assert p_hat == pytest.approx(shewhart_tail_probability() / SHEWHART_TAIL_MARGIN, rel=0.02)
    # plain Monte Carlo at the Gaussian threshold of a 1000 x larger budget (p ~ 3.5e-4)
    x = rng.standard_normal(2_000_000)
    p_big = shewhart_tail_probability(false_alarms_per_1000_h=1000.0)
    h_big = -scipy.stats.norm.ppf(p_big)
    assert np.mean(x < -h_big) == pytest.approx(p_big, rel=4 / np.sqrt(p_big * x.size))


def test_robust_level_ignores_an_outlier_and_finds_extra_scatter():
    rng = np.random.default_rng(0)
    sigma = np.full(40, 0.02)
    x = 0.01 + rng.normal(0, 0.05, 40)  # true scatter 0.05 > stated 0.02
    x[3] = 2.0
    level = robust_level(x, sigma)
    assert level.n_windows == 39
    assert level.log_ratio == pytest.approx(0.01, abs=3 * 0.05 / np.sqrt(39))
    assert level.tau == pytest.approx(np.sqrt(0.05**2 - 0.02**2), rel=0.3)


def test_no_decision_while_learning():
    """Even a hopeless window does not raise a fault before the baseline is ready."""
    bad = CornerIdentification(position="front_left", start_s=0.0, end_s=60.0, usable=False,
                               reason="too_slow")
    out = step(DetectorState(), {"front_left": bad}, moving_s=60.0, params=None)
    assert out.opened == () and out.state.baseline.status == "learning"
    assert out.state.baseline.progress_s == 0.0  # no usable corner: no progress
    assert out.state.analyzed_through_s == 60.0
