"""Prognosis: the weighted line through a corner's windows, checked against closed forms (an
exact line, a steady leak in kPa per day, a damper and a spring wearing at a steady rate), by
coverage over seeds (its 95 % intervals, with and without more scatter than the stds say; no
prediction without a trend), and end to end on a slow leak over five days of drives."""

from __future__ import annotations

import numpy as np
import pytest

from detectors.baseline import ParameterBaseline
from detectors.pipeline import analyse_stream
from detectors.prognosis import (
    MIN_WINDOWS,
    baseline_warnings,
    corner_prognoses,
    days_to_limit,
    fit_trend,
    prognosis,
)
from detectors.vocabulary import BY_NAME
from model.parameters import ZAFIRA_2001, Faults, load_profile, tyre_stiffness_ratio
from model.sensors import Phase, RoadSegment, simulate_drive

PARAMS = load_profile()
RNG_SEEDS = range(500)
#: Coverage of a 95 % interval over 500 seeds lies in [0.93, 0.97] with probability 0.98.
COVERAGE = (0.93, 0.97)


def _times(rng, n: int = 150, span_days: float = 14.0) -> np.ndarray:
    """Windows on random days over the span, 0 at the latest."""
    t = np.sort(rng.uniform(-span_days, 0.0, n))
    return t - t[-1]


@pytest.mark.parametrize("a, b, limit", [(2.0, 0.5, 10.0), (-2.0, -0.5, -10.0)])
def test_an_exact_line_is_recovered_with_its_crossing_time(a, b, limit):
    """Rising towards a positive limit or falling towards a negative one (0 is the baseline)."""
    t = _times(np.random.default_rng(0))
    trend = fit_trend(t, a + b * t, np.full(t.size, 0.5))
    assert trend.level == pytest.approx(a, abs=1e-12)
    assert trend.rate_per_day == pytest.approx(b, abs=1e-12)
    assert trend.chi2_reduced < 1e-20  # no scatter: the stds' covariance is kept as it is
    assert abs(trend.curvature_z) < 1e-6  # a line: no quadratic term
    days, _, (low, high) = days_to_limit(trend, limit)
    assert days == pytest.approx((limit - a) / b, rel=1e-10)
    assert low < days < high
    assert days_to_limit(fit_trend(t, a - b * t, np.full(t.size, 0.5)), limit) is None  # away


@pytest.mark.parametrize("scatter, sd_b", [(1.0, 8.0), (2.0, 8.0), (1.0, 3.5)])
def test_intervals_cover_the_true_rate_and_crossing(scatter, sd_b):
    """Windows scattering ``scatter`` times their stated std, the trend ``sd_b`` of its stds
    (at 2x scatter, half that): the reduced chi-square inflates the covariance, and the
    rate's and the crossing time's 95 % intervals cover, Fieller's also for a weak trend
    (where the delta method's covers about 85 %), among the seeds that predict."""
    a, s, limit = 2.0, 2.0, 6.0
    sd_rate = np.sqrt(fit_trend(_times(np.random.default_rng(0)), np.zeros(150),
                                np.full(150, s)).covariance[1][1])
    b = sd_b * sd_rate
    true_days = (limit - a) / b
    rate_hits = days_hits = predicted = 0
    for seed in RNG_SEEDS:
        rng = np.random.default_rng(seed)
        t = _times(rng)
        trend = fit_trend(t, a + b * t + rng.normal(0.0, scatter * s, t.size), np.full(t.size, s))
        rate_hits += abs(trend.rate_per_day - b) < 1.96 * np.sqrt(trend.covariance[1][1])
        found = days_to_limit(trend, limit)
        if found is not None:
            predicted += 1
            days_hits += found[2][0] < true_days < found[2][1]
    assert predicted >= len(RNG_SEEDS) / 2
    assert COVERAGE[0] <= rate_hits / len(RNG_SEEDS) <= COVERAGE[1]
    assert COVERAGE[0] <= days_hits / predicted <= COVERAGE[1] + 0.01


def test_no_prediction_without_a_trend():
    """A steady corner: a significant trend is claimed in about 2.5 % of seeds (one-sided)."""
    claimed = 0
    for seed in RNG_SEEDS:
        rng = np.random.default_rng(seed)
        t = _times(rng)
        trend = fit_trend(t, rng.normal(0.0, 2.0, t.size), np.full(t.size, 2.0))
        claimed += days_to_limit(trend, 20.0) is not None
    assert claimed / len(RNG_SEEDS) < 0.05


def test_a_steady_leak_in_kpa_per_day():
    """A tyre losing 1 % of its 230 kPa a day, now 5 % low, seen through its stiffness
    k_t(p) = k_t0 (alpha + (1 - alpha) p / p0): 2.3 kPa/day, and 15 days to UN R141's 20 %."""
    t = _times(np.random.default_rng(1))
    log_ratio = np.log(tyre_stiffness_ratio(5.0 + t, PARAMS.tyre_carcass_share))
    p = prognosis("tyre_stiffness", t, log_ratio, np.full(t.size, 0.01), PARAMS)
    assert (p.quantity, p.limit, p.status) == ("pressure_drop_pct", 20.0, "trend")
    assert p.now == pytest.approx(5.0, abs=1e-9)
    assert p.rate_per_day == pytest.approx(1.0, rel=1e-9)
    assert p.leak_kpa_per_day == pytest.approx(2.3, rel=1e-9)
    assert p.days_to_limit == pytest.approx(15.0, rel=1e-9)
    assert p.days_to_limit_ci[0] < p.days_to_limit < p.days_to_limit_ci[1]


