"""CUSUM threshold against a Monte Carlo run length (Siegmund's approximation checked by a
second method), the scan's normalisation and Bonferroni bound by Monte Carlo, the budget's
arithmetic, the scan's detection delay and run against closed forms, robust baseline levels, no
decisions while learning."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.stats

from detectors.baseline import BASELINE_MIN_WINDOWS, Baseline, ParameterBaseline, robust_level
from detectors.decision import (
    CHAINS_PER_CORNER,
    CUSUM_SHARE,
    K_REF,
    ONE_WINDOW_SHARE,
    ONE_WINDOW_TAIL_MARGIN,
    SCAN_LENGTHS,
    SCAN_SHARE,
    SCAN_TESTS,
    DetectorState,
    cusum_threshold,
    exceedance_probability,
    relearn_corner,
    scan_threshold,
    siegmund_arl,
    step,
    thresholds,
)
from detectors.identification import (
    MONITORED,
    THETA_NAMES,
    CornerIdentification,
    Estimate,
    Peak,
    SegmentTail,
    ratio_index,
)
from detectors.vocabulary import PARAMETER_NAMES, PEAK_QUANTITIES, PEAKS, TYRE, peak_column
from detectors.windows import WINDOW_S
from model.parameters import load_profile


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
def test_thresholds_spend_one_false_alarm_per_1000_vehicle_hours(corners):
    """Per vehicle: its chains (3 per monitored corner) share the budget, whatever the layout,
    and the CUSUM, the one-window test and the scan's longer runs add up to it (union bound)."""
    windows_per_hour = 3600 / WINDOW_S
    chains = CHAINS_PER_CORNER * corners
    limits = thresholds(corners)
    arl0 = siegmund_arl(limits.cusum)
    assert arl0 == pytest.approx(chains * 1000 / CUSUM_SHARE * windows_per_hour, rel=1e-6)
    one_window = scipy.stats.norm.cdf(-limits.one_window) * ONE_WINDOW_TAIL_MARGIN
    longer = scipy.stats.norm.cdf(-limits.scan) * SCAN_TESTS  # the runs and onset tests
    per_hour = chains * windows_per_hour * (1 / arl0 + one_window + longer)
    assert per_hour == pytest.approx(1e-3, rel=1e-6)
    assert CUSUM_SHARE + ONE_WINDOW_SHARE + SCAN_SHARE == pytest.approx(1.0)
    # a larger budget or fewer chains means lower thresholds
    assert cusum_threshold(10.0, chains=chains) < limits.cusum
    assert scan_threshold(false_alarms_per_1000_h=10.0, chains=chains) < limits.scan
    assert all(a < b for a, b in zip(vars(thresholds(1)).values(), vars(thresholds(4)).values()))


def test_one_window_threshold_matches_its_tail_by_monte_carlo():
    """P(z < -h_1) for z ~ N(0, 1) by importance sampling (z ~ N(-h_1, 1), weights
    exp(h_1^2 / 2 + h_1 z)) against p / margin: a second method for Phi^-1."""
    rng = np.random.default_rng(3)
    h_1 = thresholds(4).one_window
    z = rng.standard_normal(200_000) - h_1
    weights = np.exp(h_1**2 / 2 + h_1 * z)
    p_hat = np.mean(weights * (z < -h_1))
    assert p_hat == pytest.approx(exceedance_probability() / ONE_WINDOW_TAIL_MARGIN, rel=0.02)
    # plain Monte Carlo at the Gaussian threshold of a 1000 x larger budget (p ~ 2.3e-4)
    x = rng.standard_normal(2_000_000)
    p_big = exceedance_probability(false_alarms_per_1000_h=1000.0)
    h_big = -scipy.stats.norm.ppf(p_big)
    assert np.mean(x < -h_big) == pytest.approx(p_big, rel=4 / np.sqrt(p_big * x.size))


def _zeta(y: np.ndarray, s: np.ndarray, sigma_b: float) -> np.ndarray:
    """zeta_L (detectors.decision's docstring) of every window n and length L: (n, L) array,
    NaN where L > n + 1; written from the formula, apart from the module's code."""
    w = 1 / s**2
    cw = np.concatenate([[0.0], np.cumsum(w)])
    cwy = np.concatenate([[0.0], np.cumsum(w * y)])
    n = np.arange(1, y.size + 1)[:, None]
    lengths = np.array(SCAN_LENGTHS)[None, :]
    first = np.clip(n - lengths, 0, None)
    a = cw[n] - cw[first]
    b = cwy[n] - cwy[first]
    zeta = (b / a) / np.sqrt(1 / a + sigma_b**2)
    return np.where(lengths <= n, zeta, np.nan)


