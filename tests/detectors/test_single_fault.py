"""Single-fault estimates (detectors.baseline.single_fault): the generalised likelihood ratio's
estimate of one parameter's change by a second method (the normal equations of the GLR), a
unit-variance z on a healthy corner (Monte Carlo), faults told apart by their signs, the
baseline's levels of them, and a decision that opens when the conditioned closed form says."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from detectors.baseline import (
    BASELINE_MOVING_S,
    Baseline,
    ParameterBaseline,
    _corner_levels,
    single_fault,
    single_fault_direction,
)
from detectors.decision import (
    ONE_WINDOW_MIN_SEGMENTS,
    DetectorState,
    relearn_corner,
    single_fault_estimate,
    step,
    thresholds,
)
from detectors.identification import (
    MONITORED,
    THETA_NAMES,
    CornerIdentification,
    Estimate,
    Peak,
    conditioned,
    ratio_index,
)
from detectors.vocabulary import DAMPER, PARAMETER_NAMES, PEAK_QUANTITIES, PEAKS, TYRE, peak_column
from detectors.windows import WINDOW_S
from model.parameters import load_profile

#: log ratios: k_t, c, k, u (MONITORED's order)
TYRE_K, DAMPER_K = MONITORED.index(TYRE.name), MONITORED.index(DAMPER.name)
GAIN = "dtps_gain_to_tyre"  #: u, the DTPS gain relative to the tyre


def _covariance(rng: np.random.Generator) -> np.ndarray:
    """A monitored covariance with k_t and c correlated by about 0.8, as in the second
    simulator's windows of partial coherency."""
    sd = np.array([0.08, 0.10, 0.06, 0.05])
    corr = np.eye(4)
    corr[TYRE_K, DAMPER_K] = corr[DAMPER_K, TYRE_K] = 0.8
    corr[0, 2] = corr[2, 0] = 0.2
    corr[1, 2] = corr[2, 1] = 0.25
    corr[0, 3] = corr[3, 0] = rng.uniform(-0.3, 0.3)
    return corr * np.outer(sd, sd)


def _levels(mu: np.ndarray, tau: np.ndarray) -> dict[str, ParameterBaseline]:
    return {n: ParameterBaseline(float(mu[k]), 0.01, float(tau[k]), 20)
            for k, n in enumerate(PARAMETER_NAMES)}


@pytest.mark.parametrize("name", PARAMETER_NAMES)
def test_single_fault_is_the_likelihood_ratios_estimate_of_one_change(name):
    """Second method: for d = x - mu ~ N(delta e_f, Sigma + T_o) (T_o the others' tau^2 on the
    diagonal), the GLR's estimate of delta is e_f^T W d / e_f^T W e_f, W = (Sigma + T_o)^-1,
    with variance 1 / e_f^T W e_f. Agreement to 1e-10 (two 3x3 solves; condition number < 50)."""
    rng = np.random.default_rng(1)
    C = _covariance(rng)
    mu, tau = np.array([0.02, -0.05, 0.1]), np.array([0.01, 0.03, 0.02])
    v = np.append(mu + rng.normal(scale=0.1, size=3), 0.0)
    q, sd = single_fault(v, C, _levels(mu, tau), name)
    f = MONITORED.index(name)
    sigma = C[:3, :3] + np.diag([0.0 if k == f else tau[k] ** 2 for k in range(3)])
    W, e = np.linalg.inv(sigma), np.eye(3)[f]
    assert q - mu[f] == pytest.approx(e @ W @ (v[:3] - mu) / (e @ W @ e), abs=1e-10)
    assert sd == pytest.approx(1.0 / np.sqrt(e @ W @ e), rel=1e-10)


@pytest.mark.parametrize("name", PARAMETER_NAMES)
def test_the_single_fault_estimate_is_a_linear_combination_of_the_window(name):
    """q_f = d^T v + (a term in the levels): q moves by d^T dv for any dv (linear: to 1e-12), and
    its variance splits into the window's share and the levels' pseudo-measurements',
    var q = d^T C d + sum_o d_o^2 tau_o^2 (an identity of the Kalman update)."""
    rng = np.random.default_rng(4)
    C = _covariance(rng)
    levels = _levels(rng.normal(0, 0.05, 3), np.array([0.02, 0.03, 0.01]))
    d = single_fault_direction(C, levels, name)
    v, dv = rng.normal(0, 0.1, 4), rng.normal(0, 0.1, 4)
    (q0, sigma), (q1, _) = single_fault(v, C, levels, name), single_fault(v + dv, C, levels, name)
    assert q1 - q0 == pytest.approx(d @ dv, abs=1e-12)
    tau2 = np.array([levels[n].tau ** 2 for n in PARAMETER_NAMES if n != name])
    others = [MONITORED.index(n) for n in PARAMETER_NAMES if n != name]
    assert sigma**2 == pytest.approx(d @ C @ d + np.sum(d[others] ** 2 * tau2), rel=1e-12)
    assert d[MONITORED.index(GAIN)] == 0.0 and d[MONITORED.index(name)] == 1.0