@pytest.mark.parametrize("name", ["damper", "spring"])
def test_suspension_wear_in_percent(name):
    """A damper or spring 20 % down and losing 1 % of its baseline a day: ten (damper,
    -30 %) or five (spring, -25 %) days to go."""
    t = _times(np.random.default_rng(2))
    p = prognosis(name, t, np.log(0.8 - 0.01 * t), np.full(t.size, 0.01), PARAMS)
    quantity, limit = BY_NAME[name].quantity, BY_NAME[name].limit_pct
    assert (p.quantity, p.limit) == (quantity, limit)
    assert p.now == pytest.approx(-20.0, abs=1e-9)
    assert p.rate_per_day == pytest.approx(-1.0, rel=1e-9)
    assert p.leak_kpa_per_day is None
    assert p.days_to_limit == pytest.approx(-20.0 - limit, rel=1e-9)


def test_past_the_limit_short_spans_and_changes_that_stopped_give_no_days():
    """Reached: 0 days. Under a day of windows: no rate to extrapolate. A leak that ramped to
    15 % over a day and then held for two: not a line, so no days, and "now" is the last day's
    level (15 %), not the line's overshoot."""
    rng = np.random.default_rng(3)
    alpha = PARAMS.tyre_carcass_share

    def tyre(t, drop_pct, std=0.005):
        y = np.log(tyre_stiffness_ratio(drop_pct, alpha)) + rng.normal(0.0, std, t.size)
        return prognosis("tyre_stiffness", t, y, np.full(t.size, std), PARAMS)

    t = _times(rng)
    assert (tyre(t, 25.0 + 0 * t).status, tyre(t, 25.0 + 0 * t).days_to_limit) == ("reached", 0.0)
    short = tyre(_times(rng, span_days=0.02), 5.0 + _times(rng, span_days=0.02))
    assert (short.status, short.days_to_limit) == ("too_short", None)
    plateau = tyre(t, np.clip(15.0 * (t + 3.0), 0.0, 15.0))
    assert (plateau.status, plateau.days_to_limit) == ("not_steady", None)
    assert abs(plateau.now - 15.0) < 3 * plateau.now_std < 1.5


def test_the_baseline_error_is_in_the_level_not_the_rate():
    """The baseline centre's std is common to every window: now_std grows by it in quadrature,
    rate_per_day_std does not move."""
    t = _times(np.random.default_rng(4))
    y, s = -0.001 * t, np.full(t.size, 0.02)
    without, with_ = (prognosis("damper", t, y, s, PARAMS, baseline_std=b) for b in (0.0, 0.01))
    assert with_.now_std == pytest.approx(np.hypot(without.now_std, 100.0 * 0.01), rel=1e-6)
    assert with_.rate_per_day_std == without.rate_per_day_std


def test_noisy_windows_do_not_pull_the_level_towards_the_limit():
    """Weights from dq/dy on the fitted line, not at each noisy window: over 300 seeds of 300
    windows scattering 5.7 points each, the mean error of "now" is under a fifth of its std."""
    alpha, errors = PARAMS.tyre_carcass_share, []
    for seed in range(300):
        rng = np.random.default_rng(seed)
        t = _times(rng, n=300)
        y = np.log(tyre_stiffness_ratio(10.0 + 0.5 * t, alpha)) + rng.normal(0.0, 0.04, t.size)
        p = prognosis("tyre_stiffness", t, y, np.full(t.size, 0.04), PARAMS)
        errors.append((p.now - 10.0) / p.now_std)
    assert abs(np.mean(errors)) < 0.2


def test_too_few_windows_are_refused():
    with pytest.raises(ValueError, match=str(MIN_WINDOWS)):
        fit_trend(np.zeros(MIN_WINDOWS - 1), np.zeros(MIN_WINDOWS - 1), np.ones(MIN_WINDOWS - 1))