def test_scan_statistic_is_standard_normal_with_the_baselines_own_error():
    """Healthy windows with a common baseline error e_b ~ N(0, sigma_b^2): zeta_L has unit
    variance at every length (the Sherman-Morrison normalisation), where dividing by the run's
    own std alone, sqrt(1 / A_L), would give sqrt(1 + L sigma_b^2 / s^2)."""
    rng = np.random.default_rng(11)
    runs, n, s, sigma_b = 4000, 128, 0.04, 0.01
    e_b = rng.normal(0.0, sigma_b, (runs, 1))
    y = rng.normal(0.0, s, (runs, n)) - e_b  # y = x - mu_b, mu_b = truth + e_b
    w = 1 / s**2
    for length in (1, 8, 128):
        a = length * w
        zeta = (y[:, -length:].sum(axis=1) * w / a) / np.sqrt(1 / a + sigma_b**2)
        # var of a sample variance of `runs` N(0, 1): 2 / (runs - 1); 4 of its stds
        assert zeta.var() == pytest.approx(1.0, abs=4 * np.sqrt(2 / (runs - 1)))


def test_scan_bonferroni_bound_holds_and_is_close_by_monte_carlo():
    """At a budget 1000 times the real one (h_L ~ 3.8, so that exceedances are countable), the
    per-window probability that any length L >= 2 passes h_L, on independent N(0, 1) windows,
    is at most the share's p (the bound the thresholds are built on) and not far below it
    (adjacent lengths' zeta are correlated by sqrt(2/3) to sqrt(3/4): Bonferroni is nearly
    tight)."""
    rng = np.random.default_rng(5)
    budget = {"false_alarms_per_1000_h": 1000.0, "chains": CHAINS_PER_CORNER}
    h_scan = scan_threshold(**budget)
    p = exceedance_probability(share=SCAN_SHARE, **budget)
    y = rng.standard_normal(600_000)
    zeta = _zeta(y, np.ones_like(y), 0.0)[SCAN_LENGTHS[-1]:, 1:]
    rate = np.mean((zeta < -h_scan).any(axis=1))
    # the exceedances cluster (neighbouring windows share data): a generous 5-sigma allowance
    # on the count, sqrt(count * cluster size ~ 10)
    count = p * zeta.shape[0]
    assert rate <= p * (1 + 5 * np.sqrt(10 / count))
    assert rate >= 0.5 * p


def _result(start_s: float, log_tyre: float, sigma: float) -> CornerIdentification:
    """A usable front-left window with only the ratios' entries of theta filled."""
    theta = np.zeros(len(THETA_NAMES))
    theta[ratio_index(TYRE.name)] = log_tyre
    cov = np.diag(np.full(len(THETA_NAMES), sigma**2))
    est = Estimate.normal(1.0, 0.1)
    return CornerIdentification(
        position="front_left", start_s=start_s, end_s=start_s + WINDOW_S, usable=True,
        reason="ok", theta=tuple(theta), covariance=tuple(map(tuple, cov)),
        body=Peak(est, est, est), wheel_hop=Peak(est, est, est))


def _ready_state(sigma_b: float) -> DetectorState:
    levels = {name: ParameterBaseline(0.0, sigma_b, 0.0, 20) for name in PARAMETER_NAMES}
    peaks = {peak_column(p, q): 1.0 for p in PEAKS for q in PEAK_QUANTITIES}
    baseline = Baseline(status="ready", ready_s=0.0, levels={"front_left": levels},
                        single_fault_levels={"front_left": levels}, peaks={"front_left": peaks})
    return DetectorState(baseline=baseline)


def test_scan_finds_a_step_when_its_closed_form_passes_and_sizes_it_from_its_run():
    """Windows exactly at the baseline, then a step of d = 3.5 window-stds: the scan's zeta_L
    after L windows is d sqrt(L) / sqrt(1 + L sigma_b^2 / s^2) (below h_L at L = 2, past it at
    L = 3), so the fault opens on the step's third window, its evidence starts at the step and
    its size is the step (the CUSUM alone, at most Z_CLIP - k a window, would need five)."""
    s, sigma_b, d = 0.04, 0.01, 3.5
    limits = thresholds(1)
    closed = [d * np.sqrt(n) / np.sqrt(1 + n * sigma_b**2 / s**2) for n in (2, 3)]
    assert closed[0] < limits.scan < closed[1]
    state, params = _ready_state(sigma_b), load_profile()
    opened = []
    for n in range(12):
        step_on = n >= 6
        out = step(state, {"front_left": _result(WINDOW_S * n, -d * s if step_on else 0.0, s)},
                   moving_s=WINDOW_S, params=params)
        state = out.state
        opened += [(n, f) for f in out.opened]
    assert [(n, f.kind) for n, f in opened] == [(8, TYRE.kind)]
    fault = opened[0][1]
    assert fault.evidence_from_s == 6 * WINDOW_S
    assert fault.estimate["ratio_to_baseline"] == pytest.approx(np.exp(-d * s), rel=1e-12)


