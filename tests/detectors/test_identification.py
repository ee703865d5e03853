"""Whittle identification: recovers known parameters within its stated confidence intervals,
coverage near 95 %, scatter at Au's uncertainty floor, invariance to the road class, unusable
windows refused, results round-trip through JSON."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import scipy.signal

from detectors.identification import (
    MAX_SEGMENT_SCORE,
    MONITORED,
    CornerIdentification,
    CornerModel,
    Estimate,
    Theta,
    _consistent_fit,
    _responses,
    coherence_at_n0,
    conditioned,
    conditioned_sandwich,
    corner_parameters,
    corner_peaks,
    fit_corner,
    identify_corner,
    measured_spectra,
    misfit_limit,
    segments_dof,
    tail_fits,
)
from detectors.vocabulary import TYRE
from detectors.windows import SEGMENT_S, WINDOW_S, Window, analysis_windows
from model.frf import frequency_response
from model.parameters import CORNERS, ZAFIRA_2001, Faults, apply_faults, tyre_stiffness_ratio
from model.sensors import Phase, RoadSegment, SensorStream, simulate_drive
from model.system import state_space

FAULTS = Faults(tyre_pressure_drop_pct={"front_left": 15.0}, damper_scale={"front_left": 0.8},
                spring_scale={"front_left": 0.9}, payload_kg=150.0)
TRUE_LOG = np.log([float(tyre_stiffness_ratio(15.0)), 0.8, 0.9, (1290 + 150) / 1290])


def _fits(road_class: str, speed_kmh: float, seeds, duration_s=300.0):
    out = []
    for seed in seeds:
        s = simulate_drive(ZAFIRA_2001, duration_s, speed_kmh, rate_hz=200.0, seed=seed,
                           roads=[RoadSegment(0.0, road_class, 2.0, 100 + seed)],
                           phases=[Phase(0.0, FAULTS)])
        out += [identify_corner(w, ZAFIRA_2001, "front_left") for w in analysis_windows(s)]
    return out


@pytest.fixture(scope="module")
def class_c():
    return _fits("C", 50.0, range(3))


@pytest.fixture(scope="module")
def class_b():
    return _fits("B", 40.0, range(2))


@pytest.fixture(scope="module")
def class_d():
    return _fits("D", 40.0, range(2))


def _z(fits):
    th = np.array([f.theta[:4] for f in fits])
    sd = np.array([np.sqrt(np.diag(f.covariance))[:4] for f in fits])
    return (th - TRUE_LOG) / sd


@pytest.mark.slow
def test_recovers_true_ratios_within_stated_ci(class_c):
    assert all(f.usable for f in class_c)
    z = _z(class_c)
    # 95 % CIs: coverage over 15 windows x 4 parameters
    assert (np.abs(z) < 1.96).mean() >= 0.85
    # no parameter biased by more than half its standard deviation on average
    assert np.all(np.abs(z.mean(axis=0)) < 0.5 + 2 / np.sqrt(len(z)))
    # the standardised errors have about unit spread (stds neither over- nor under-stated)
    assert np.all((z.std(axis=0) > 0.6) & (z.std(axis=0) < 1.5))
    f = class_c[0]
    ratio = f.tyre_stiffness_ratio
    assert ratio.ci_low < ratio.value < ratio.ci_high


@pytest.mark.slow
def test_wheel_hop_scatter_is_at_aus_floor(class_c):
    """Au's law: var f / f^2 >= zeta / (2 pi f T); the MLE comes close to it."""
    truth = corner_peaks(apply_faults(ZAFIRA_2001, FAULTS), "front_left")["wheel_hop"]
    f_hz = np.array([x.wheel_hop.frequency_hz.value for x in class_c])
    stated = np.array([x.wheel_hop.frequency_hz.std for x in class_c]) / f_hz
    au = np.sqrt(truth[1] / (2 * np.pi * truth[0] * WINDOW_S))
    assert 0.7 * au < np.median(stated) < 1.6 * au
    assert np.std(f_hz) / truth[0] < 1.6 * au
    assert abs(np.mean(f_hz) - truth[0]) < 3 * np.median(stated) * truth[0] / np.sqrt(len(f_hz))


