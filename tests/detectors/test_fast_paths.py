"""The identification's fast paths against the formulas they replace (the second method each
time): the corner's responses condensed onto the body against model.frf's modal form of the
full state space and against the equations of motion solved directly; the road's spectrum
summed over the speed quantiles from four products of the response against the tracks' outer
products at each quantile; a window refitted without a segment from the periodograms taken
once against its spectra measured again; the spectrum the window-spectrum page shows against
the fit's."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from detectors.identification import (
    CORNER_QUANTITIES,
    MAX_SEGMENT_SCORE,
    N_PHYSICAL,
    CornerModel,
    Theta,
    _responses,
    _road_terms,
    _spectra_and_derivatives,
    _track_products,
    corner_parameters,
    fit_corner,
    identify_corner,
    measured_spectra,
    model_spectrum,
)
from detectors.windows import analysis_windows
from model.frf import frequency_response
from model.parameters import CORNERS, PROFILES, ZAFIRA_2001
from model.sensors import RoadSegment, simulate_drive
from model.system import second_order, state_space

MODEL = CornerModel(params=ZAFIRA_2001, position="front_left")


@pytest.mark.parametrize("params", [ZAFIRA_2001,
                                    PROFILES["generic-suv"].replace(c_t=(120.0, 80.0, 60.0, 40.0))],
                         ids=["study", "suv-with-tyre-damping"])
@pytest.mark.parametrize("position", CORNERS)
def test_condensed_responses_are_the_state_space_frf(params, position):
    """Body acceleration and tyre deflection per metre of each road input, for parameter sets
    about the profile (tyre damping brings in the road-rate inputs), against
    frequency_response(state_space(corner_parameters(...))) to round-off."""
    model = CornerModel(params=params, position=position)
    theta_sets = np.random.default_rng(CORNERS.index(position)).uniform(-0.4, 0.4, (5, 4))
    f_hz = np.linspace(0.25, 25.0, 120)
    fast = _responses(model, theta_sets, f_hz)
    reference = np.stack([frequency_response(state_space(corner_parameters(params, position, t)),
                                             f_hz, outputs=[f"{q}_{position}"
                                                            for q in CORNER_QUANTITIES]).H[0]
                          for t in theta_sets])
    peak = np.abs(reference).max(axis=1, keepdims=True)  # each response's own scale
    assert fast.shape == reference.shape == (5, f_hz.size, 2, 4)
    assert np.max(np.abs(fast - reference) / peak) < 1e-11


@pytest.mark.parametrize("position", CORNERS)
def test_condensed_responses_solve_the_equations_of_motion(position):
    """The same responses against ``(s^2 M + s C + K) q = (K_r + s C_r) z_r`` of model.system
    solved directly (7x7, one step of iterative refinement): body acceleration ``s^2 T_i q_b``
    and tyre deflection ``q_u,i - z_r,i`` to 1e-13 of each element (model.frf's modal form
    is off by up to 4e-12 on the far wheels' small responses at 20 Hz)."""
    params = PROFILES["generic-suv"].replace(c_t=(120.0, 80.0, 60.0, 40.0))
    theta = np.log([0.8, 1.1, 0.9, 1.05])
    f_hz = np.linspace(0.5, 20.0, 50)
    s = 2j * np.pi * f_hz[:, None, None]
    fast = _responses(CornerModel(params=params, position=position), theta[None], f_hz)[0]
    system = second_order(corner_parameters(params, position, theta))
    Z, forces = s**2 * system.M + s * system.C + system.K, system.K_r + s * system.C_r
    q = np.linalg.solve(Z, forces)
    q = q + np.linalg.solve(Z, forces - Z @ q)
    i = CORNERS.index(position)
    direct = {"body_acceleration": s[:, 0] ** 2 * np.einsum("a,faj->fj", system.T[i], q[:, :3]),
              "tyre_deflection": q[:, 3 + i] - np.eye(4)[i]}
    for k, quantity in enumerate(CORNER_QUANTITIES):
        np.testing.assert_allclose(fast[:, k], direct[quantity], rtol=1e-13)


def test_quantile_sums_from_four_products_are_the_tracks_outer_products():
    """sum_q w_q (h_L h_L^H + h_R h_R^H) + v_q (h_L h_R^H + h_R h_L^H), h_L = H_1 + d_q H_3 and
    h_R = H_2 + d_q H_4, each outer product formed at each quantile (the formula the fit used
    before), against :class:`_TrackProducts`' sums, for responses of several sets and the
    wheelbase delays of five speeds, to round-off."""
    rng = np.random.default_rng(5)
    H = rng.standard_normal((3, 40, 2, 4)) + 1j * rng.standard_normal((3, 40, 2, 4))
    terms = _road_terms(MODEL, np.linspace(0.5, 20.0, 40), [25.0, 40.0, 55.0, 70.0, 95.0])
    w, v = rng.uniform(0.1, 1.0, (2, 5, 40))
    d = terms.delay[:, :, None]
    hL = H[:, None, :, :, 0] + d * H[:, None, :, :, 2]  # (set, q, f, channel)
    hR = H[:, None, :, :, 1] + d * H[:, None, :, :, 3]
    outer = lambda x, y: x[..., :, None] * np.conj(y[..., None, :])  # noqa: E731
    same, cross = outer(hL, hL) + outer(hR, hR), outer(hL, hR) + outer(hR, hL)
    expected = (np.einsum("qf,sqfij->sfij", w, same) + np.einsum("qf,sqfij->sfij", v, cross))
    fast = _track_products(H).weighted(w, v, terms.delay)
    assert np.max(np.abs(fast - expected)) < 1e-13 * np.abs(expected).max()
    cross_only = _track_products(H).at_set(1).weighted(None, v, terms.delay)
    assert np.max(np.abs(cross_only - np.einsum("qf,qfij->fij", v, cross[1]))) < 1e-13 * np.abs(
        cross[1]).max()


@pytest.fixture(scope="module")
def window():
    """A usable window of a drive that follows the identification's model (class C, 50 km/h)."""
    s = simulate_drive(ZAFIRA_2001, 60.0, 50.0, rate_hz=200.0, seed=0,
                       roads=[RoadSegment(0.0, "C", 2.0, 200)])
    return next(w for w in analysis_windows(s) if w.usable)


def _spectra(window, starts):
    return measured_spectra(np.stack([window.acceleration_ms2["front_left"],
                                      window.pressure_kpa["front_left"]]), window.rate_hz,
                            window.analysis_speed_kmh, starts)


def test_a_refit_without_a_segment_is_the_fit_of_the_segments_measured_again(window):
    """A 2 s burst of accelerometer noise inside the first segment only: the window's result is
    the refit, started from the first fit, of the spectra measured again on the other segments,
    to the last bit (their periodograms, mean, equivalent segments and speeds are the same)."""
    t_s = np.arange(window.acceleration_ms2["front_left"].size) / window.rate_hz
    burst = ((t_s > 1.0) & (t_s < 3.0)) * np.random.default_rng(0).normal(0.0, 3.0, t_s.size)
    rattled = dataclasses.replace(
        window, acceleration_ms2={"front_left": window.acceleration_ms2["front_left"] + burst})
    first = fit_corner(MODEL, _spectra(rattled, rattled.segment_starts))
    assert first.segment_scores[0] > MAX_SEGMENT_SCORE
    refit = fit_corner(MODEL, _spectra(rattled, rattled.segment_starts[1:]), first.theta)
    assert refit.segment_scores.max() < MAX_SEGMENT_SCORE
    result = identify_corner(rattled, ZAFIRA_2001, "front_left")
    assert np.array_equal(result.theta, refit.theta)
    assert np.array_equal(result.covariance, refit.covariance)


@pytest.mark.parametrize("speed_fitted", [False, True])
def test_the_model_spectrum_is_the_fits(window, speed_fitted):
    """model_spectrum (S alone) against S of the fit's spectra-and-derivatives, at a measured
    speed and at a fitted one (theta ending with log v), to round-off."""
    spectra = _spectra(window, window.segment_starts)
    theta = np.array(identify_corner(window, ZAFIRA_2001, "front_left").theta)
    if speed_fitted:
        theta, terms = np.append(theta, np.log(47.0)), None
    else:
        terms = _road_terms(MODEL, spectra.f_hz, spectra.speeds_kmh)
    S = model_spectrum(MODEL, theta, spectra)
    reference = _spectra_and_derivatives(MODEL, theta, spectra, terms)[0]
    assert np.max(np.abs(S - reference)) < 1e-12 * np.abs(reference).max()


def test_the_nuisance_parameters_derivatives_are_the_spectrums(window):
    """dS/dtheta_k of the road level, waviness, DTPS gain, coherency and noise ratios (analytic
    in the fit) against central differences of model_spectrum at a window's fit: to 1e-6 of
    each derivative's largest entry (a step of 1e-5 leaves a truncation of about 1e-10 and
    round-off of about 1e-11 relative)."""
    spectra = _spectra(window, window.segment_starts)
    theta = np.array(identify_corner(window, ZAFIRA_2001, "front_left").theta)
    terms = _road_terms(MODEL, spectra.f_hz, spectra.speeds_kmh)
    _, dS = _spectra_and_derivatives(MODEL, theta, spectra, terms)
    step = 1e-5
    for k in Theta:
        if k < N_PHYSICAL:  # the physical ones are central differences in the fit already
            continue
        e = step * np.eye(len(Theta))[k]
        expected = (model_spectrum(MODEL, theta + e, spectra)
                    - model_spectrum(MODEL, theta - e, spectra)) / (2 * step)
        assert np.max(np.abs(dS[k] - expected)) < 1e-6 * np.abs(expected).max(), k.name