def test_a_window_whose_segments_disagree_is_weighed_by_their_scatter():
    """The tests' std of a window is sqrt(sigma^2 + m^2 + tau^2) with m^2 the excess of its
    segments' (sandwich) variance along the single-fault direction d over the stated one, where
    their ratio passes the misfit limit (2.21 at six segments): unchanged for a window whose
    segments scatter as stated, less, or twice as much; widened by exactly d^T E d for an excess
    E (to 1e-12), the estimate itself unchanged; and a window 7 of its single-fault stds low
    whose segments scatter four times as much as stated (as the second simulator's transients
    do: about -3.5 widened, h_1 = 5.21) raises nothing, where the same window without that
    excess raises the tyre at once."""
    s, rho = 0.04, 0.8
    levels = {name: ParameterBaseline(0.0, 0.002, 0.01, 20) for name in PARAMETER_NAMES}
    state = _ready_state(levels, levels)
    result = dataclasses.replace(_correlated_result(0.0, -0.05, s, rho), segments=6)
    C = result.monitored()[1]
    d = single_fault_direction(C, levels, TYRE.name)
    x, stated = single_fault_estimate(result, TYRE.name, state.baseline, "front_left")
    excess = d @ C @ d  # the window's share of the stated variance
    for segment_covariance, expected in ((C, stated**2), (0.5 * C, stated**2),
                                         (2.0 * C, stated**2), (3.0 * C, stated**2 + 2 * excess),
                                         (C + np.outer(d, d), stated**2 + (d @ d) ** 2)):
        widened = dataclasses.replace(result, segment_covariance=tuple(map(tuple,
                                                                           segment_covariance)))
        x_widened, s_widened = single_fault_estimate(widened, TYRE.name, state.baseline,
                                                     "front_left")
        assert x_widened == x and s_widened == pytest.approx(np.sqrt(expected), rel=1e-12)
    params = load_profile()
    for scatter, raised in ((1.0, [TYRE.kind]), (4.0, [])):
        deep = _correlated_result(0.0, -7.0 * stated, s, rho)  # the damper at its level: q = x
        deep = dataclasses.replace(deep, segments=6, segment_covariance=tuple(map(
            tuple, scatter * deep.monitored()[1])))
        out = step(state, {"front_left": deep}, moving_s=WINDOW_S, params=params)
        assert [f.kind for f in out.opened] == raised


def test_a_window_of_fewer_than_four_segments_does_not_act_alone():
    """The one-window test acts on a window of at least ONE_WINDOW_MIN_SEGMENTS = 4 segments
    (below, its misfit test has one or two degrees of freedom): a window at -7 of its stds
    raises the tyre at once with four segments and, with three, nothing; the same window still
    enters the runs (clipped to -4 as any other: two such windows pass h_2, 4 sqrt(2) = 5.66)."""
    s, rho = 0.04, 0.0
    levels = {name: ParameterBaseline(0.0, 1e-4, 0.0, 20) for name in PARAMETER_NAMES}
    state, params = _ready_state(levels, levels), load_profile()
    deep = lambda n, k: dataclasses.replace(  # noqa: E731
        _correlated_result(WINDOW_S * n, -7.0 * s, s, rho), segments=k,
        segment_covariance=tuple(map(tuple, _correlated_result(0.0, 0.0, s, rho).monitored()[1])))
    out = step(state, {"front_left": deep(0, ONE_WINDOW_MIN_SEGMENTS)}, WINDOW_S, params)
    assert [f.kind for f in out.opened] == [TYRE.kind]
    opened = []
    for n in range(2):
        out = step(state, {"front_left": deep(n, ONE_WINDOW_MIN_SEGMENTS - 1)}, WINDOW_S, params)
        state = out.state
        opened.append([f.kind for f in out.opened])
    assert opened == [[], [TYRE.kind]]