def test_one_outlying_window_does_not_carry_a_run_with_an_ordinary_one():
    """A window at -5.0 window-stds (just short of the one-window threshold, 5.21) then one at
    -2.8: their mean stands 5.4 out, past the runs' 5.31, but each window's deviation enters
    the runs clipped to Z_CLIP = 4 stds, as in the CUSUM, so the pair stands (4 + 2.8) / sqrt(2)
    = 4.7 out and raises nothing; two windows at -4.5 (a real step) still do (6.2)."""
    s, params = 0.04, load_profile()
    for levels, expected in (([-5.0, -2.8], []), ([-4.5, -4.5], [1])):
        state, opened = _ready_state(0.005), []
        for n, d in enumerate(levels):
            out = step(state, {"front_left": _result(WINDOW_S * n, d * s, s)}, WINDOW_S, params)
            state = out.state
            opened += [n for _ in out.opened]
        assert opened == expected


def _tail(start_s: float, segments: int, log_tyre: float, sigma: float) -> SegmentTail:
    """A window's tail of ``segments`` segments reading ``log_tyre`` with std ``sigma`` (its
    segments scattering as stated: no misfit)."""
    vector = np.zeros(len(MONITORED))
    vector[MONITORED.index(TYRE.name)] = log_tyre
    cov = tuple(map(tuple, np.diag(np.full(len(MONITORED), sigma**2))))
    return SegmentTail(start_s=start_s, segments=segments, vector=tuple(vector), covariance=cov,
                       segment_covariance=cov)


def test_an_onset_inside_a_window_is_found_with_its_tail_at_the_next_window():
    """A step of d = 4.6 window-stds whose onset lies inside a window, which reads a fifth of it
    (-1 std, too little for any run; a case built for the rule) while its last five segments
    (from 4 s, 5/6 of a window's information: std s sqrt(6/5)) read the step, and the next
    window reads it too, short of h_1 = 5.21 on its own. The onset test joins them: with the
    window clipped to -4 stds, zeta = (4 + (5/6) 4.6) / (11/6) / sqrt(6/11) = 5.76 past h_L =
    5.31 (sigma_b 0), so the fault opens at the end of the next window, sized by the tail and
    that window, its evidence from the start of the window that holds the onset (where the
    CUSUM's run started: Page's change point, earlier than the tail's 4 s); without the tails
    nothing is raised there (the pair of windows stands (1 + 4) / sqrt(2) = 3.5 out), nor where
    a window is missing between the two (the tail is not joined to a window it does not end at)."""
    s, d, params = 0.04, 4.6, load_profile()
    limits = thresholds(1)
    zeta = (4 + 5 / 6 * d) / (11 / 6) / np.sqrt(6 / 11)
    assert d < limits.one_window and (1 + 4) / np.sqrt(2) < limits.scan < zeta
    # with the tails; without them; with them, the last window a window later (a gap between)
    for with_tails, gap, expected in ((True, 0, [(3, 2 * WINDOW_S)]), (False, 0, []),
                                      (True, 1, [])):
        state, opened = _ready_state(0.0), []
        for n, y in enumerate((0.0, 0.0, -s, -d * s)):
            start_s = WINDOW_S * (n + (gap if n == 3 else 0))
            tails = (_tail(start_s + 4.0, 5, -d * s if n == 2 else y, s * np.sqrt(6 / 5)),)
            result = dataclasses.replace(_result(start_s, y, s),
                                         tails=tails if with_tails else None)
            out = step(state, {"front_left": result}, WINDOW_S, params)
            state = out.state
            opened += [(n, f.evidence_from_s) for f in out.opened]
            if out.opened:
                fault = out.opened[0]
        assert opened == expected
    w, w_tail = 1 / s**2, 5 / 6 / s**2
    assert fault.estimate["ratio_to_baseline"] == pytest.approx(
        np.exp((w * -d * s + w_tail * -d * s) / (w + w_tail)), rel=1e-12)