@pytest.mark.slow
def test_tyre_stiffness_estimate_does_not_depend_on_road_class(class_b, class_d):
    """Road level and waviness are fitted: class B and class D (16x rougher) agree."""
    kb = np.array([f.theta[0] for f in class_b])
    kd = np.array([f.theta[0] for f in class_d])
    se = np.sqrt(kb.var() / kb.size + kd.var() / kd.size)
    assert abs(kb.mean() - kd.mean()) < 3 * se
    assert abs(kd.mean() - TRUE_LOG[0]) < 0.02
    gd_b = np.median([f.road_gd_n0_m3.value for f in class_b])
    gd_d = np.median([f.road_gd_n0_m3.value for f in class_d])
    assert gd_d / gd_b == pytest.approx(16.0, rel=0.25)


def test_unusable_windows_are_refused_not_guessed():
    s = simulate_drive(ZAFIRA_2001, 120.0, ([0, 60, 61, 120], [8, 8, 0, 0]), rate_hz=200.0)
    windows = analysis_windows(s)
    results = [identify_corner(w, ZAFIRA_2001, "front_left") for w in windows]
    assert [r.reason for r in results] == [
        "too_slow" if w.end_s <= 60.0 else "standstill" for w in windows]
    assert all(not r.usable and r.theta is None for r in results)


def test_the_fit_scales_the_corner_by_theta_and_reads_its_nodes():
    """theta[:4] scales k_t, c, k of the corner and m_s by their exponentials, the rest is the
    profile's; the fit's responses are the corner's body acceleration and tyre deflection to
    the four road inputs of those parameters (the FRF formula written out)."""
    theta = np.log([0.8, 1.1, 0.9, 1.05])
    r = np.exp(theta).tolist()
    got = corner_parameters(ZAFIRA_2001, "rear_right", theta)
    i = CORNERS.index("rear_right")
    for k, symbol in enumerate(("k_t", "c", "k")):
        want = list(getattr(ZAFIRA_2001, symbol))
        want[i] *= r[k]
        assert getattr(got, symbol) == tuple(want)
    assert got.m_s == ZAFIRA_2001.m_s * r[3]
    assert got.replace(k_t=ZAFIRA_2001.k_t, c=ZAFIRA_2001.c, k=ZAFIRA_2001.k,
                       m_s=ZAFIRA_2001.m_s) == ZAFIRA_2001
    f = np.linspace(0.5, 20.0, 50)
    H = _responses(CornerModel(ZAFIRA_2001, "rear_right"), np.stack([theta, 0 * theta]), f)
    for k, params in enumerate((got, ZAFIRA_2001)):
        want = frequency_response(state_space(params), f, outputs=[
            "body_acceleration_rear_right", "tyre_deflection_rear_right"]).H[0]
        # the modal form's own round-off: 4e-12 on the far wheels' small tyre deflections at
        # 20 Hz (tests/detectors/test_fast_paths.py: the fit's responses are within 1e-13 of
        # the equations of motion solved directly)
        np.testing.assert_allclose(H[k], want, rtol=1e-11)


def test_result_round_trips_through_json(class_c):
    f = class_c[0]
    back = CornerIdentification.from_dict(json.loads(json.dumps(f.to_dict())))
    assert back == f