def test_a_window_that_alone_nearly_passes_the_one_window_test_is_clipped_in_the_runs():
    """A window at -3.0 of its stds, then one at -5.1 (short of h_1 = 5.21): unclipped, the pair
    would stand (3.0 + 5.1) / sqrt(2) = 5.7 out, past h_2 = 5.31; with the last window clipped to
    -4 like every other in the runs it stands 4.9 out, and nothing is raised."""
    s, rho = 0.04, 0.0
    levels = {name: ParameterBaseline(0.0, 1e-4, 0.0, 20) for name in PARAMETER_NAMES}
    state, params = _ready_state(levels, levels), load_profile()
    limits = thresholds(1)
    assert 5.1 < limits.one_window and (3.0 + 4.0) / np.sqrt(2) < limits.scan < 8.1 / np.sqrt(2)
    for n, z in enumerate((-3.0, -5.1)):
        out = step(state, {"front_left": _correlated_result(WINDOW_S * n, z * s, s, rho)},
                   moving_s=WINDOW_S, params=params)
        state = out.state
        assert out.opened == ()


def test_a_healthy_corners_single_fault_z_is_standard_normal_and_sharper():
    """Monte Carlo, 20 000 windows drawn from N(mu, C): z = (q - mu_f) / sd has mean 0 and
    std 1 (to 4 standard errors: 0.028 and 0.020), and k_t's sd is the marginal's times
    sqrt(1 - rho^2) for the k_t-c-k correlations (the Schur complement, 0.59 here)."""
    rng = np.random.default_rng(2)
    C = _covariance(rng)
    mu = np.array([0.0, 0.0, 0.0])
    draws = rng.multivariate_normal(np.append(mu, 0.0), C, size=20_000)
    levels = _levels(mu, np.zeros(3))
    q = np.array([single_fault(v, C, levels, TYRE.name) for v in draws])
    z = (q[:, 0] - mu[0]) / q[:, 1]
    assert abs(z.mean()) < 4 / np.sqrt(z.size)
    assert abs(z.std() - 1.0) < 4 / np.sqrt(2 * z.size)
    schur = np.sqrt(1.0 / np.linalg.inv(C[:3, :3])[0, 0]) / np.sqrt(C[0, 0])
    assert q[0, 1] / np.sqrt(C[0, 0]) == pytest.approx(schur, rel=1e-12)
    assert schur < 0.62


def test_a_worn_damper_does_not_read_as_a_soft_tyre_nor_a_soft_tyre_as_a_worn_damper():
    """With k_t and c positively correlated the damper's change moves the tyre's single-fault
    estimate up by -beta delta_c (beta = C_tc / C_cc given k), away from the one-sided test's
    alarm, and the other way round; each fault's own estimate is its size, exactly."""
    C = _covariance(np.random.default_rng(3))
    levels = _levels(np.zeros(3), np.zeros(3))
    worn_damper = np.array([0.0, np.log(0.7), 0.0, 0.0])
    soft_tyre = np.array([np.log(0.85), 0.0, 0.0, 0.0])  # u: no fault moves it
    assert single_fault(worn_damper, C, levels, TYRE.name)[0] > 0.1
    assert single_fault(worn_damper, C, levels, DAMPER.name)[0] == pytest.approx(np.log(0.7))
    assert single_fault(soft_tyre, C, levels, DAMPER.name)[0] > 0.05
    assert single_fault(soft_tyre, C, levels, TYRE.name)[0] == pytest.approx(np.log(0.85))


def test_the_baselines_single_fault_levels_centre_on_the_truth_with_the_sharper_std():
    """Forty windows about levels (0.05, -0.1, 0.2) with a common covariance: the single-fault
    levels centre on the truth within 4 of their stds, and their std is the window's
    conditioned one over sqrt(40), below the marginal level's."""
    rng = np.random.default_rng(4)
    C = _covariance(rng)
    truth = np.array([0.05, -0.1, 0.2, 0.0])
    samples = tuple((tuple(v), tuple(map(tuple, C)))
                    for v in rng.multivariate_normal(truth, C, size=40))
    _, levels, single = _corner_levels(samples)
    for k, name in enumerate(PARAMETER_NAMES):
        assert abs(single[name].log_ratio - truth[k]) < 4 * single[name].std
    assert single[TYRE.name].std < 0.7 * levels[TYRE.name].std