@pytest.mark.slow
def test_a_slow_leak_over_days_is_measured_from_the_drives():
    """End to end: a car's baseline drive, then a 6-minute drive a day with the front-left tyre
    2 % lower each day (4.6 kPa/day), through the identification and decisions. A 30 s window
    sizes a pressure drop to about 5 points (200 Hz nodes), yet over five days the leak is
    measured: 2 %/day within the rate's interval, significant, and the days to 20 % (five from
    the last drive, at 10 %) within theirs."""
    params, state, warm, end_s, x, sigma = ZAFIRA_2001, None, None, [], [], []
    days = [(11.0, 0.0)] + [(6.0, 2.0 * d) for d in range(1, 6)]
    for day, (minutes, drop_pct) in enumerate(days):
        stream = simulate_drive(params, 60.0 * minutes, 60.0, rate_hz=200.0,
                                roads=(RoadSegment(0.0, "C", 2.0, day),),
                                phases=(Phase(0.0, Faults(tyre_pressure_drop_pct={
                                    "front_left": drop_pct})),),
                                seed=10 + day, start_s=day * 86400.0)
        a = analyse_stream(stream, params, state, warm, ride=False)
        state, warm = a.state, a.warm_start
        for window, result in zip(a.windows, a.results):
            r = result["front_left"]
            if r.usable and state.baseline.ready and window.start_s >= state.baseline.ready_s:
                end_s.append(window.end_s)
                x.append(r.log_ratio("tyre_stiffness")[0])
                sigma.append(r.log_ratio("tyre_stiffness")[1])
    p = corner_prognoses(np.array(end_s), {"tyre_stiffness": (np.array(x), np.array(sigma))},
                         state.baseline.levels["front_left"], params)["tyre_stiffness"]
    assert abs(p.rate_per_day - 2.0) < 1.96 * p.rate_per_day_std
    assert p.rate_per_day > 3.0 * p.rate_per_day_std
    assert p.leak_kpa_per_day == pytest.approx(2.3 * p.rate_per_day)
    assert p.days_to_limit == pytest.approx((20.0 - p.now) / p.rate_per_day)
    assert p.days_to_limit_ci[0] < 5.0 < p.days_to_limit_ci[1]


def test_without_a_prediction_it_says_what_the_windows_support():
    """No trend: the detectable rate is Z_TREND sd(b) towards the limit, and a change at twice
    that rate is then found as a trend in nearly every seed, one at half of it rarely; the
    detectable rate falls as span^-3/2 (a span twice as long: 2.8x slower). Too short: how
    many more days the windows must span; a trend carries none of these."""
    damper = lambda t, rate, seed: prognosis(  # noqa: E731
        "damper", t, np.log1p(rate * t / 100.0)
        + np.random.default_rng(seed).normal(0.0, 0.02, t.size), np.full(t.size, 0.02), PARAMS)
    t = _times(np.random.default_rng(5), n=120, span_days=7.0)
    steady = damper(t, 0.0, 0)
    assert steady.status == "no_trend" and steady.detectable_rate_per_day < 0
    assert steady.detectable_rate_per_day == pytest.approx(-3.0 * steady.rate_per_day_std)
    assert steady.limit_beyond_days == pytest.approx(
        (steady.limit - steady.now) / steady.detectable_rate_per_day)
    rate = steady.detectable_rate_per_day
    found = [damper(t, k * rate, seed).status == "trend" for k in (2.0, 0.5)
             for seed in range(1, 41)]
    assert sum(found[:40]) >= 36 and sum(found[40:]) <= 4
    longer = damper(_times(np.random.default_rng(6), n=240, span_days=14.0), 0.0, 0)
    assert longer.detectable_rate_per_day / rate == pytest.approx(2.0**-1.5, rel=0.1)
    short = damper(t / 100.0, 0.0, 0)
    assert short.status == "too_short"
    assert short.more_span_days == pytest.approx(1.0 - short.span_days)
    wearing = damper(t, 4.0 * rate, 0)
    assert wearing.status == "trend"
    assert (wearing.detectable_rate_per_day, wearing.more_span_days) == (None, None)


def test_a_baseline_that_already_reads_a_fault_is_warned_of_by_profile_and_by_axle():
    """Cold start: a tyre 30 % low when the car was registered is learned as its healthy level.
    A level at exactly the 30 % drop's stiffness (closed form k_t(p), model.parameters) is
    reported as 30 % from the profile and from the other front corner; a healthy level, one
    within 20 % (the limit) or one whose 95 % interval reaches back past it is not."""
    def corner(tyre_log_ratio: float, std: float = 0.01) -> dict:
        return {"tyre_stiffness": ParameterBaseline(tyre_log_ratio, std, 0.03, 20),
                "damper": ParameterBaseline(0.0, 0.02, 0.0, 20),
                "spring": ParameterBaseline(0.0, 0.02, 0.0, 20)}

    low = float(np.log(tyre_stiffness_ratio(30.0)))
    found = baseline_warnings({"front_left": corner(low), "front_right": corner(0.0)}, ZAFIRA_2001)
    assert {(w.position, w.reference) for w in found} == {("front_left", "profile"),
                                                          ("front_left", "front_right")}
    for w in found:
        assert w.name == "tyre_stiffness" and w.quantity == "pressure_drop_pct"
        assert w.size == pytest.approx(30.0, abs=1e-9) and w.size_ci[0] > 20.0
    within = float(np.log(tyre_stiffness_ratio(15.0)))
    uncertain = corner(float(np.log(tyre_stiffness_ratio(22.0))), std=0.05)
    assert baseline_warnings({"front_left": corner(within), "front_right": corner(0.0)},
                             ZAFIRA_2001) == ()
    assert baseline_warnings({"front_left": uncertain}, ZAFIRA_2001) == ()