def test_spectra_of_all_segments_are_welchs_and_their_dof_welchs_formula():
    """Second method: the mean of the segments' periodograms is scipy's Welch estimate (Hann,
    50 % overlap) when every segment is used; segments_dof gives Welch's K_eff for contiguous
    segments (K / (1 + 2 (1 - 1/K) rho_1), rho_1 = 1/36 for Hann at 50 %) and K for disjoint
    ones."""
    rng = np.random.default_rng(0)
    rate, n = 200.0, 6000
    y = rng.standard_normal((2, n))
    n_seg = int(SEGMENT_S * rate)
    starts = np.arange(0, n - n_seg + 1, n_seg // 2)
    spectra = measured_spectra(y, rate, np.full(n, 50.0), starts, band_hz=(0.0, 100.0))
    f, P = scipy.signal.csd(y[None], y[:, None], fs=rate, window="hann", nperseg=n_seg,
                            noverlap=n_seg // 2, detrend="constant")
    every_second = np.arange(f.size) % 2 == 0
    np.testing.assert_allclose(spectra.S_hat, np.moveaxis(P[:, :, every_second], -1, 0),
                               rtol=1e-12, atol=1e-15)
    taper = scipy.signal.get_window("hann", n_seg)
    k = starts.size
    assert segments_dof(starts, taper) == pytest.approx(k / (1 + 2 * (1 - 1 / k) / 36), rel=1e-3)
    assert segments_dof(starts[::2], taper) == pytest.approx(starts[::2].size)


@pytest.mark.parametrize("cutoff_cpm", [0.02, 1.0, pytest.param(np.inf, marks=pytest.mark.slow)])
def test_tracks_more_or_less_alike_than_assumed_do_not_bias_the_ratios(cutoff_cpm):
    """The coherency is fitted: tracks that decorrelate 5x sooner or 10x later than model.roads'
    default, or are identical, leave every ratio unbiased (mean of 10 windows within 3 standard
    errors plus 1.5 % for the Whittle estimator's own small-sample bias, seen on the default)."""
    s = simulate_drive(ZAFIRA_2001, 300.0, 60.0, rate_hz=200.0, seed=4,
                       roads=[RoadSegment(0.0, "C", 2.0, 7, coherence_cutoff_cpm=cutoff_cpm)])
    fits = [identify_corner(w, ZAFIRA_2001, "front_left") for w in analysis_windows(s)]
    assert all(f.usable for f in fits)
    th = np.array([f.theta[:3] for f in fits])
    se = th.std(axis=0, ddof=1) / np.sqrt(len(th))
    assert np.all(np.abs(th.mean(axis=0)) < 3 * se + 0.015)


def _corner_fit(window, starts=None):
    spectra = measured_spectra(np.stack([window.acceleration_ms2["front_left"],
                                         window.pressure_kpa["front_left"]]), window.rate_hz,
                               window.analysis_speed_kmh,
                               window.segment_starts if starts is None else starts)
    return fit_corner(CornerModel(params=ZAFIRA_2001, position="front_left"), spectra)


@pytest.fixture(scope="module")
def model_windows():
    """Usable windows of drives that follow the identification's model (class C, 50 km/h)."""
    out = []
    for seed in range(2):
        s = simulate_drive(ZAFIRA_2001, 120.0, 50.0, rate_hz=200.0, seed=seed,
                           roads=[RoadSegment(0.0, "C", 2.0, 200 + seed)])
        out += [w for w in analysis_windows(s) if w.usable]
    return out


def test_segment_scores_are_chi2_sized_on_data_that_follow_the_model(model_windows):
    """Rao's score statistic of a segment that follows the fitted model is about chi^2 with one
    degree of freedom per parameter the data determine (at most len(Theta) = 11; the priors
    shrink the weakly seen ones): its mean lies between 2 and 11 and no segment of 8 windows
    (48) comes near the 1e-6 quantile that leaves a segment out."""
    scores = np.concatenate([_corner_fit(w).segment_scores for w in model_windows])
    assert scores.size >= 40
    assert 2.0 < scores.mean() < len(Theta)
    assert scores.max() < MAX_SEGMENT_SCORE


def test_a_segment_the_model_cannot_explain_is_left_out(model_windows):
    """A 2 s burst of accelerometer noise (10^3 times the node's floor, as a loose strut-top
    mount rattling) inside the first segment only (0-4 s is covered by no other): that segment's
    score exceeds the limit, and the window's result is the fit of the other segments (to the
    optimiser's tolerance, 0.03 standard deviations, twice)."""
    window = model_windows[0]
    t_s = np.arange(window.acceleration_ms2["front_left"].size) / window.rate_hz
    burst = ((t_s > 1.0) & (t_s < 3.0)) * np.random.default_rng(0).normal(0.0, 3.0, t_s.size)
    rattled = dataclasses.replace(
        window, acceleration_ms2={"front_left": window.acceleration_ms2["front_left"] + burst})
    plain = _corner_fit(rattled)
    assert plain.segment_scores[0] > MAX_SEGMENT_SCORE
    assert np.all(plain.segment_scores[1:] < plain.segment_scores[0] / 4)
    rest = _corner_fit(rattled, rattled.segment_starts[1:])
    result = identify_corner(rattled, ZAFIRA_2001, "front_left")
    sd = np.sqrt(np.diag(rest.covariance))
    np.testing.assert_array_less(np.abs(np.array(result.theta) - rest.theta), 0.06 * sd)


@pytest.fixture(scope="module")
def sandwich_ratios():
    """Per usable window of 30 minutes that follow the model (class C, 50 km/h, 60 windows):
    the monitored vector's segment (sandwich) variances over its stated ones."""
    ratios, limits = [], []
    for seed in range(3):
        s = simulate_drive(ZAFIRA_2001, 600.0, 50.0, rate_hz=200.0, seed=seed,
                           roads=[RoadSegment(0.0, "C", 2.0, 200 + seed)])
        for result in (identify_corner(w, ZAFIRA_2001, "front_left") for w in analysis_windows(s)
                       if w.usable):
            ratios.append(np.diag(result.segment_covariance) / np.diag(result.monitored()[1]))
            limits.append(misfit_limit(result.segments))
    return np.array(ratios), np.array(limits)


@pytest.mark.slow
def test_the_segments_scatter_is_the_model_covariance_where_the_model_holds(sandwich_ratios):
    """On windows that follow the model the sandwich covariance scatters about the stated one:
    the mean ratio of each of k_t's, c's, k's and u's variances lies within three standard errors
    of 1 (over 60 windows a ratio of 5 degrees of freedom has one of about 0.08), and so does the
    mean of the four (0.04): without the overlap correction of the segments' gradients
    (:func:`sandwich_covariance`, a factor 1 - 1/K_eff = 0.82 at six segments) it would lie near
    0.86, four of those standard errors low. One window in a hundred at most reads more than 3.5
    times its stated variance (the 99th percentile of chi^2_5 / 5 is 3.0)."""
    sandwich_ratios, _ = sandwich_ratios
    assert len(sandwich_ratios) >= 50
    n = len(sandwich_ratios)
    mean, se = sandwich_ratios.mean(axis=0), sandwich_ratios.std(axis=0) / np.sqrt(n)
    np.testing.assert_array_less(np.abs(mean - 1.0), 3.0 * se)
    pooled = sandwich_ratios.mean(axis=1)  # the four are correlated: their mean's error per window
    assert abs(pooled.mean() - 1.0) < 3.0 * pooled.std() / np.sqrt(n)
    assert np.mean(sandwich_ratios > 3.5) <= 0.01


@pytest.mark.slow
def test_the_misfit_test_widens_one_window_in_twenty_that_follow_the_model(sandwich_ratios):
    """Past :func:`misfit_limit` (chi^2_nu / nu at 95 %, nu = segments - 1) lie about 5 % of the
    ratios of windows that follow the model: of 240 (60 windows, four quantities, correlated)
    a binomial's 12 +- 3.4, so between 2 and 10 % (the limit 1, widening any excess, would take
    about 40 %)."""
    ratios, limits = sandwich_ratios
    share = np.mean(ratios > limits[:, None])
    assert 0.02 <= share <= 0.10
    assert np.mean(ratios > 1.0) > 0.25


def _spliced_windows(seed: int) -> tuple[Window, Window, Window]:
    """(plain, spliced, soft): one window of a class C road at 50 km/h with the front-left tyre
    as profiled, the same road and noise with it 50 % under-inflated, and the first with its
    last 16 s taken from the second (an onset 14 s into the window)."""
    road = [RoadSegment(0.0, "C", 2.0, 200 + seed)]
    plain, soft = (analysis_windows(simulate_drive(
        ZAFIRA_2001, WINDOW_S, 50.0, rate_hz=200.0, seed=seed, roads=road,
        phases=[Phase(0.0, Faults(tyre_pressure_drop_pct={"front_left": drop}))]))[0]
        for drop in (0.0, 50.0))
    cut = int(round((WINDOW_S - 16.0) * plain.rate_hz))
    spliced = dataclasses.replace(plain, **{
        name: {"front_left": np.r_[getattr(plain, name)["front_left"][:cut],
                                   getattr(soft, name)["front_left"][cut:]]}
        for name in ("acceleration_ms2", "pressure_kpa")})
    return plain, spliced, soft


@pytest.mark.parametrize("seed", range(2))
def test_a_window_that_holds_two_tyres_widens_along_k_t(seed):
    """A window whose last 16 s come from the same road and noise with the tyre 50 % under-
    inflated (an onset inside the window: a change the fitted spectrum cannot follow). Its
    segments disagree on k_t by about 4.6 of a segment's stds (0.42 in log k_t against 0.038
    sqrt(5.7)), and a third of them wholly on the other side adds about p (1 - p) 4.6^2 = 4.7 to
    the ratio of k_t's sandwich variance to its stated one, whose expectation is 1 on a window
    that follows the model: measured above 2.5 (against below 1.5 for the window unspliced) and
    exactly what :meth:`misfit_variance` adds along k_t; the fit itself sits between the two."""
    plain, spliced, soft = _spliced_windows(seed)
    kt = Theta.LOG_TYRE_STIFFNESS_RATIO
    before, mixed, after = (identify_corner(w, ZAFIRA_2001, "front_left")
                            for w in (plain, spliced, soft))
    ratio = lambda r: r.segment_covariance[kt][kt] / r.monitored()[1][kt, kt]  # noqa: E731
    assert ratio(before) < 1.5 and ratio(mixed) > 2.5
    assert mixed.misfit_variance(np.eye(4)[kt]) == pytest.approx(
        mixed.segment_covariance[kt][kt] - mixed.monitored()[1][kt, kt], rel=1e-12)
    assert after.theta[kt] < mixed.theta[kt] < before.theta[kt]


@pytest.mark.parametrize("seed", range(2))
def test_a_windows_last_segments_alone_read_the_tyre_after_an_onset_inside_it(seed):
    """The spliced window (its last 16 s with the tyre 50 % under-inflated: _spliced_windows):
    its tail of the last two segments (16-24 and 20-28 s, all after the onset) reads k_t as the
    same two segments of the wholly soft window do. The samples are the same; only the start of
    the tail's two scoring steps differs (the spliced window's optimum, 3-4 of the tail's stds
    off, against the soft one's). They agree within a quarter of the tail's std, the second
    step's error being of second order (measured 0.00-0.15 on three roads and drops of 20-50 %;
    one step alone fell short by up to 0.75), and the tail reads nearer the soft window than the
    spliced window's own estimate does; the longest tail, from 4 s, holds 10 s of the healthy
    tyre and reads between the two."""
    _, spliced, soft = _spliced_windows(seed)
    mixed, after = (identify_corner(w, ZAFIRA_2001, "front_left") for w in (spliced, soft))
    assert mixed.segments == after.segments == 6
    kt = MONITORED.index(TYRE.name)
    last_two = {r: next(t for t in r.tails if t.segments == 2) for r in (mixed, after)}
    tail, tail_soft = last_two[mixed], last_two[after]
    assert tail.start_s == pytest.approx(16.0)
    sd = np.sqrt(tail.covariance[kt][kt])
    assert abs(tail.vector[kt] - tail_soft.vector[kt]) < 0.25 * sd
    assert abs(tail.vector[kt] - after.theta[kt]) < abs(mixed.theta[kt] - after.theta[kt])
    longest = max(mixed.tails, key=lambda t: t.segments)
    assert longest.segments == 5
    assert after.theta[kt] < longest.vector[kt] < mixed.theta[kt] + 3 * sd


def test_the_tails_are_calibrated_and_agree_with_their_segments_refitted():
    """Forty windows of healthy drives that follow the model (class C, 50 km/h, four roads):
    each tail's log k_t ratio over its stated std (the truth is 0) scatters with a std within
    three standard errors of 1 (a sample std of 40 has one of about 0.11; measured 0.96-1.17,
    the two-segment tail's largest, as the same segments refitted give), and it agrees with
    those segments refitted from the window's optimum to a median under a tenth of the tail's
    std for each of the four ratios (measured at most 0.06: two scoring steps against a refit
    run to convergence; single windows differ by up to 0.9, where a refit of two segments moves
    a nuisance parameter they barely see)."""
    model = CornerModel(params=ZAFIRA_2001, position="front_left")
    z, differences = {j: [] for j in range(2, 6)}, {j: [] for j in range(2, 6)}
    for seed in range(4):
        drive = simulate_drive(ZAFIRA_2001, 300.0, 50.0, rate_hz=200.0, seed=seed,
                               roads=[RoadSegment(0.0, "C", 2.0, 200 + seed)])
        for window in (w for w in analysis_windows(drive) if w.usable):
            fit, spectra = _consistent_fit(model, window, None, 50.0)
            y = np.stack([window.acceleration_ms2["front_left"], window.pressure_kpa["front_left"]])
            for tail in tail_fits(model, fit, spectra, window.analysis_speed_kmh):
                refit = fit_corner(model, measured_spectra(
                    y, window.rate_hz, window.analysis_speed_kmh,
                    spectra.segment_starts[-tail.segments:]), fit.theta)
                sd = np.sqrt(np.diag(tail.covariance))[:4]
                z[tail.segments].append(tail.theta[Theta.LOG_TYRE_STIFFNESS_RATIO] / sd[0])
                differences[tail.segments].append(np.abs(tail.theta[:4] - refit.theta[:4]) / sd)
    for j in z:
        assert len(z[j]) >= 35
        assert abs(np.std(z[j]) - 1.0) < 3 / np.sqrt(2 * len(z[j]))
        np.testing.assert_array_less(np.median(differences[j], axis=0), 0.1)


def test_the_sandwich_conditions_as_the_covariance_does():
    """Joseph's form: conditioning the covariance itself as a sandwich gives the Kalman update's
    covariance (to 1e-12, a product of 11 x 11 matrices of condition number < 1e3); a sandwich
    scaled by 2 keeps the pseudo-measurement's share once."""
    rng = np.random.default_rng(3)
    root = rng.normal(size=(len(Theta), len(Theta)))
    cov = root @ root.T / len(Theta) + 0.1 * np.eye(len(Theta))
    a = rng.normal(size=len(Theta))
    _, updated = conditioned(np.zeros(len(Theta)), cov, a, 0.0, 0.3)
    np.testing.assert_allclose(conditioned_sandwich(cov, cov, a, 0.3), updated, atol=1e-12)
    g = cov @ a / (a @ cov @ a + 0.3)
    np.testing.assert_allclose(conditioned_sandwich(cov, 2 * cov, a, 0.3),
                               2 * updated - 0.3 * np.outer(g, g), atol=1e-12)


@pytest.fixture(scope="module")
def drives_for_layouts():
    return [simulate_drive(ZAFIRA_2001, 300.0, 60.0, rate_hz=500.0, seed=seed,
                           roads=[RoadSegment(0.0, "C", 2.0, 300 + seed)],
                           phases=[Phase(0.0, FAULTS)]) for seed in range(2)]


@pytest.mark.slow
@pytest.mark.parametrize("node", ["accelerometer", "tyre_pressure"])
def test_a_corner_with_one_node_is_fitted_within_its_stated_uncertainty(drives_for_layouts, node):
    """A corner with only its strut-top accelerometer (or only its DTPS) is identified from that
    channel alone: at least 18 of the 20 windows are fitted, the three fault parameters' 95 %
    intervals cover the truth in at least 80 % of them, and each is known less sharply than from
    both nodes on the same windows (a channel taken away can only lower the Fisher
    information)."""
    z, ratio, fitted = [], [], []
    for drive in drives_for_layouts:
        alone = SensorStream(drive.start_s, tuple(c for c in drive.channels
                                                   if c.position is None or c.sensor == node))
        for single, both in zip(analysis_windows(alone), analysis_windows(drive)):
            assert single.sensors_at("front_left") == (node,)
            one = identify_corner(single, ZAFIRA_2001, "front_left")
            two = identify_corner(both, ZAFIRA_2001, "front_left")
            assert two.usable
            fitted.append(one.usable)
            if not one.usable:  # a ratio beyond 3x either way: refused, not guessed
                assert one.reason == "fit_failed"
                continue
            sd_one = np.sqrt(np.diag(one.covariance))[:3]
            z.append((np.array(one.theta[:3]) - TRUE_LOG[:3]) / sd_one)
            ratio.append(sd_one / np.sqrt(np.diag(two.covariance))[:3])
    assert sum(fitted) >= 18
    assert (np.abs(np.array(z)) < 1.96).mean() >= 0.80
    assert np.all(np.median(ratio, axis=0) > 1.0)


@pytest.mark.parametrize("eta", [-3.0, 0.3, 2.0, 20.0, 60.0])
def test_the_coherence_at_n0_is_finite_for_any_track_pair(eta):
    """gamma = exp(-e^eta) with its delta-method std: the second form |gamma log gamma| sd where
    gamma is a normal number (to 1e-12), 0 where it underflows (tracks fitted independent, eta
    beyond 6.6), never NaN, which a stored window's JSON must not hold (PostgreSQL refuses it);
    the interval brackets the value."""
    sd = 0.4
    gamma = coherence_at_n0(Estimate.normal(eta, sd))
    assert json.dumps(dataclasses.asdict(gamma), allow_nan=False)
    assert gamma.ci_low <= gamma.value <= gamma.ci_high
    if gamma.value > 1e-300:
        assert gamma.std == pytest.approx(abs(gamma.value * np.log(gamma.value)) * sd, rel=1e-12)
    else:
        assert gamma.std == 0.0