def _correlated_result(start_s: float, log_tyre: float, s: float, rho: float,
                       log_damper: float = 0.0) -> CornerIdentification:
    """A usable front-left window, k_t and c of std s correlated by rho."""
    theta = np.zeros(len(THETA_NAMES))
    theta[ratio_index(TYRE.name)] = log_tyre
    theta[ratio_index(DAMPER.name)] = log_damper
    cov = np.diag(np.full(len(THETA_NAMES), s**2))
    kt, c = ratio_index(TYRE.name), ratio_index(DAMPER.name)
    cov[kt, c] = cov[c, kt] = rho * s**2
    est = Estimate.normal(1.0, 0.1)
    return CornerIdentification(
        position="front_left", start_s=start_s, end_s=start_s + WINDOW_S, usable=True,
        reason="ok", theta=tuple(theta), covariance=tuple(map(tuple, cov)),
        body=Peak(est, est, est), wheel_hop=Peak(est, est, est))


def _ready_state(levels: dict[str, ParameterBaseline], single: dict[str, ParameterBaseline],
                 gain: ParameterBaseline | None = None) -> DetectorState:
    """A front-left corner's ready state: these marginal and single-fault levels, peaks at 1."""
    peaks = {peak_column(p, q): 1.0 for p in PEAKS for q in PEAK_QUANTITIES}
    return DetectorState(baseline=Baseline(
        status="ready", ready_s=0.0, levels={"front_left": levels},
        single_fault_levels={"front_left": single},
        gain_levels={} if gain is None else {"front_left": gain}, peaks={"front_left": peaks}))


def test_a_step_opens_when_the_conditioned_closed_form_passes():
    """k_t's marginal std s, correlated with c by 0.8, c at its level: the tyre's single-fault
    std is s sqrt(1 - 0.64) = 0.6 s, so a step of 2.1 s stands 3.5 of them out a window and the
    scan's zeta_L = 3.5 sqrt(L) / sqrt(1 + L sigma_b^2 / (0.6 s)^2) passes h_L on the step's
    third window (on the marginal statistic, 2.1 a window, it would need eight)."""
    s, rho, sigma_b, d = 0.04, 0.8, 0.006, 2.1
    s_single = s * np.sqrt(1 - rho**2)
    limits = thresholds(1)
    zeta = lambda n, sd: d * s / sd * np.sqrt(n) / np.sqrt(1 + n * sigma_b**2 / sd**2)  # noqa: E731
    assert zeta(2, s_single) < limits.scan < zeta(3, s_single)
    assert zeta(6, s) < limits.scan
    levels = {name: ParameterBaseline(0.0, sigma_b, 0.0, 20) for name in PARAMETER_NAMES}
    state = _ready_state(levels, levels)
    opened, params = [], load_profile()
    for n in range(10):
        result = _correlated_result(WINDOW_S * n, -d * s if n >= 4 else 0.0, s, rho)
        out = step(state, {"front_left": result}, moving_s=WINDOW_S, params=params)
        state = out.state
        opened += [(n, f.kind) for f in out.opened]
    assert opened == [(6, TYRE.kind)]


def test_the_baseline_round_trips_with_its_single_fault_levels():
    rng = np.random.default_rng(5)
    C = _covariance(rng)
    samples = tuple((tuple(v), tuple(map(tuple, C)))
                    for v in rng.multivariate_normal(np.zeros(4), C, size=25))
    gain, levels, single = _corner_levels(samples)
    baseline = Baseline(status="ready", levels={"front_left": levels},
                        single_fault_levels={"front_left": single},
                        gain_levels={"front_left": gain}, samples={"front_left": samples})
    assert Baseline.from_dict(baseline.to_dict()) == baseline