def test_two_outlying_windows_do_not_resolve_a_fault_that_four_returned_ones_do():
    """A 35 % fault (6 window-stds) raised, then two windows back at the baseline amid windows at
    the fault's level: each adds at most RESOLVE_CLIP = 2 to the resolution's log-odds (4.6 <
    log 1000), so the fault stays open; four windows back at the baseline resolve it on the
    fourth (8 > 6.9), the returned tyre of a re-inflation."""
    s, params = 0.04, load_profile()
    levels = [0.0] * 2 + [-6 * s] * 3 + [0.0] * 2 + [-6 * s] * 3 + [0.0] * 4
    state = _ready_state(0.005)
    events = []
    for n, y in enumerate(levels):
        out = step(state, {"front_left": _result(WINDOW_S * n, y, s)}, WINDOW_S, params)
        state = out.state
        events += [(n, "opened") for _ in out.opened] + [(n, "resolved") for _ in out.resolved]
    assert events == [(2, "opened"), (13, "resolved")]


def test_scan_state_survives_the_stored_round_trip():
    """A chain's scan windows are part of the stored state: a stream analysed in two pieces
    through to_dict / from_dict decides as one pass does."""
    s, params = 0.04, load_profile()
    drift = [0.0] * 4 + [-3.0 * s] * 6  # zeta_4 = 6 / sqrt(1 + 4 / 16) = 5.4 > h_L
    one = two = _ready_state(0.01)
    opened_one, opened_two = [], []
    for n, y in enumerate(drift):
        window = {"front_left": _result(WINDOW_S * n, y, s)}
        a = step(one, window, WINDOW_S, params)
        one = a.state
        opened_one += [f.key for f in a.opened]
        b = step(DetectorState.from_dict(two.to_dict()), window, WINDOW_S, params)
        two = b.state
        opened_two += [f.key for f in b.opened]
    assert opened_one == opened_two and len(opened_one) == 1
    assert one.to_dict() == two.to_dict()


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
    """Even a hopeless window does not raise a fault before the baseline is ready; its seconds
    above 5 km/h still count towards the contract's 10 minutes of moving data."""
    bad = CornerIdentification(position="front_left", start_s=0.0, end_s=60.0, usable=False,
                               reason="too_slow")
    out = step(DetectorState(), {"front_left": bad}, moving_s=60.0, params=None)
    assert out.opened == () and out.state.baseline.status == "learning"
    assert out.state.baseline.progress_s == 60.0 and out.state.baseline.samples == {}
    assert out.state.analyzed_through_s == 60.0
    missing = dataclasses.replace(bad, reason="dropout")  # data missing: counted once completed
    assert step(DetectorState(), {"front_left": missing}, 60.0, None).state.baseline.progress_s == 0


def _refused(start_s: float) -> CornerIdentification:
    return CornerIdentification(position="front_left", start_s=start_s, end_s=start_s + WINDOW_S,
                                usable=False, reason="transient")


def _learning(baseline: Baseline, relearning: bool) -> bool:
    """Whether the baseline (relearning: its corner relearning) is still learning."""
    return bool(baseline.relearning) if relearning else not baseline.ready


@pytest.mark.parametrize("relearning", [False, True])
@pytest.mark.parametrize(("usable_every", "ready_after"), [
    (1, 20), (2, 20), (3, 3 * (BASELINE_MIN_WINDOWS - 1) + 1)])
def test_the_baseline_is_ready_after_10_moving_minutes_refused_windows_included(
        usable_every, ready_after, relearning):
    """Windows of 30 s all moving, one in ``usable_every`` usable (the others refused, as
    stop-and-go driving's are): the baseline (or a corner relearning its tyre after maintenance)
    is learned on the 20th window, 600 s of moving data, whatever share of them was usable,
    once it holds BASELINE_MIN_WINDOWS = 10 usable ones (one in two: 10 by the 20th; one in
    three: 7, so it learns on to the 10th usable window, the 28th), from the usable windows
    alone."""
    params = load_profile()
    state = (relearn_corner(_ready_state(0.01), "front_left", (TYRE.name,), from_s=0.0)
             if relearning else DetectorState())
    for n in range(60):
        window = (_result(WINDOW_S * n, 0.01, 0.04) if n % usable_every == 0
                  else _refused(WINDOW_S * n))
        state = step(state, {"front_left": window}, moving_s=WINDOW_S, params=params).state
        if not _learning(state.baseline, relearning):
            break
    baseline = state.baseline
    assert not _learning(baseline, relearning) and n + 1 == ready_after
    assert len(baseline.samples["front_left"]) == len(range(0, ready_after, usable_every))
    assert baseline.levels["front_left"][TYRE.name].log_ratio == pytest.approx(0.01, abs=1e-12)
    if not relearning:  # ready from the end of the window that made it so
        assert baseline.ready_s == baseline.progress_s == WINDOW_S * ready_after