def test_the_one_window_test_takes_the_single_fault_estimate_and_sizes_from_it():
    """One window, k_t and c correlated by 0.8 (single-fault std 0.6 s): a window at -4.5
    single-fault stds raises nothing (h_1 = 5.21), one at -5.5 of them (-3.3 marginal ones)
    raises the tyre at once, sized from that estimate against the single-fault level (to 1e-12)
    and evidenced as that deviation from the marginal level (here 0.1 off the single-fault one)."""
    s, rho, sigma_b = 0.04, 0.8, 0.002
    s_single = s * np.sqrt(1 - rho**2)
    marginal = {name: ParameterBaseline(0.1, sigma_b, 0.0, 20) for name in PARAMETER_NAMES}
    single = {name: ParameterBaseline(0.0, sigma_b, 0.0, 20) for name in PARAMETER_NAMES}
    state = _ready_state(marginal, single)
    params = load_profile()
    for deviation, expected in ((-4.5 * s_single, []), (-5.5 * s_single, [TYRE.kind])):
        # the damper at its (marginal) level, so that q = x
        result = _correlated_result(0.0, deviation, s, rho, log_damper=0.1)
        out = step(state, {"front_left": result}, moving_s=WINDOW_S, params=params)
        assert [f.kind for f in out.opened] == expected
    fault = out.opened[0]
    assert fault.estimate["ratio_to_baseline"] == pytest.approx(np.exp(-5.5 * s_single),
                                                                rel=1e-12)
    assert fault.evidence["current_tyre_stiffness_ratio"] == pytest.approx(
        np.exp(0.1 - 5.5 * s_single), rel=1e-12)


def test_a_relearned_tyre_is_levelled_against_the_worn_damper_it_is_decided_against():
    """A corner whose damper is worn (log 0.75, not relearned: its level stays the healthy 0)
    gets a new tyre (relearned, +0.05): the tyre's single-fault level is learned conditioned on
    the damper's kept level, as the decisions condition every later window, so a later window
    like the relearned ones stands at z = 0 (to 1e-9), not at the worn damper's pull
    (+beta log(0.75) / s_q, about +9 here)."""
    s, rho = 0.04, 0.8
    levels = {name: ParameterBaseline(0.0, 0.005, 0.0, 20) for name in PARAMETER_NAMES}
    state = _ready_state(levels, levels, gain=ParameterBaseline(0.0, 0.01, 0.0, 20))
    state = relearn_corner(state, "front_left", (TYRE.name,), from_s=0.0)
    params = load_profile()
    window = lambda n: _correlated_result(WINDOW_S * n, 0.05, s, rho, np.log(0.75))  # noqa: E731
    for n in range(int(BASELINE_MOVING_S / WINDOW_S)):
        state = step(state, {"front_left": window(n)}, moving_s=WINDOW_S, params=params).state
    baseline = state.baseline
    assert not baseline.relearning
    assert baseline.levels["front_left"][DAMPER.name] == levels[DAMPER.name]
    level = baseline.single_fault_levels["front_left"][TYRE.name]
    prior = baseline.gain_prior("front_left")  # what identify_corner conditions a window on
    assert prior is not None
    v, C = conditioned(*window(99).monitored(), np.eye(len(MONITORED))[MONITORED.index(GAIN)],
                       prior.mean, prior.std**2)
    q, sd = single_fault(v, C, baseline.levels["front_left"], TYRE.name)
    assert abs(q - level.log_ratio) / np.hypot(sd, level.tau) < 1e-9


def test_a_baseline_stored_before_single_fault_levels_gets_them_from_its_samples():
    """A ready baseline stored by detector version 7 has no single-fault levels: loading it
    computes them from its samples, as the baseline would have when it became ready (a
    vehicle's worker steps it on the next window), a corner without samples (relearning
    from scratch) takes its marginal levels, and a parameter whose level the samples did not
    make keeps its marginal level."""
    rng = np.random.default_rng(6)
    C = _covariance(rng)
    samples = tuple((tuple(v), tuple(map(tuple, C)))
                    for v in rng.multivariate_normal(np.zeros(4), C, size=25))
    gain, levels, single = _corner_levels(samples)
    baseline = Baseline(status="ready", levels={"front_left": levels, "rear_left": levels},
                        gain_levels={"front_left": gain, "rear_left": gain},
                        samples={"front_left": samples, "rear_left": ()})
    stored = baseline.to_dict()
    del stored["single_fault_levels"]
    loaded = Baseline.from_dict(stored)
    assert loaded.single_fault_levels == {"front_left": single, "rear_left": levels}
    # a corner that relearned its tyre: its samples are the new tyre's, its damper's level
    # predates them, so the damper keeps its marginal level and the tyre is learned against it
    old_damper = ParameterBaseline(-0.3, 0.01, 0.0, 20)
    stored["levels"]["front_left"]["damper"] = dict(vars(old_damper))
    loaded = Baseline.from_dict(stored).single_fault_levels["front_left"]
    assert loaded[DAMPER.name] == old_damper
    kept = {**levels, DAMPER.name: old_damper}
    assert loaded[TYRE.name] == _corner_levels(samples, kept=kept)[2][TYRE.name]
