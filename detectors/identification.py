"""Identification of one corner's physical parameters and modal peaks from one window.

Frequency-domain maximum likelihood (Whittle). At a corner i the two channels
``y = [a_i, dp_i]`` (accelerometer m/s^2, DTPS kPa) have the cross-spectral matrix

    S(f; theta) = D_g H(f) S_rr(f) H(f)^H D_g + N,     D_g = diag(1, -g_p),  N = diag(n_a^2, n_p^2)

with ``H`` (2, 4) the 7-DOF model's response of ``[body_acceleration_i, tyre_deflection_i]`` to
the four road inputs (model.frf) and ``S_rr`` the road's 4x4 spectral matrix at speed v: the
ISO 8608 PSD in ``n = f / v`` divided by v, filtered by the tyre's contact patch
(``sinc^2(n L_p)``, model.sensors), left/right coherency ``gamma(n)`` (fitted, below), the
rear wheels delayed by ``L / v`` (``e^{-j 2 pi f L / v}``). Within a window the speed varies:
S_rr is averaged over the speed quantiles of the segments used. With the left (right) track
driving corners 1, 3 (2, 4) and ``h_L = H_1 + e^{-j w L/v} H_3``, ``h_R = H_2 + e^{-j w L/v} H_4``:

    H S_rr H^H = sum_q w_q G_q(f) [h_L h_L^H + h_R h_R^H + gamma (h_L h_R^H + h_R h_L^H)]

The measured matrix ``S_hat`` is Welch's estimate over the window's usable segments
(detectors.windows: Hann, 8 s; every second bin, so that the bins used are nearly independent)
with ``K`` equivalent independent segments (:func:`segments_dof`); its negative log-likelihood
(complex Wishart) is

    L(theta) = K sum_f [log det S(f) + tr(S(f)^-1 S_hat(f))]

    dL/dtheta_k = K sum_f tr(S^-1 dS_k S^-1 (S - S_hat)),   F_kl = K sum_f tr(S^-1 dS_k S^-1 dS_l)

Each segment is then tested against the window's fit by Rao's score statistic
(:func:`segment_scores`, about chi^2 with up to 11 degrees of freedom for a segment the model
explains); while one exceeds :data:`MAX_SEGMENT_SCORE` the worst is left out and the rest
refitted. Potholes on the far track, joints and rattles that pass the windows' kurtosis and
crest checks otherwise pulled the tyre's stiffness of a healthy car 30-40 % low in one window
(on the second simulator, tests/support: a false alarm in 16 healthy hours, and the fattest
tails of k_t's scatter).

**A window's tails.** Each usable result also carries its last 2-5 segments fitted alone
(:func:`tail_fits`: two Fisher-scoring steps from the window's optimum, on the tail's own
periodograms, speeds and equivalent segments), for the decision's onset tests
(detectors.decision): a fault that starts inside a window shows in its tail as it does in the
next window, where the window's own estimate holds only part of it.

**The segments' own scatter.** ``F^-1`` is theta's covariance if the model explains the window.
Where it does not (a transient the segment test lets through, a change of road, speed or tyre
inside the window that one fitted spectrum cannot follow), the segments pull the fit apart, and
how far they disagree measures the error the window actually carries: Huber's sandwich with the
segments as clusters (:func:`sandwich_covariance`), ``V = F^-1 B F^-1`` with B the variance of
the window's gradient estimated from the segments' own gradients (corrected for their overlap).
On windows that follow the model V scatters about ``F^-1`` (mean ratio 1 within its standard
error, tests/detectors). On three of the second simulator's healthy development drives (233
windows) the five windows whose single-fault k_t lay beyond 4.5 of its stated stds, two false
alarms' among them, had ratios of k_t's sandwich variance to its stated one of 4.9-13.7, most
with only two or three segments left, where the median window's is 1.0 (8 % above 3; 1 % of
windows that follow the model). Each result
carries V carried to the monitored vector (``segment_covariance``), and the decisions widen a
window's std by its excess along the quantity they test (CornerIdentification.misfit_variance,
detectors.decision).

``theta`` (:class:`Theta`): log ratios of the corner's tyre stiffness ``k_t``, damper ``c`` and
spring ``k`` to the profile, log of the sprung-mass ratio (payload, at the CG), and the
nuisance parameters log road level ``G_d(n0)`` (m^3), waviness ``w``, log DTPS gain ``g_p``
(kPa/m) and the two parameters of the left/right coherency ``gamma(n)`` (:func:`coherence`):
the detection hinges neither on the road, nor on ``g_p``, nor on how alike the two tracks are
(a coherency fixed at model.roads' would read tracks more alike than assumed as a stiffer tyre,
by 30 % at a tenfold cutoff), nor on the sensors' noise: the two white-noise densities are fitted
as ratios to the specification's (model.sensors.SensorNoise). The contact patch's length is
held at model.sensors' 0.2 m: fitted in every window it removed a speed-dependent bias (a point
contact at 25 km/h read the tyre 8 % stiffer) but traded with k_t on a car whose profile is
misspecified, drifting along that ridge from window to window (README, "Evidence on data the
detectors were not tuned to"). ``L`` plus weak priors on the
coherency and the noise (:data:`NUISANCE_PRIOR`) is minimised by a trust-region Newton method
with the Fisher information as Hessian (Fisher scoring) until the Newton decrement is below
:data:`NEWTON_DECREMENT_TOL`; dS from central differences of the corner's responses
(:func:`model.frf.corner_response`, batched over the parameter sets); the covariance of theta is
``F^-1`` at the optimum. Modal peaks (frequency, damping ratio, FRF amplitude) of the fitted
corner follow by the delta method.

**Speed from the data** (a car without a speed channel, ``Window.speed_estimated``). The
window's one speed v is fitted with theta, log v (km/h) as the last entry of the fitted vector
(:data:`LOG_SPEED`; dS/dlog v by central differences of the road's terms, the FRF does not
depend on v), at a corner with both nodes. For a pure power-law road speed and road level are
degenerate, ``G(f/v)/v = v^(w-1) G_0 f^-w`` (the waviness is seen without the speed, as the
slope in frequency), and so are speed and the coherency's scale (gamma is a function of f/v,
its scale fitted); what tells the speed is the wheelbase delay ``e^{-j 2 pi f L / v}``, through
the cross-spectrum's phase between the DTPS (the front wheel's own input) and the body's
acceleration (the front and the delayed rear inputs), and the contact patch's filtering. That
profile likelihood is jagged (the delay's phase wraps every ``v / L`` Hz), with basins a few
percent wide, hence:

1. a reference theta: the warm start at the previous window's speed, or a fit at
   :data:`REFERENCE_SPEED_KMH` without one;
2. a coarse search (:func:`speed_profile`): the likelihood at the reference's parameters, the
   road level and g_p matched at each speed and the coherency's scale moved with it, on a grid
   even in the delay L/v (:func:`speed_grid_kmh`: a sixth of a cycle at the band's top);
3. a fit of theta and log v from each of its :data:`SPEED_STARTS` lowest local minima, repeated
   once about the best where it ended far from the reference's speed; the best fit is kept.

The window is ``no_speed`` where the fitted speed's std exceeds :data:`MAX_LOG_SPEED_STD`, where
a fit that ended at another speed (more than three stds away) is within
:data:`SPEED_AMBIGUITY_NLL` of the best (two speeds explain the window alike: 7-25 % of the
windows of the project simulator's test drives, most at steady 50-125 km/h), or above
140 km/h; ``too_slow`` below 12 km/h. The speed's std is the
inverse Fisher information's (the profile likelihood's curvature, in the quadratic
approximation) with :data:`SPEED_ALLOWANCE` (1 %) added in quadrature: the estimates scatter
about the truth by up to about 1 % more than their statistical std at 14-20 km/h, where that std
is 0.2-0.3 % (the Welch estimate's taper smooths the delay's ripple, whose period is then
about 1 Hz).

The fault parameters' covariance is **marginal** over the speed: the block of theta in the
inverse Fisher information of theta and log v together (with the allowance carried through
their covariance with log v). In the quadratic approximation this is also the profile
likelihood's curvature in theta; it is preferred to the covariance at a known speed because the
speed is estimated from the same window and its error moves k_t through their correlation
in the fit: a decision must count it. The basins' jaggedness is why the
refusal rules above come first: the quadratic approximation holds within the basin found.

Cost (``ridewatch bench detectors`` measures a car with a speed channel, which never runs this): a
window whose speed is fitted costs about six fits instead of one, about 0.13 CPU s per corner
without a warm start (the coarse search's 140 speeds 0.03 s of it; fewer fits with a warm start,
which stands for the reference fit): 14 CPU s per vehicle-hour (version 12, before the tails' four
evaluations a window) for one instrumented corner on the bench's drive, against about 4 with a
speed channel (one core, on a shared machine).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple, TypedDict

import numpy as np
import scipy.optimize
import scipy.signal
import scipy.stats

from model.frf import ROAD_INPUTS, corner_response
from model.modal import BODY_MODES, modes
from model.parameters import VehicleParameters, scale_parameters
from model.roads import ISO8608_N0_CPM, KMH_TO_MS
from model.sensors import CONTACT_PATCH_M, SensorNoise, envelopment_gain

from .vocabulary import FAULT_PARAMETERS, PARAMETER_NAMES, RATIO_COLUMNS, SPRUNG_MASS_RATIO
from .windows import MIN_SEGMENTS, MIN_SPEED_KMH, SEGMENT_S, SENSORS, Window


class Theta(IntEnum):
    """Index of each fitted quantity in theta (module docstring)."""

    LOG_TYRE_STIFFNESS_RATIO = 0
    LOG_DAMPER_RATIO = 1
    LOG_SPRING_RATIO = 2
    LOG_SPRUNG_MASS_RATIO = 3
    LOG_ROAD_GD_N0_M3 = 4
    WAVINESS = 5
    LOG_DTPS_GAIN_KPA_PER_M = 6
    COHERENCE_ETA_N0 = 7
    COHERENCE_SLOPE = 8
    LOG_ACCELEROMETER_NOISE_RATIO = 9
    LOG_DTPS_NOISE_RATIO = 10


THETA_NAMES = tuple(name.lower() for name in Theta.__members__)


def ratio_index(name: str) -> Theta:
    """theta's entry of a ratio's log: ``"tyre_stiffness"``, ``"damper"``, ``"spring"``
    (the vocabulary's parameters) or ``"sprung_mass"``."""
    return Theta[f"LOG_{name.upper()}_RATIO"]


#: (model symbol, theta index) of each fault parameter, and m_s's index: what
#: :func:`corner_parameters` and :func:`_responses` scale, looked up once (they run in the
#: fit's inner loop).
_CORNER_SCALED = tuple((p.symbol, int(ratio_index(p.name))) for p in FAULT_PARAMETERS)
_SPRUNG_MASS = int(Theta.LOG_SPRUNG_MASS_RATIO)

#: The vehicle's own quantities come first: theta[:N_PHYSICAL] scales the profile.
N_PHYSICAL = int(Theta.LOG_ROAD_GD_N0_M3)
#: Weak Gaussian priors (mean, std), wide enough to let the data decide and keeping the Fisher
#: matrix invertible on a window that barely sees a parameter: on the coherency's parameters
#: (:func:`coherence`) centred on model.roads' default ``exp(-n / 0.1 cpm)`` (eta 0, slope 1;
#: std 2: gamma at n0 from 0.001 to 0.9992 within one std), and on the log ratios of the
#: sensors' noise densities to the specification's (std 1.5: a factor 4.5 either way). Noise
#: held at the specification's read a node 2x noisier on a smooth road at 30 km/h as a tyre
#: 20 % softer (the extra white noise flattens the wheel-hop peak).
NUISANCE_PRIOR: dict[int, tuple[float, float]] = {
    Theta.COHERENCE_ETA_N0: (0.0, 2.0), Theta.COHERENCE_SLOPE: (1.0, 2.0),
    Theta.LOG_ACCELEROMETER_NOISE_RATIO: (0.0, 1.5), Theta.LOG_DTPS_NOISE_RATIO: (0.0, 1.5)}
#: A segment whose score statistic against its window's fit exceeds this is left out and the
#: window refitted (:func:`segment_scores`): at theta's 11 degrees of freedom (12 where the
#: speed is fitted too).
def max_segment_score(n_fitted: int) -> float:
    """The chi^2 quantile of 1e-6 at ``n_fitted`` degrees of freedom, which a segment that
    follows the model passes but for one in a million (:func:`segment_scores`)."""
    return float(scipy.stats.chi2.isf(1e-6, n_fitted))


MAX_SEGMENT_SCORE = max_segment_score(len(Theta))
#: Where a window's speed is fitted (a car without a speed channel), log v (v in km/h) follows
#: theta's quantities at this index of the fitted vector.
LOG_SPEED = len(Theta)
#: The speeds a window's speed is searched in, km/h (:func:`speed_profile`): from the lowest the
#: identification uses (windows.MIN_SPEED_KMH) to motorway speeds; the coarse grid's spacing
#: (:func:`speed_grid_kmh`); how many of its local minima a fit of log v starts from; the speed
#: of the reference fit of a window without a warm start (module docstring).
SPEED_SEARCH_KMH = (MIN_SPEED_KMH, 140.0)
SPEED_GRID_PER_CYCLE = 6
SPEED_STARTS = 3
REFERENCE_SPEED_KMH = 50.0
#: A search whose best fit ends more than this (in log v) from its reference's speed is repeated
#: about that fit: the reference's parameters, fitted at a speed that far off, bend the profile.
SPEED_REFERENCE_SHIFT = 0.1
#: Weak prior on a fitted log v (mean, std): the search range's geometric centre and half its
#: log width (38-41 km/h, a factor 3.4 either way), so that the Fisher matrix stays invertible
#: where the speed wanders off (its delay's derivative vanishes at very high speeds); at the
#: data's 0.5-2 % it moves the estimate by under 1e-4 of its std.
SPEED_PRIOR = (float(np.mean(np.log(SPEED_SEARCH_KMH))),
               float(np.log(SPEED_SEARCH_KMH[1] / SPEED_SEARCH_KMH[0]) / 2))
#: Allowance for the speed's error beyond its statistical std (log v, added in quadrature; module
#: docstring).
SPEED_ALLOWANCE = 0.01
#: Where another speed's fit is within this of the best one's negative log-likelihood (odds of
#: 100:1), the window's speed is ambiguous (reason ``no_speed``).
SPEED_AMBIGUITY_NLL = float(np.log(100.0))
#: A fitted speed whose std (of log v) exceeds this is not determined (reason ``no_speed``): the
#: quadratic approximation behind it, and behind the speed's share of the fault parameters'
#: covariance, holds only well inside the likelihood's basin, which the wheelbase delay's
#: phase wraps limit to a few percent (module docstring).
MAX_LOG_SPEED_STD = 0.05
#: Prior std that holds a parameter no node of the corner sees at its start (CornerModel.held).
HELD_STD = 1e-3
#: Band of the fit, Hz: above the accelerometer's low-frequency noise, through the wheel hop.
BAND_HZ = (0.5, 20.0)
#: Speed quantiles over which S_rr is averaged.
SPEED_QUANTILES = (0.1, 0.3, 0.5, 0.7, 0.9)
Z95 = 1.959963984540054
#: The fit stops, converged, once the Newton decrement g^T F^-1 g is below this: the optimum is
#: then within about its square root, 0.03 standard deviations, of the estimate.
NEWTON_DECREMENT_TOL = 1e-3
_FD_STEP = 1e-4
_MAX_LOG_RATIO = np.log(3.0)


@dataclass(frozen=True, eq=False)
class Spectra:
    """Welch cross-spectral matrix of [acceleration, pressure] at one corner.

    ``S_hat`` (n_f, 2, 2) complex, one-sided, ``S_hat[f, i, j] = E[Y_i Y_j^*]``
    (units (m/s^2)^2/Hz, kPa^2/Hz, m/s^2 kPa/Hz); ``dof``: equivalent independent segments K.
    """

    f_hz: np.ndarray
    S_hat: np.ndarray
    dof: float
    speeds_kmh: np.ndarray  #: (n_q,) speed quantiles of the window
    duration_s: float
    #: (K, n_f, 2, 2) each segment's periodogram (S_hat is their mean).
    S_segments: np.ndarray
    #: (K,) each segment's first sample in its window, in time order, at ``rate_hz``.
    segment_starts: np.ndarray
    rate_hz: float


def segments_dof(starts: np.ndarray, window: np.ndarray) -> float:
    """Equivalent independent segments of an average of periodograms of segments starting at
    ``starts`` (samples) with taper ``window`` (Welch 1967, for any set of segments):

    K_eff = K^2 / sum_{i,j} rho(|s_i - s_j|),  rho(l) = (sum_n w[n] w[n + l])^2 / (sum w^2)^2

    (rho(0) = 1; 0 for segments that do not overlap). K contiguous segments at hop s give
    Welch's ``K / (1 + 2 sum_j (1 - j/K) rho(j s))``.
    """
    lags = np.abs(np.subtract.outer(starts, starts)).ravel()
    overlap = np.array([window[: window.size - lag] @ window[lag:] if lag < window.size else 0.0
                        for lag in lags])
    return float(starts.size**2 / np.sum(overlap**2 / (window @ window) ** 2))


def measured_spectra(y: np.ndarray, rate_hz: float, speed_kmh: np.ndarray | None, segment_starts,
                     band_hz: tuple[float, float] = BAND_HZ) -> Spectra:
    """Cross-spectra of a corner's channels ``y`` (r, n) at ``rate_hz`` (its accelerometer and
    DTPS, in that order, or either alone): the mean of the Hann-tapered periodograms of the
    ``SEGMENT_S`` segments that start at ``segment_starts`` (Welch's estimate over the segments
    the window uses), every second bin in the band.

    ``speed_kmh`` (n,): the speed at ``rate_hz``; the speed quantiles of the segments' samples,
    each weighted by its taper's w^2 (its share of the periodogram's expectation), stand for
    the speeds at which the road excited them. None: the speed is unknown (no speed channel:
    the fit estimates it) and ``speeds_kmh`` is empty.
    """
    starts = np.asarray(segment_starts, int)
    f_hz, segments = _segment_periodograms(y, rate_hz, starts, band_hz)
    return _welch_spectra(f_hz, segments, rate_hz, speed_kmh, starts)


def _segment_periodograms(y: np.ndarray, rate_hz: float, starts: np.ndarray,
                          band_hz: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """(f_hz (n_f,), (K, n_f, r, r)): the Hann-tapered periodogram of each segment of ``y``
    (r, n) that starts at ``starts`` (K,), every second bin in the band
    (:func:`measured_spectra`); a segment's does not depend on the others', and a subset of
    them (contiguous, as all are) averages to the bit as they would measured again."""
    y = np.atleast_2d(y)
    n_seg = int(round(SEGMENT_S * rate_hz))
    pieces = np.stack([y[:, i:i + n_seg] for i in starts], axis=1)  # (r, K, n_seg)
    f, P = scipy.signal.csd(pieces[None], pieces[:, None], fs=rate_hz, window="hann",
                            nperseg=n_seg, noverlap=0, detrend="constant", axis=-1)
    # P[i, j, k] = conj(Y_j) Y_i of segment k: E[P[i, j]] = E[Y_i Y_j^*]
    pick = (f >= band_hz[0]) & (f <= band_hz[1])
    pick &= (np.arange(f.size) % 2) == 0
    return f[pick], np.ascontiguousarray(np.moveaxis(P[..., pick], (2, 3), (0, 1)))


def _welch_spectra(f_hz: np.ndarray, segments: np.ndarray, rate_hz: float,
                   speed_kmh: np.ndarray | None, starts: np.ndarray) -> Spectra:
    """The :class:`Spectra` of the periodograms ``segments`` (K, n_f, r, r) of the segments that
    start at ``starts`` (K,): their mean, equivalent segments and speed quantiles
    (:func:`measured_spectra`)."""
    n_seg = int(round(SEGMENT_S * rate_hz))
    taper = scipy.signal.get_window("hann", n_seg)
    speeds = np.array([]) if speed_kmh is None else np.quantile(
        np.stack([speed_kmh[i:i + n_seg] for i in starts]).ravel(), SPEED_QUANTILES,
        weights=np.tile(taper**2, starts.size), method="inverted_cdf")
    return Spectra(f_hz=f_hz, S_hat=segments.mean(axis=0), S_segments=segments,
                   dof=segments_dof(starts, taper), speeds_kmh=speeds,
                   duration_s=starts.size * SEGMENT_S, segment_starts=starts,
                   rate_hz=rate_hz)


def corner_parameters(params: VehicleParameters, position: str,
                      theta_physical) -> VehicleParameters:
    """``params`` with the fault parameters (k_t, c, k) of ``position`` and m_s scaled by
    exp(theta[:4])."""
    r = np.exp(np.asarray(theta_physical, float)).tolist()
    scales: dict = {symbol: {position: r[k]} for symbol, k in _CORNER_SCALED}
    scales["m_s"] = r[_SPRUNG_MASS]
    return scale_parameters(params, scales)


#: What a corner's nodes see (:data:`~detectors.windows.SENSORS` order): its body acceleration
#: (accelerometer) and its tyre deflection (the DTPS, times g_p).
CORNER_QUANTITIES = ("body_acceleration", "tyre_deflection")


@dataclass(frozen=True)
class CornerModel:
    """What the fit assumes about a corner: vehicle profile, position, sensors, contact patch."""

    params: VehicleParameters
    position: str
    noise: SensorNoise = SensorNoise()
    contact_patch_m: float = CONTACT_PATCH_M
    #: The corner's nodes (windows.SENSORS, in that order): both, or either alone.
    sensors: tuple[str, ...] = SENSORS

    @property
    def rows(self) -> list[int]:
        """Rows (and columns) of the two-channel spectral matrix that the corner's nodes see."""
        return [SENSORS.index(sensor) for sensor in self.sensors]

    @property
    def held(self) -> tuple[Theta, ...]:
        """Parameters no node of the corner sees, held at their starting values
        (:data:`HELD_STD`): without a DTPS its gain and noise; without an accelerometer its
        noise and the DTPS gain (then one with the road level: the DTPS sees g_p^2 G_d)."""
        held = []
        if "accelerometer" not in self.sensors:
            held += [Theta.LOG_ACCELEROMETER_NOISE_RATIO, Theta.LOG_DTPS_GAIN_KPA_PER_M]
        if "tyre_pressure" not in self.sensors:
            held += [Theta.LOG_DTPS_GAIN_KPA_PER_M, Theta.LOG_DTPS_NOISE_RATIO]
        return tuple(dict.fromkeys(held))


def _responses(model: CornerModel, theta_physical: np.ndarray, f_hz: np.ndarray) -> np.ndarray:
    """H (n_sets, n_f, 2, 4) for theta_physical (n_sets, 4): the response of the corner's
    :data:`CORNER_QUANTITIES` to z_r1..z_r4 of :func:`corner_parameters` at each set
    (:func:`model.frf.corner_response`, batched over sets and frequencies)."""
    r = np.exp(np.asarray(theta_physical, float))
    ratios = {symbol: r[:, k] for symbol, k in _CORNER_SCALED}
    ratios["m_s"] = r[:, _SPRUNG_MASS]
    return corner_response(model.params, model.position, f_hz, CORNER_QUANTITIES, ROAD_INPUTS,
                           ratios=ratios).H


@dataclass(frozen=True, eq=False)
class _RoadTerms:
    """Per speed quantile q: a_q(f) = w_q G_q(f)/G_d(n0) (unit road, w = 0), log(n/n0), delay."""

    unit_psd: np.ndarray  #: (n_q, n_f) s/m * sinc^2 / n_q, for G_d(n0) = 1 and w = 0
    log_n: np.ndarray  #: (n_q, n_f) log(n / n0)
    delay: np.ndarray  #: (n_q, n_f) complex e^{-j 2 pi f L / v}


def _road_terms(model: CornerModel, f_hz: np.ndarray, speeds_kmh) -> _RoadTerms:
    """The road's terms at ``f_hz`` (n_f,) for the speed quantiles ``speeds_kmh`` (n_q,)."""
    v = np.asarray(speeds_kmh, float)[:, None] * KMH_TO_MS
    n = f_hz[None, :] / v
    unit = envelopment_gain(n, model.contact_patch_m) ** 2 / v / v.size
    return _RoadTerms(unit_psd=unit, log_n=np.log(n / ISO8608_N0_CPM),
                      delay=np.exp(-2j * np.pi * f_hz[None, :] * model.params.wheelbase_m / v))


def coherence(log_n: np.ndarray | float, eta_n0: float, slope: float) -> np.ndarray:
    """Left/right coherency gamma(n) = exp(-exp(eta_n0 + slope log(n/n0))) in (0, 1).

    A stretched exponential ``exp(-(n/n_c)^slope)``, ``eta_n0 = slope log(n0/n_c)``: model.roads'
    ``exp(-n/n_c)`` is slope 1; slope -> 0 tends to a constant coherency (tracks that share a
    fraction of their profile at every wavelength); eta -> -inf identical, +inf independent
    tracks. ``dgamma/deta = -gamma exp(eta)``, eta = eta_n0 + slope log(n/n0).
    """
    return np.exp(-_coherence_exponent(log_n, eta_n0, slope))


def coherence_at_n0(eta_n0: Estimate) -> Estimate:
    """gamma(n0) = exp(-e^eta) from the fitted eta_n0: its std by the delta method,
    ``|dgamma/deta| = gamma e^eta`` (finite, 0 where gamma underflows: independent tracks; the
    form ``|gamma log gamma|`` is 0 * inf there), its 95 % interval eta's mapped (gamma falls
    as eta rises)."""
    gamma = float(coherence(0.0, eta_n0.value, 0.0))
    return Estimate(gamma, float(gamma * _coherence_exponent(0.0, eta_n0.value, 0.0) * eta_n0.std),
                    float(coherence(0.0, eta_n0.ci_high, 0.0)),
                    float(coherence(0.0, eta_n0.ci_low, 0.0)))


def _coherence_exponent(log_n: np.ndarray | float, eta_n0: float, slope: float) -> np.ndarray:
    """exp(eta) = -log(gamma), eta capped at 50 (gamma = exp(-e^50) is 0 in float64)."""
    return np.exp(np.minimum(eta_n0 + slope * log_n, 50.0))


@dataclass(frozen=True, eq=False)
class _TrackProducts:
    """What the tracks' outer products at every speed quantile are made of: with H's columns
    H_1..H_4 (the response to each wheel's road), ``h_L = H_1 + d H_3``, ``h_R = H_2 + d H_4``
    and |d| = 1 (the wheelbase delay), ``P_ab = H_a H_b^H``::

        h_L h_L^H + h_R h_R^H = same_0 + d same_1 + d* same_1^H
        h_L h_R^H + h_R h_L^H = cross_0 + d cross_1 + d* cross_1^H
        same_0 = P_11 + P_22 + P_33 + P_44,  same_1 = P_31 + P_42
        cross_0 = P_12 + P_21 + P_34 + P_43, cross_1 = P_32 + P_41

    so that a sum over the quantiles with real weights w_q takes sum_q w_q and sum_q w_q d_q
    alone (:meth:`weighted`), and no product per quantile. ``P`` (4, ..., n_f, 2, 2): same_0,
    same_1, cross_0, cross_1.
    """

    P: np.ndarray

    def at_set(self, k: int) -> _TrackProducts:
        """The products of the k-th of H's leading sets."""
        return _TrackProducts(self.P[:, k])

    def weighted(self, w_same: np.ndarray | None, w_cross: np.ndarray,
                 delay: np.ndarray) -> np.ndarray:
        """sum_q w_same_q (h_L h_L^H + h_R h_R^H)_q + w_cross_q (h_L h_R^H + h_R h_L^H)_q,
        (..., n_f, 2, 2), for real weights (n_q, n_f) (None: 0) and delays d_q (n_q, n_f)."""
        same = 0.0 if w_same is None else _plus_weighted_pair(0.0, w_same, self.P[:2], delay)
        return _plus_weighted_pair(same, w_cross, self.P[2:], delay)


def _plus_weighted_pair(out: np.ndarray | float, w: np.ndarray, pair: np.ndarray,
                        delay: np.ndarray) -> np.ndarray:
    """``out`` + sum_q w_q (zero + d_q one + (d_q one)^H) of one pair of :class:`_TrackProducts`
    (same or cross: ``pair`` (2, ..., n_f, 2, 2)), real weights and delays (n_q, n_f). Summed
    left to right from ``out``: the rounding that the detectors' pinned results have."""
    zero, one = pair
    w_0, w_1 = w.sum(axis=0)[:, None, None], (w * delay).sum(axis=0)[:, None, None]
    return out + w_0 * zero + w_1 * one + np.conj(w_1 * np.swapaxes(one, -1, -2))


def _track_products(H: np.ndarray) -> _TrackProducts:
    """:class:`_TrackProducts` of H (..., n_f, 2, 4)."""
    P = lambda a, b: H[..., :, a, None] * np.conj(H[..., None, :, b])  # noqa: E731
    cross = P(0, 1) + P(2, 3)
    return _TrackProducts(np.stack([P(0, 0) + P(1, 1) + P(2, 2) + P(3, 3), P(2, 0) + P(3, 1),
                                    cross + np.conj(np.swapaxes(cross, -1, -2)),
                                    P(2, 1) + P(3, 0)]))


@dataclass(frozen=True, eq=False)
class _RoadResponse:
    """The corner's response to the road, ``R = G_d D_g sum_q a_q [same_q + gamma_q cross_q] D_g``
    (same_q and cross_q the tracks' outer products at quantile q, :class:`_TrackProducts`), and
    its parts: a_q = unit_psd_q (n/n0)^-w (n_q, n_f), gamma (n_q, n_f), ``scale`` (2, 2) =
    G_d D_g 1 1^T D_g, the road's ``terms``."""

    products: _TrackProducts
    terms: _RoadTerms
    a: np.ndarray
    gamma: np.ndarray
    scale: np.ndarray

    @property
    def R(self) -> np.ndarray:
        """(..., n_f, 2, 2)."""
        return self.products.weighted(self.a, self.a * self.gamma, self.terms.delay) * self.scale


def _road_response(products: _TrackProducts, terms: _RoadTerms,
                   theta: np.ndarray) -> _RoadResponse:
    """:class:`_RoadResponse` of the response's ``products`` on the road of ``terms`` at theta's
    road level, waviness, coherency and g_p."""
    g = np.exp(theta[Theta.LOG_DTPS_GAIN_KPA_PER_M])
    Dg = np.array([1.0, -g])
    scale = np.exp(theta[Theta.LOG_ROAD_GD_N0_M3]) * Dg[:, None] * Dg[None, :]
    a = terms.unit_psd * np.exp(-theta[Theta.WAVINESS] * terms.log_n)
    gamma = coherence(terms.log_n, theta[Theta.COHERENCE_ETA_N0], theta[Theta.COHERENCE_SLOPE])
    return _RoadResponse(products, terms, a, gamma, scale)


def _spectra_and_derivatives(model: CornerModel, theta: np.ndarray, spectra: Spectra,
                             terms: _RoadTerms | None) -> tuple[np.ndarray, np.ndarray]:
    """S (n_f, r, r) and dS/dtheta (n_theta, n_f, r, r) at theta (n_theta,), r the corner's
    channels (model.rows of the two-channel matrix).

    With a_q = unit_psd_q (n/n0)^-w: dS/dlog G_d = R, dS/dw = R with a_q -> -a_q log(n/n0),
    dS/dlog g_p = P R + R P (P = diag(0, 1)), dS/dlog noise ratio = 2 n^2 on its channel,
    dS/deta_n0 = -sum_q a_q gamma e^eta cross_q
    and dS/d slope the same times log(n/n0); the physical ones by central differences.
    ``terms``: the road's at the window's measured speeds; None where the speed is fitted
    (:data:`LOG_SPEED`): theta then ends with log v (km/h) and dS/dlog v comes from central
    differences of the road's terms (H does not depend on v).
    """
    steps = np.vstack([np.zeros(N_PHYSICAL), _FD_STEP * np.eye(N_PHYSICAL),
                       -_FD_STEP * np.eye(N_PHYSICAL)])
    H = _responses(model, theta[:N_PHYSICAL] + steps, spectra.f_hz)  # (9, n_f, 2, 4)
    speed_fitted = terms is None
    if terms is None:
        terms = _road_terms(model, spectra.f_hz, np.exp(theta[LOG_SPEED:]))
    road = _road_response(_track_products(H), terms, theta)
    at_theta, a, gamma, scale = road.products.at_set(0), road.a, road.gamma, road.scale
    R = road.R  # (9, n_f, 2, 2)
    noise = _noise_psd(model, theta)
    S = R[0] + np.diag(noise)
    dS = np.empty((theta.size,) + S.shape, dtype=complex)
    dS[:N_PHYSICAL] = (R[1:1 + N_PHYSICAL] - R[1 + N_PHYSICAL:]) / (2 * _FD_STEP)
    dS[Theta.LOG_ROAD_GD_N0_M3] = R[0]
    dS[Theta.WAVINESS] = at_theta.weighted(-a * terms.log_n, -a * gamma * terms.log_n,
                                           terms.delay) * scale
    P = np.diag([0.0, 1.0])
    dS[Theta.LOG_DTPS_GAIN_KPA_PER_M] = P @ R[0] + R[0] @ P
    d_gamma = -a * gamma * _coherence_exponent(terms.log_n, theta[Theta.COHERENCE_ETA_N0],
                                               theta[Theta.COHERENCE_SLOPE])
    dS[Theta.COHERENCE_ETA_N0] = at_theta.weighted(None, d_gamma, terms.delay) * scale
    dS[Theta.COHERENCE_SLOPE] = at_theta.weighted(None, d_gamma * terms.log_n, terms.delay) * scale
    for k, channel in ((Theta.LOG_ACCELEROMETER_NOISE_RATIO, 0), (Theta.LOG_DTPS_NOISE_RATIO, 1)):
        dS[k] = 0.0
        dS[k, :, channel, channel] = 2.0 * noise[channel]
    if speed_fitted:
        up, down = (_road_response(at_theta, _road_terms(model, spectra.f_hz,
                                                         np.exp(theta[LOG_SPEED:] + step)), theta).R
                    for step in (_FD_STEP, -_FD_STEP))
        dS[LOG_SPEED] = (up - down) / (2 * _FD_STEP)
    rows = model.rows
    return S[:, rows][:, :, rows], dS[:, :, rows][:, :, :, rows]


def _noise_psd(model: CornerModel, theta: np.ndarray) -> np.ndarray:
    """(2,) noise PSDs, (m/s^2)^2/Hz and kPa^2/Hz: the specification's densities times the fitted
    ratios, n^2 = (ratio n_spec)^2, so that dS/dlog ratio = 2 n^2 on its channel."""
    spec = np.array([model.noise.accelerometer_ms2_rthz, model.noise.dtps_kpa_rthz])
    ratio = np.exp(theta[[Theta.LOG_ACCELEROMETER_NOISE_RATIO, Theta.LOG_DTPS_NOISE_RATIO]])
    return (ratio * spec) ** 2


def whittle_nll(S: np.ndarray, S_hat: np.ndarray, dof: float) -> np.ndarray:
    """K sum_f [log det S + tr(S^-1 S_hat)] for S (..., n_f, 2, 2) -> (...,)."""
    _, logdet = np.linalg.slogdet(S)
    tr = np.real(np.trace(np.linalg.solve(S, S_hat), axis1=-2, axis2=-1))
    return dof * np.sum(logdet + tr, axis=-1)


def model_spectrum(model: CornerModel, theta: np.ndarray, spectra: Spectra) -> np.ndarray:
    """S(f; theta) (n_f, r, r) at the frequencies and speeds of ``spectra``: the spectrum the fit
    compares with ``spectra.S_hat`` (module docstring), for a caller that shows the two; a theta
    that ends with log v (:data:`LOG_SPEED`, a window whose speed was fitted) sets the speed."""
    theta = np.asarray(theta, float)
    speeds_kmh = np.exp(theta[LOG_SPEED:]) if theta.size > len(Theta) else spectra.speeds_kmh
    products = _track_products(_responses(model, theta[None, :N_PHYSICAL], spectra.f_hz)[0])
    return _spectrum(model, products, _road_terms(model, spectra.f_hz, speeds_kmh), theta)


def _spectrum(model: CornerModel, products: _TrackProducts, terms: _RoadTerms,
              theta: np.ndarray) -> np.ndarray:
    """S(f; theta) (n_f, r, r) of the corner's response (its :class:`_TrackProducts`) at theta
    on the road of ``terms``, without its derivatives (:func:`_spectra_and_derivatives`)."""
    S = _road_response(products, terms, theta).R + np.diag(_noise_psd(model, theta))
    return S[:, model.rows][:, :, model.rows]


def segment_gradients(S: np.ndarray, A: np.ndarray, S_segments: np.ndarray) -> np.ndarray:
    """Each segment's gradient of the Whittle likelihood at the window's fit, (K, n_theta):

        g_j = sum_f Re tr(S^-1 dS S^-1 (S - I_j(f)))

    (the window's gradient is ``K_eff`` times their mean). ``S`` (n_f, 2, 2) the fitted
    spectrum, ``A`` (n_theta, n_f, 2, 2) = S^-1 dS/dtheta_k, ``S_segments`` (K, n_f, 2, 2) the
    periodograms I_j. A segment that follows the fitted spectrum has gradient covariance
    F_1 = F / K_eff, one periodogram's information.
    """
    resid = np.linalg.solve(S, S - S_segments)  # (K, n_f, 2, 2): S^-1 (S - I_j)
    return np.real(np.einsum("kfij,sfji->sk", A, resid))


def segment_scores(gradients: np.ndarray, dof: float, covariance: np.ndarray) -> np.ndarray:
    """Rao's score statistic of each segment against the window's fit, (K,):
    ``T_j = K_eff g_j^T F^-1 g_j`` (:func:`segment_gradients`; ``F^-1`` the fit's
    ``covariance``, K_eff = ``dof``), about chi^2 with one degree of freedom per parameter the
    data determine (at most ``len(Theta)``) for a segment that follows the fitted spectrum. A
    pothole, a joint or a burst of noise that the kurtosis and crest checks let through lifts one
    or two segments' T_j many times over (the fitted spectrum cannot explain them) while their
    periodograms pull the window's k_t by several of its standard deviations."""
    return dof * np.einsum("sk,kl,sl->s", gradients, covariance, gradients)


def sandwich_covariance(gradients: np.ndarray, dof: float, covariance: np.ndarray) -> np.ndarray:
    """theta's covariance as the scatter of the window's segments measures it (Huber's sandwich,
    the segments as clusters), (n_theta, n_theta):

        V = F^-1 B F^-1,   B = K_eff sum_j (g_j - g_bar)(g_j - g_bar)^T / (K (1 - 1 / K_eff))

    with g_j the segments' gradients (:func:`segment_gradients`) and ``F^-1`` the fit's
    ``covariance``. B estimates the variance of the window's gradient, ``K_eff F_1``, from the
    gradients themselves: overlapping segments' gradients correlate as their periodograms do, so
    that ``E sum_j (g_j - g_bar)(g_j - g_bar)^T = K (1 - 1 / K_eff) F_1`` (``Var g_bar = F_1 /
    K_eff``, :func:`segments_dof`). Where the model explains the window, V scatters about F^-1
    (less the priors' share, deterministic here) with about K - 1 degrees of freedom (the segments'
    gradients are nearly independent: :func:`misfit_limit`); where it does not
    (a transient the segment checks let through, a change of road or speed the fitted spectrum
    cannot follow), the segments disagree and V exceeds F^-1 in the directions they pull the fit.
    """
    k = gradients.shape[0]
    deviations = gradients - gradients.mean(axis=0)
    information = dof * deviations.T @ deviations / (k * (1.0 - 1.0 / dof))
    return covariance @ information @ covariance


#: The tails of a window that the decision's onset test joins to the next window
#: (detectors.decision): its last 2, 3, 4 and 5 segments used, at most the window's all but one
#: (from the last 12-24 s of a window of six).
TAIL_SEGMENTS = (2, 3, 4, 5)


@dataclass(frozen=True, eq=False)
class TailFit:
    """theta of a window's last ``segments`` segments alone (:func:`tail_fits`), its covariance
    and sandwich, the first of them starting at sample ``start_index`` of the window."""

    segments: int
    start_index: int
    theta: np.ndarray
    covariance: np.ndarray
    sandwich: np.ndarray


def tail_fits(model: CornerModel, fit: CornerFit, spectra: Spectra,
              speed_kmh: np.ndarray | None) -> tuple[TailFit, ...]:
    """The fit of each tail of the window's segments (:data:`TAIL_SEGMENTS`, the last j of the
    K the fit used, j < K) by two Fisher-scoring steps from the window's optimum theta. The
    first needs no new evaluation of the model:

        theta_1 = theta - F_1^-1 (K_T g_T + P (theta - mu)),   F_1 = (K_T / K) (F - P) + P

    with g_T the tail's mean segment gradient at theta (:func:`segment_gradients`, on the
    window's road terms), K_T and K the tail's and the window's equivalent segments
    (:func:`segments_dof`), F the window's information and P, mu the priors' precision and
    mean: the tail's information is the window's per equivalent segment times K_T, priors
    once. The second evaluates the tail's own objective at theta_1 (its own speeds,
    ``speed_kmh`` the window's at its rate, None where the fit fits it):
    ``theta_T = theta_1 - F_T^-1 grad_T``. One step from a start that an onset inside the
    window has put a few of the tail's stds away falls short (on the project simulator, drops
    of 20-50 % in the last 16 s: by up to 0.75 of the tail's std against the tail refitted);
    the second leaves an error of second order in the first's, and stays in the window's basin
    where a refit of two or three segments may run off along a nuisance parameter they barely
    see. The covariance is ``F_T^-1`` and the sandwich the tail's segments'
    (:func:`sandwich_covariance`), both at theta_1. A tail is left out where a step meets a
    singular information or ends non-finite or with a physical ratio beyond the windows'
    bound (identify_corner's refusals, which the window itself passed)."""
    taper = scipy.signal.get_window("hann", int(round(SEGMENT_S * spectra.rate_hz)))
    prior = np.diag(fit.priors.precision)
    prior_gradient = fit.priors.precision * (fit.theta - fit.priors.mean)
    data_information = np.linalg.inv(fit.covariance) - prior
    out = []
    for j in TAIL_SEGMENTS:
        if j >= fit.gradients.shape[0]:
            break
        starts = spectra.segment_starts[-j:]
        dof = segments_dof(starts, taper)
        tail = _welch_spectra(spectra.f_hz, spectra.S_segments[-j:], spectra.rate_hz, speed_kmh,
                              starts)
        terms = None if speed_kmh is None else _road_terms(model, tail.f_hz, tail.speeds_kmh)
        try:
            first = fit.theta - np.linalg.solve(dof / spectra.dof * data_information + prior,
                                                dof * fit.gradients[-j:].mean(axis=0)
                                                + prior_gradient)
            at_first = _evaluate(model, tail, terms, fit.priors, first)
            covariance = np.linalg.inv(at_first.fisher)
        except np.linalg.LinAlgError:
            continue
        theta = first - covariance @ at_first.grad
        if (not np.all(np.isfinite(theta)) or not np.all(np.diag(covariance) > 0)
                or np.any(np.abs(theta[:N_PHYSICAL]) > _MAX_LOG_RATIO)):
            continue
        gradients = segment_gradients(at_first.S, at_first.A, tail.S_segments)
        out.append(TailFit(segments=j, start_index=int(starts[0]), theta=theta,
                           covariance=covariance,
                           sandwich=sandwich_covariance(gradients, tail.dof, covariance)))
    return tuple(out)


@dataclass(frozen=True)
class Estimate:
    """A value with its standard deviation and 95 % confidence interval."""

    value: float
    std: float
    ci_low: float
    ci_high: float

    @classmethod
    def normal(cls, value: float, std: float) -> Estimate:
        return cls(float(value), float(std), float(value - Z95 * std), float(value + Z95 * std))

    @classmethod
    def log_normal(cls, log_value: float, log_std: float) -> Estimate:
        """exp of a normal log estimate: std by the delta method, CI exp(log +- 1.96 sd)."""
        v = float(np.exp(log_value))
        return cls(v, v * float(log_std), float(np.exp(log_value - Z95 * log_std)),
                   float(np.exp(log_value + Z95 * log_std)))


@dataclass(frozen=True)
class Peak:
    """A transfer-function peak at the corner: frequency (Hz), damping ratio, amplitude (m/m)."""

    frequency_hz: Estimate
    damping_ratio: Estimate
    amplitude: Estimate


#: Peaks of the corner's own-wheel FRFs: (output quantity, search band Hz, modal labels).
PEAKS = {
    "body": ("body_displacement", (0.3, 3.0), BODY_MODES),
    "wheel_hop": ("tyre_deflection", (3.0, BAND_HZ[1]), None),
}


def corner_peaks(params: VehicleParameters, position: str) -> dict[str, tuple[float, float, float]]:
    """(frequency_hz, damping_ratio, amplitude) of the body and wheel-hop peaks at ``position``.

    Frequency and amplitude: the maximum of |H| of body displacement (body) or tyre deflection
    (wheel hop) above the corner per metre of road under that wheel, on a 0.01 Hz grid refined
    by a parabola; damping ratio: that of the mode (model.modal; body modes for the body peak,
    wheel modes for the wheel hop) whose undamped frequency is nearest to the peak.
    """
    f = np.arange(0.3, BAND_HZ[1] + 0.015, 0.01)  # a bin past the top: the parabola needs it
    fr = corner_response(params, position, f, [q for q, _, _ in PEAKS.values()])
    mag = np.abs(fr.H[0, :, :, 0])
    all_modes = modes(params)
    out = {}
    for k, (name, (_, (lo, hi), labels)) in enumerate(PEAKS.items()):
        band = np.flatnonzero((f >= lo) & (f <= hi))
        j = band[np.argmax(mag[band, k])]
        y0, y1, y2 = mag[j - 1:j + 2, k]
        shift = 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)
        f_peak = f[j] + shift * (f[1] - f[0])
        amp = y1 - 0.25 * (y0 - y2) * shift
        cands = [m for m in all_modes
                 if (m.label in labels if labels else m.label not in BODY_MODES)]
        nearest = min(cands, key=lambda m: abs(m.natural_frequency_hz - f_peak))
        out[name] = (float(f_peak), nearest.damping_ratio, float(amp))
    return out


def misfit_variance(stated: np.ndarray, measured: np.ndarray, segments: int,
                    direction: np.ndarray) -> float:
    """How much more ``d^T v`` (v a monitored vector, d = ``direction``) scatters between the
    segments of a fit than its covariance ``stated`` says, where significantly more:
    ``d^T (V - C) d`` when the ratio ``r = d^T V d / d^T C d`` exceeds :func:`misfit_limit` of
    the ``segments`` used, else 0 (V = ``measured``, the segments' sandwich covariance)."""
    c = float(direction @ stated @ direction)
    v = float(direction @ measured @ direction)
    return v - c if v > misfit_limit(segments) * c else 0.0


@dataclass(frozen=True)
class SegmentTail:
    """A window's last ``segments`` segments alone (:func:`tail_fits`), from data time
    ``start_s``: the monitored vector (:data:`MONITORED`), its covariance and its sandwich
    covariance over those segments; the decision's onset test joins it to the next window."""

    start_s: float
    segments: int
    vector: tuple[float, ...]
    covariance: tuple[tuple[float, ...], ...]
    segment_covariance: tuple[tuple[float, ...], ...]

    @classmethod
    def of(cls, start_s: float, segments: int, theta: np.ndarray, cov: np.ndarray,
           sandwich: np.ndarray) -> SegmentTail:
        """The tail of theta, its covariance and sandwich (a fitted speed, last, dropped)."""
        T = MONITORED_FROM_THETA
        n = len(Theta)

        def rows(m: np.ndarray) -> tuple[tuple[float, ...], ...]:
            return tuple(tuple(map(float, r)) for r in T @ m[:n, :n] @ T.T)

        return cls(start_s=float(start_s), segments=segments,
                   vector=tuple(map(float, T @ theta[:n])), covariance=rows(cov),
                   segment_covariance=rows(sandwich))

    def monitored(self) -> tuple[np.ndarray, np.ndarray]:
        """(v, its covariance), as :meth:`CornerIdentification.monitored`."""
        return np.asarray(self.vector), np.asarray(self.covariance)

    def misfit_variance(self, direction: np.ndarray) -> float:
        """:func:`misfit_variance` along ``direction`` of the monitored vector."""
        return misfit_variance(self.monitored()[1], np.asarray(self.segment_covariance),
                               self.segments, direction)


@dataclass(frozen=True)
class CornerIdentification:
    """The result of one window at one corner (all fields JSON-serialisable via to_dict).

    ``theta`` / ``covariance``: the fitted vector of :data:`THETA_NAMES` and its covariance
    (inverse Fisher information); the named estimates derive from them. Unusable windows carry
    ``usable=False`` and a ``reason`` and no estimates. ``ride``: the window's ride metrics at
    the corner (:func:`detectors.ride.corner_ride_metrics`, filled by the pipeline).
    """

    position: str
    start_s: float
    end_s: float
    usable: bool
    reason: str
    mean_speed_kmh: float | None = None
    theta: tuple[float, ...] | None = None
    covariance: tuple[tuple[float, ...], ...] | None = None
    tyre_stiffness_ratio: Estimate | None = None
    damper_ratio: Estimate | None = None
    spring_ratio: Estimate | None = None
    sprung_mass_ratio: Estimate | None = None
    road_gd_n0_m3: Estimate | None = None
    waviness: Estimate | None = None
    dtps_gain_kpa_per_mm: Estimate | None = None
    track_coherence_n0: Estimate | None = None  #: left/right coherency at n0 = 0.1 cycles/m
    body: Peak | None = None
    wheel_hop: Peak | None = None
    neg_log_likelihood: float | None = None
    iterations: int = 0
    ride: Mapping[str, float] | None = None  #: ride metrics from the Kalman filter (detectors.ride)
    #: The fit's optimum before conditioning on a gain prior (None when there was none): where the
    #: next window's fit starts, so that a stream analysed in pieces fits as one pass does.
    fit_theta: tuple[float, ...] | None = None
    #: The window's speed fitted from the data (a car without a speed channel; module docstring),
    #: None where it was measured; ``mean_speed_kmh`` is then its value.
    speed_kmh: Estimate | None = None
    #: The monitored vector's covariance as the scatter of the window's segments measures it
    #: (:meth:`monitored`'s T V T^T, V theta's sandwich: :func:`sandwich_covariance`, through the
    #: gain prior's conditioning as ``covariance`` is); None in results stored before it.
    segment_covariance: tuple[tuple[float, ...], ...] | None = None
    #: How many of the window's segments the fit used (None in results stored before it).
    segments: int | None = None
    #: The window's last segments alone (:data:`TAIL_SEGMENTS`); None in results stored before
    #: detector version 13.
    tails: tuple[SegmentTail, ...] | None = None

    @property
    def warm_theta(self) -> np.ndarray:
        """Where the next window's fit starts: the unconditioned optimum."""
        return np.asarray(self.fit_theta if self.fit_theta is not None else self.theta)

    def monitored(self) -> tuple[np.ndarray, np.ndarray]:
        """(v, its covariance): v = T theta = [log k_t, c, k ratios, u] (:data:`MONITORED`,
        T = :data:`MONITORED_FROM_THETA`), T C T^T."""
        T = MONITORED_FROM_THETA
        return T @ np.asarray(self.theta), T @ np.asarray(self.covariance) @ T.T

    def misfit_variance(self, direction: np.ndarray) -> float:
        """:func:`misfit_variance` along ``direction`` of the monitored vector, the
        :attr:`segment_covariance` against :meth:`monitored`'s (0 where none is stored)."""
        if self.segment_covariance is None or self.segments is None:
            return 0.0
        return misfit_variance(self.monitored()[1], np.asarray(self.segment_covariance),
                               self.segments, direction)

    def log_ratio(self, name: str) -> tuple[float, float]:
        """(log ratio, its std) of a ratio (:func:`ratio_index`)."""
        k = ratio_index(name)
        theta, cov = self.theta, self.covariance
        assert theta is not None and cov is not None, "only a usable window has a fit"
        return theta[k], float(np.sqrt(cov[k][k]))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> CornerIdentification:
        d = dict(d)
        for k in (*RATIO_COLUMNS, SPRUNG_MASS_RATIO, "road_gd_n0_m3", "waviness",
                  "dtps_gain_kpa_per_mm", "track_coherence_n0", "speed_kmh"):
            if d.get(k) is not None:
                d[k] = Estimate(**d[k])
        for k in ("body", "wheel_hop"):
            if d.get(k) is not None:
                d[k] = Peak(**{q: Estimate(**e) for q, e in d[k].items()})
        for k in ("theta", "fit_theta"):
            if d.get(k) is not None:
                d[k] = tuple(d[k])
        for k in ("covariance", "segment_covariance"):
            if d.get(k) is not None:
                d[k] = tuple(tuple(r) for r in d[k])
        if d.get("tails") is not None:
            d["tails"] = tuple(SegmentTail(**dict(
                t, vector=tuple(t["vector"]),
                **{k: tuple(tuple(r) for r in t[k]) for k in ("covariance", "segment_covariance")}))
                for t in d["tails"])
        return cls(**d)


@dataclass(frozen=True, eq=False)
class CornerFit:
    """The optimum of :func:`fit_corner`: theta, its covariance (inverse Fisher information at
    the optimum, prior included), the objective there, iterations, whether it converged, and
    each segment's score statistic against it (:func:`segment_scores`) and theta's sandwich
    covariance over the segments (:func:`sandwich_covariance`)."""

    theta: np.ndarray
    covariance: np.ndarray
    neg_log_likelihood: float
    iterations: int
    converged: bool
    segment_scores: np.ndarray
    sandwich: np.ndarray
    #: (K, n_theta) each segment's gradient at the optimum (:func:`segment_gradients`) and the
    #: fit's priors: what :func:`tail_fits` needs.
    gradients: np.ndarray
    priors: Priors
    #: Where the speed is fitted: how much higher the best fit at another speed ended (the
    #: negative log-likelihood's margin; inf when every start ended at this one).
    speed_margin_nll: float | None = None

    @property
    def speed_kmh(self) -> float | None:
        """The fitted speed (theta's :data:`LOG_SPEED` entry), None where it was measured."""
        return self.fitted_speed_kmh if self.theta.size > LOG_SPEED else None

    @property
    def fitted_speed_kmh(self) -> float:
        """:attr:`speed_kmh` of a fit known to have fitted it (the speed fits' own)."""
        assert self.theta.size > LOG_SPEED, "the speed was measured, not fitted"
        return float(np.exp(self.theta[LOG_SPEED]))


def _start_theta(start: np.ndarray | None) -> np.ndarray:
    """``start``'s physical parameters, waviness, coherency and noise (or the profile, w = 2,
    the nuisance priors' centres); road level and g_p left for :func:`_initial_theta`."""
    theta = np.zeros(len(Theta))
    theta[Theta.WAVINESS] = 2.0
    for k, (mean, _) in NUISANCE_PRIOR.items():
        theta[k] = mean
    if start is not None:
        keep = [*range(N_PHYSICAL), Theta.WAVINESS, *NUISANCE_PRIOR]
        theta[keep] = start[keep]
    return theta


def _initial_theta(model: CornerModel, spectra: Spectra, terms: _RoadTerms,
                   start: np.ndarray | None, products: _TrackProducts | None = None) -> np.ndarray:
    """Start from ``start`` (:func:`_start_theta`); road level and g_p matched to the data.
    ``products``: those of the response at the start's physical parameters, where known."""
    theta = _start_theta(start)
    if products is None:
        products = _track_products(_responses(model, theta[None, :N_PHYSICAL], spectra.f_hz)[0])
    a = terms.unit_psd * np.exp(-theta[Theta.WAVINESS] * terms.log_n)
    gamma = coherence(terms.log_n, theta[Theta.COHERENCE_ETA_N0], theta[Theta.COHERENCE_SLOPE])
    unit = np.real(np.diagonal(products.weighted(a, a * gamma, terms.delay),
                               axis1=-2, axis2=-1))[:, model.rows]  # (n_f, r)
    meas = np.real(np.diagonal(spectra.S_hat, axis1=-2, axis2=-1))
    noise = _noise_psd(model, theta)[model.rows]
    ratio = dict(zip(model.sensors,
                     np.median(np.maximum(meas - noise, 1e-3 * meas) / unit, axis=0)))
    # the accelerometer sees G_d, the DTPS g_p^2 G_d; without an accelerometer g_p is the profile's
    log_g = (0.5 * np.log(ratio["tyre_pressure"] / ratio["accelerometer"]) if len(ratio) == 2
             else np.log(model.params.dtps_gain_kpa_per_m()))
    theta[Theta.LOG_DTPS_GAIN_KPA_PER_M] = log_g
    theta[Theta.LOG_ROAD_GD_N0_M3] = (np.log(ratio["accelerometer"]) if "accelerometer" in ratio
                                      else np.log(ratio["tyre_pressure"]) - 2.0 * log_g)
    return theta


def speed_profile(model: CornerModel, spectra: Spectra, reference: np.ndarray,
                  reference_kmh: float, speeds_kmh: np.ndarray) -> np.ndarray:
    """The coarse search's objective (n_v,): the Whittle negative log-likelihood at each speed of
    ``speeds_kmh`` (n_v,) with theta held at ``reference`` (a fit of the window at the speed
    ``reference_kmh``) but for what the speed's degeneracies move (module docstring): the
    coherency's scale, ``eta_n0 + slope log(v / v_ref)``, so that gamma stays the same function
    of frequency, and the road level and g_p, matched to the data at each speed as a fit's start
    is (:func:`_initial_theta`). One FRF for all speeds: H does not depend on v.
    """
    products = _track_products(_responses(model, reference[None, :N_PHYSICAL], spectra.f_hz)[0])
    nll = []
    for v in speeds_kmh:
        terms = _road_terms(model, spectra.f_hz, [v])
        theta = _initial_theta(model, spectra, terms, _moved(reference, reference_kmh, v), products)
        nll.append(whittle_nll(_spectrum(model, products, terms, theta), spectra.S_hat,
                               spectra.dof))
    return np.array(nll)


def _moved(reference: np.ndarray, reference_kmh: float, speed_kmh: float) -> np.ndarray:
    """theta (len(Theta),) of a fit at ``reference_kmh`` with the coherency's scale moved to
    ``speed_kmh``: ``eta_n0 + slope log(v / v_ref)`` keeps gamma the same function of frequency."""
    theta = np.array(reference[:LOG_SPEED])
    theta[Theta.COHERENCE_ETA_N0] += (theta[Theta.COHERENCE_SLOPE]
                                      * np.log(speed_kmh / reference_kmh))
    return theta


def speed_grid_kmh(model: CornerModel, f_max_hz: float) -> np.ndarray:
    """The coarse search's speeds over :data:`SPEED_SEARCH_KMH`, evenly spaced in the wheelbase
    delay ``tau = L / v`` by ``1 / (SPEED_GRID_PER_CYCLE f_max)``: the delay's phase
    ``2 pi f tau`` then moves by at most a sixth of a cycle from one speed to the next at every
    frequency of the fit, so that no basin of the jagged profile lies between two speeds."""
    L = model.params.wheelbase_m
    tau_s = L / (np.array(SPEED_SEARCH_KMH) * KMH_TO_MS)
    n = int(np.ceil((tau_s[0] - tau_s[1]) * SPEED_GRID_PER_CYCLE * f_max_hz)) + 1
    return L / np.linspace(tau_s[1], tau_s[0], n) / KMH_TO_MS


def speed_starts_kmh(model: CornerModel, spectra: Spectra, reference: np.ndarray,
                     reference_kmh: float) -> np.ndarray:
    """Where the fits of log v start: the speeds of :func:`speed_profile`'s ``SPEED_STARTS``
    lowest local minima on :func:`speed_grid_kmh` (best first)."""
    speeds = speed_grid_kmh(model, spectra.f_hz[-1])
    nll = speed_profile(model, spectra, reference, reference_kmh, speeds)
    minima = np.flatnonzero(np.r_[True, nll[1:] < nll[:-1]] & np.r_[nll[:-1] < nll[1:], True])
    return speeds[minima[np.argsort(nll[minima])][:SPEED_STARTS]]


@dataclass(frozen=True, eq=False)
class Priors:
    """Independent Gaussian priors on theta: ``mean`` and ``precision`` 1 / s_k^2 (n_theta,),
    precision 0 where there is none."""

    mean: np.ndarray
    precision: np.ndarray


class _Evaluation(NamedTuple):
    """The objective at one theta: its value, gradient and Fisher information (priors included),
    and the model spectrum S with ``A`` = S^-1 dS/dtheta_k (:func:`segment_gradients`)."""

    nll: float
    grad: np.ndarray
    fisher: np.ndarray
    S: np.ndarray
    A: np.ndarray


def _evaluate(model: CornerModel, spectra: Spectra, terms: _RoadTerms | None, priors: Priors,
              theta: np.ndarray) -> _Evaluation:
    """The Whittle objective of :func:`fit_corner` (module docstring) at ``theta``."""
    S, dS = _spectra_and_derivatives(model, theta, spectra, terms)
    Sinv = np.linalg.inv(S)
    A = Sinv @ dS  # (n_theta, n_f, 2, 2): S^-1 dS_k
    resid = Sinv @ (S - spectra.S_hat)
    deviation = theta - priors.mean
    grad = spectra.dof * np.real(np.einsum("kfij,fji->k", A, resid)) + priors.precision * deviation
    fisher = spectra.dof * np.real(np.einsum("kfij,lfji->kl", A, A)) + np.diag(priors.precision)
    nll = (float(whittle_nll(S, spectra.S_hat, spectra.dof))
           + 0.5 * float(deviation @ (priors.precision * deviation)))
    return _Evaluation(nll, grad, fisher, S, A)


def fit_corner(model: CornerModel, spectra: Spectra, start: np.ndarray | None = None,
               speed_start_kmh: float | None = None) -> CornerFit:
    """Minimise the Whittle negative log-likelihood plus the nuisance priors'
    ``sum_k (theta_k - mu_k)^2 / (2 s_k^2)`` (a MAP estimate; its Hessian adds 1 / s_k^2), the
    parameters no node of the corner sees held (CornerModel.held). ``speed_start_kmh``: the
    window's speed is unknown (``spectra.speeds_kmh`` empty) and fitted from there, log v as
    the last entry of the fitted vector (:data:`LOG_SPEED`)."""
    if speed_start_kmh is None:
        terms = _road_terms(model, spectra.f_hz, spectra.speeds_kmh)
        x0 = _initial_theta(model, spectra, terms, start)
    else:
        x0 = np.append(_initial_theta(model, spectra, _road_terms(model, spectra.f_hz,
                                                                  [speed_start_kmh]), start),
                       np.log(speed_start_kmh))
        terms = None
    prior: dict[int, tuple[float, float]] = {**NUISANCE_PRIOR,
                                             **{k: (x0[k], HELD_STD) for k in model.held}}
    if terms is None:
        prior[LOG_SPEED] = SPEED_PRIOR
    mean = np.zeros(x0.size)
    precision = np.zeros(x0.size)
    mean[list(prior)] = [m for m, _ in prior.values()]
    precision[list(prior)] = [1.0 / sd**2 for _, sd in prior.values()]
    priors = Priors(mean, precision)
    cache: dict[bytes, _Evaluation] = {}

    def evaluate(theta) -> _Evaluation:
        key = theta.tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = _evaluate(model, spectra, terms, priors, theta)
        return cache[key]

    def newton_decrement(theta) -> float:
        """g^T F^-1 g: twice what a last Newton step would still gain; the distance to the
        optimum in standard deviations is about its square root."""
        _, grad, fisher, _, _ = evaluate(theta)
        return float(grad @ np.linalg.solve(fisher, grad))

    def stop_when_close(intermediate_result):
        if newton_decrement(intermediate_result.x) < NEWTON_DECREMENT_TOL:
            raise StopIteration

    try:
        res = scipy.optimize.minimize(lambda th: evaluate(th)[0], x0,
                                      jac=lambda th: evaluate(th)[1],
                                      hess=lambda th: evaluate(th)[2], method="trust-exact",
                                      callback=stop_when_close, options={"maxiter": 60})
    except np.linalg.LinAlgError:  # a parameter ran off to where the data no longer see it
        unknown = np.full((x0.size, x0.size), np.nan)
        k = spectra.S_segments.shape[0]
        return CornerFit(theta=x0, covariance=unknown, neg_log_likelihood=np.inf, iterations=0,
                         converged=False, segment_scores=np.zeros(k), sandwich=unknown,
                         gradients=np.full((k, x0.size), np.nan), priors=priors)
    nll, _, fisher, S, A = evaluate(res.x)
    covariance = np.linalg.inv(fisher)
    gradients = segment_gradients(S, A, spectra.S_segments)
    return CornerFit(theta=res.x, covariance=covariance, neg_log_likelihood=nll,
                     iterations=int(res.nit),
                     converged=newton_decrement(res.x) < NEWTON_DECREMENT_TOL,
                     segment_scores=segment_scores(gradients, spectra.dof, covariance),
                     sandwich=sandwich_covariance(gradients, spectra.dof, covariance),
                     gradients=gradients, priors=priors)


def _peak_estimates(params: VehicleParameters, position: str, theta: np.ndarray,
                    cov: np.ndarray) -> dict[str, Peak]:
    """Peaks at theta with delta-method stds: var g = J cov J^T, J by central differences."""
    h = 1e-3
    th = theta[:N_PHYSICAL]
    sets = [th] + [th + s * h * e for e in np.eye(N_PHYSICAL) for s in (1, -1)]
    vals = [corner_peaks(corner_parameters(params, position, t), position) for t in sets]
    out = {}
    for name in PEAKS:
        v = np.array([x[name] for x in vals])  # (9, 3)
        J = (v[1::2] - v[2::2]).T / (2 * h)  # (3, 4)
        std = np.sqrt(np.maximum(np.einsum("ak,kl,al->a", J, cov[:N_PHYSICAL, :N_PHYSICAL], J), 0))
        out[name] = Peak(*(Estimate.normal(v[0, a], std[a]) for a in range(3)))
    return out


class _WindowFields(TypedDict):
    """The fields of :class:`CornerIdentification` every result of a window has."""

    position: str
    start_s: float
    end_s: float


def _identification(base: _WindowFields, speed_kmh: float | None, theta: np.ndarray,
                    cov: np.ndarray, sandwich: np.ndarray, segments: int, nll: float,
                    iterations: int, params: VehicleParameters, fit_theta: np.ndarray | None,
                    tails: tuple[SegmentTail, ...]) -> CornerIdentification:
    """The usable result of theta, its covariance and its ``sandwich`` covariance
    (:func:`sandwich_covariance`) over the fit's ``segments``: named estimates and peaks derive
    from them; ``tails``: the window's last segments alone. Where theta ends
    with the fitted log speed (:data:`LOG_SPEED`), the speed is reported (``speed_kmh``) and
    theta's own quantities keep their marginal covariance (module docstring)."""
    sd = np.sqrt(np.maximum(np.diag(cov), 0))
    speed = None
    if theta.size > LOG_SPEED:
        speed = Estimate.log_normal(float(theta[LOG_SPEED]), float(sd[LOG_SPEED]))
        speed_kmh, theta = speed.value, theta[:LOG_SPEED]
        cov, sandwich = cov[:LOG_SPEED, :LOG_SPEED], sandwich[:LOG_SPEED, :LOG_SPEED]
        fit_theta = None if fit_theta is None else fit_theta[:LOG_SPEED]
    peaks = _peak_estimates(params, base["position"], theta, cov)
    ratio = lambda k: Estimate.log_normal(float(theta[k]), float(sd[k]))  # noqa: E731
    g_p = ratio(Theta.LOG_DTPS_GAIN_KPA_PER_M)
    eta = Estimate.normal(theta[Theta.COHERENCE_ETA_N0], sd[Theta.COHERENCE_ETA_N0])
    return CornerIdentification(
        usable=True, reason="ok", mean_speed_kmh=speed_kmh, speed_kmh=speed,
        theta=tuple(map(float, theta)), covariance=tuple(tuple(map(float, r)) for r in cov),
        segment_covariance=tuple(tuple(map(float, r))
                                 for r in MONITORED_FROM_THETA @ sandwich @ MONITORED_FROM_THETA.T),
        segments=segments,
        tyre_stiffness_ratio=ratio(Theta.LOG_TYRE_STIFFNESS_RATIO),
        damper_ratio=ratio(Theta.LOG_DAMPER_RATIO),
        spring_ratio=ratio(Theta.LOG_SPRING_RATIO),
        sprung_mass_ratio=ratio(Theta.LOG_SPRUNG_MASS_RATIO),
        road_gd_n0_m3=ratio(Theta.LOG_ROAD_GD_N0_M3),
        waviness=Estimate.normal(theta[Theta.WAVINESS], sd[Theta.WAVINESS]),
        dtps_gain_kpa_per_mm=Estimate(*(1e-3 * x for x in dataclasses.astuple(g_p))),
        track_coherence_n0=coherence_at_n0(eta),
        body=peaks["body"], wheel_hop=peaks["wheel_hop"], neg_log_likelihood=nll,
        iterations=iterations, tails=tails,
        fit_theta=None if fit_theta is None else tuple(map(float, fit_theta)), **base)


def _speed_fit(model: CornerModel, spectra: Spectra, reference: np.ndarray,
               reference_kmh: float) -> CornerFit:
    """The window's fit with its speed (module docstring): fits of log v from each of
    :func:`speed_starts_kmh` about the ``reference`` theta at ``reference_kmh``, and once more
    about the best of them where it ended more than :data:`SPEED_REFERENCE_SHIFT` from the
    reference's speed; the best kept, with its margin over the best that ended at another
    speed (more than three of its stds away)."""
    fits: list[CornerFit] = []
    for _ in range(2):
        fits = sorted(fits + [fit_corner(model, spectra, _moved(reference, reference_kmh, v), v)
                              for v in speed_starts_kmh(model, spectra, reference, reference_kmh)],
                      key=lambda f: f.neg_log_likelihood)
        best = fits[0]
        if abs(np.log(best.fitted_speed_kmh / reference_kmh)) <= SPEED_REFERENCE_SHIFT:
            break
        reference, reference_kmh = best.theta[:LOG_SPEED], best.fitted_speed_kmh
    far = 3.0 * np.sqrt(abs(best.covariance[LOG_SPEED, LOG_SPEED]))
    rivals = [f.neg_log_likelihood for f in fits[1:]
              if abs(np.log(f.fitted_speed_kmh / best.fitted_speed_kmh)) > far]
    return dataclasses.replace(best, speed_margin_nll=min(rivals, default=np.inf)
                               - best.neg_log_likelihood)


def _consistent_fit(model: CornerModel, window: Window, start: np.ndarray | None,
                    reference_kmh: float) -> tuple[CornerFit, Spectra] | None:
    """The fit on the window's segments (its speed fitted too where ``window.speed_estimated``:
    :func:`_speed_fit` about the warm ``start`` at ``reference_kmh``, or without one about a fit
    at that speed); while a segment's score statistic
    (:func:`segment_scores`) exceeds :func:`max_segment_score`, the worst one is left out and
    the rest refitted from their periodograms, taken once (one odd segment lifts the others'
    statistics too, through the fit it distorts; the speed's margin is the first fit's), with the
    spectra of the segments kept. None when the segments left would be fewer than
    ``MIN_SEGMENTS`` (the window is then a ``transient``)."""
    rate_hz = window.rate_hz
    speed_kmh = None if window.speed_estimated else window.analysis_speed_kmh
    starts = np.asarray(window.segment_starts, int)
    f_hz, periodograms = _segment_periodograms(
        np.stack([window.channel(sensor, model.position) for sensor in model.sensors]), rate_hz,
        starts, BAND_HZ)
    spectra = _welch_spectra(f_hz, periodograms, rate_hz, speed_kmh, starts)
    if window.speed_estimated:
        if start is None:  # no warm start: a fit at a nominal speed stands for one
            start = fit_corner(model, dataclasses.replace(
                spectra, speeds_kmh=np.array([reference_kmh])), start).theta
        fit = _speed_fit(model, spectra, start, reference_kmh)
    else:
        fit = fit_corner(model, spectra, start)
    while fit.converged and fit.segment_scores.max() > max_segment_score(fit.theta.size):
        if starts.size <= MIN_SEGMENTS:
            return None
        keep = np.delete(np.arange(starts.size), np.argmax(fit.segment_scores))
        starts, periodograms = starts[keep], periodograms[keep]
        spectra = _welch_spectra(f_hz, periodograms, rate_hz, speed_kmh, starts)
        fit = dataclasses.replace(fit_corner(model, spectra, fit.theta[:LOG_SPEED], fit.speed_kmh),
                                  speed_margin_nll=fit.speed_margin_nll)
    return fit, spectra


def delay_speed(window: Window, params: VehicleParameters, position: str,
                noise: SensorNoise = SensorNoise()) -> tuple[float, Estimate] | None:
    """(measured speed km/h, the speed that the window's rear-wheel delay reads against
    ``params``' wheelbase, with its std): the corner's fit with log v free, as for a car
    without a speed channel (module docstring), but started at the measured speed instead of
    searched for, so that it stays in the delay's basin nearest it (the phase ``2 pi f L / v``
    wraps; at 60 km/h a wheelbase within about 10 % of the reference's keeps 15 Hz inside it).
    The measured speed is over the samples the fit sees, the segments', and harmonic, as the
    delay goes with 1/v. A car's wheelbase is ``L_ref v / v_delay``
    (:func:`detectors.wheelbase.wheelbase_from_speeds`). None for an unusable window, one
    without a measured speed, a corner without both nodes or a fit that does not converge."""
    if not window.usable or window.speed_estimated:
        return None
    model = CornerModel(params=params, position=position, noise=noise,
                        sensors=window.sensors_at(position))
    if model.held:
        return None
    starts = np.asarray(window.segment_starts, int)
    n_segment = int(round(SEGMENT_S * window.rate_hz))
    seen_kmh = np.concatenate([window.analysis_speed_kmh[s:s + n_segment] for s in starts])
    measured_kmh = float(1.0 / np.mean(1.0 / seen_kmh))
    blind = measured_spectra(np.stack([window.channel(sensor, position)
                                       for sensor in model.sensors]),
                             window.rate_hz, None, starts)
    start = fit_corner(model, dataclasses.replace(blind, speeds_kmh=np.array([measured_kmh]))).theta
    fit = fit_corner(model, blind, start, measured_kmh)
    log_std = float(np.sqrt(max(fit.covariance[LOG_SPEED, LOG_SPEED], 0.0)))
    if not fit.converged or not 0.0 < log_std <= MAX_LOG_SPEED_STD:
        return None
    return measured_kmh, Estimate.log_normal(float(fit.theta[LOG_SPEED]), log_std)


def _speed_allowance(cov: np.ndarray) -> np.ndarray:
    """What ``SPEED_ALLOWANCE^2`` added to log v's variance adds to ``cov`` (n, n) of theta and
    log v, carried to theta through its covariance with log v (the joint normal whose theta given
    v is unchanged): ``(a^2 / var_v^2) c c^T``, ``c = cov[:, LOG_SPEED]``."""
    c = cov[:, LOG_SPEED]
    return SPEED_ALLOWANCE**2 / c[LOG_SPEED] ** 2 * np.outer(c, c)


def _speed_reason(fit: CornerFit) -> str:
    """Why a fitted speed leaves the window unusable, or "ok": ``no_speed`` where its std
    exceeds :data:`MAX_LOG_SPEED_STD`, another speed explains the window nearly as well
    (:data:`SPEED_AMBIGUITY_NLL`) or it lies above the search's range, ``too_slow`` below
    ``MIN_SPEED_KMH`` (what a measured speed that low gives)."""
    log_std = np.sqrt(fit.covariance[LOG_SPEED, LOG_SPEED])
    assert fit.speed_margin_nll is not None, "a speed fit has its margin (_speed_fit)"
    if (not log_std <= MAX_LOG_SPEED_STD or fit.speed_margin_nll < SPEED_AMBIGUITY_NLL
            or fit.fitted_speed_kmh > SPEED_SEARCH_KMH[1]):
        return "no_speed"
    return "too_slow" if fit.fitted_speed_kmh < MIN_SPEED_KMH else "ok"


def identify_corner(window: Window, params: VehicleParameters, position: str,
                    warm_start: CornerIdentification | None = None,
                    noise: SensorNoise = SensorNoise(),
                    gain_prior: GainPrior | None = None) -> CornerIdentification:
    """Identify ``position``'s parameters and peaks from one window (module docstring).

    ``params``: the vehicle's profile (the ratios are to it). ``warm_start``: the previous
    usable result at this corner (its unconditioned optimum seeds the search). ``gain_prior``:
    the baseline's, once ready; at a corner with both nodes the fit's optimum is conditioned on
    it (:func:`conditioned`) before the estimates and peaks are derived. The corner's nodes are
    the window's (either alone, or both). A window whose speed is estimated
    (``window.speed_estimated``) has it fitted with theta (module docstring) at a corner with
    both nodes; a corner with one is ``no_speed`` (detectors.windows).
    """
    base = _WindowFields(position=position, start_s=window.start_s, end_s=window.end_s)
    if not window.usable:
        return CornerIdentification(usable=False, reason=window.reason, **base)
    model = CornerModel(params=params, position=position, noise=noise,
                        sensors=window.sensors_at(position))
    if window.speed_estimated and model.held:
        return CornerIdentification(usable=False, reason="no_speed", **base)
    warm = warm_start if warm_start is not None and warm_start.usable else None
    start = None if warm is None else warm.warm_theta
    reference_kmh = REFERENCE_SPEED_KMH if warm is None else warm.mean_speed_kmh
    assert reference_kmh is not None, "a usable result has its window's speed"
    speed = None if window.speed_estimated else float(np.mean(window.speed_kmh))
    consistent = _consistent_fit(model, window, start, reference_kmh)
    if consistent is None:
        return CornerIdentification(usable=False, reason="transient", mean_speed_kmh=speed, **base)
    fit, spectra = consistent
    sd = np.sqrt(np.maximum(np.diag(fit.covariance), 0))
    if (not fit.converged or not np.all(np.isfinite(sd))
            or np.any(np.abs(fit.theta[:N_PHYSICAL]) > _MAX_LOG_RATIO)):
        return CornerIdentification(usable=False, reason="fit_failed", mean_speed_kmh=speed,
                                    iterations=fit.iterations, **base)
    if window.speed_estimated:
        speed = fit.speed_kmh
        if _speed_reason(fit) != "ok":
            return CornerIdentification(usable=False, reason=_speed_reason(fit),
                                        mean_speed_kmh=speed, iterations=fit.iterations, **base)
    prior = None if model.held else gain_prior  # u is seen only where both nodes are

    def finished(theta: np.ndarray, cov: np.ndarray, sandwich: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return _finished(theta, cov, sandwich, window.speed_estimated, prior)

    tails = tuple(SegmentTail.of(window.start_s + t.start_index / window.rate_hz, t.segments,
                                 *finished(t.theta, t.covariance, t.sandwich))
                  for t in tail_fits(model, fit, spectra, None if window.speed_estimated
                                     else window.analysis_speed_kmh))
    return _identification(base, speed, *finished(fit.theta, fit.covariance, fit.sandwich),
                           fit.segment_scores.size, fit.neg_log_likelihood, fit.iterations,
                           params, fit_theta=None if prior is None else fit.theta, tails=tails)


def _finished(theta: np.ndarray, cov: np.ndarray, sandwich: np.ndarray, speed_estimated: bool,
              gain_prior: GainPrior | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(theta, covariance, sandwich) of a fit as a result states them: the speed's allowance
    added where the speed was fitted (:func:`_speed_allowance`), then conditioned on the
    corner's gain prior where it has one (:func:`conditioned`; the speed, where fitted, is
    updated with theta: its entry of a is 0)."""
    if speed_estimated:
        allowance = _speed_allowance(cov)
        cov, sandwich = cov + allowance, sandwich + allowance
    if gain_prior is None:
        return theta, cov, sandwich
    a = np.append(GAIN_TO_TYRE, np.zeros(theta.size - len(Theta)))
    conditioned_theta, conditioned_cov = conditioned(theta, cov, a, gain_prior.mean,
                                                     gain_prior.std**2)
    return (conditioned_theta, conditioned_cov,
            conditioned_sandwich(cov, sandwich, a, gain_prior.std**2))


def conditioned(theta: np.ndarray, cov: np.ndarray, a: np.ndarray, mean: float,
                var: float) -> tuple[np.ndarray, np.ndarray]:
    """N(theta, cov) conditioned on the pseudo-measurement ``a^T theta = mean +- sqrt(var)``
    (a Kalman update; exact for the quadratic approximation of the likelihood at its optimum):

        g = cov a / (a^T cov a + var),   theta' = theta - g (a^T theta - mean),
        cov' = cov - g a^T cov
    """
    g = _kalman_gain(cov, a, var)
    return theta - g * (a @ theta - mean), cov - np.outer(g, a @ cov)


def _kalman_gain(cov: np.ndarray, a: np.ndarray, var: float) -> np.ndarray:
    """``g = cov a / (a^T cov a + var)`` of :func:`conditioned` (and its sandwich's)."""
    return cov @ a / (a @ cov @ a + var)


#: The misfit test's level: of the windows the model explains, this share is widened by its
#: segments' scatter (:func:`misfit_limit`).
MISFIT_LEVEL = 0.05


@functools.cache
def misfit_limit(segments: int) -> float:
    """The ratio of a direction's sandwich variance to its stated one past which a window's
    segments scatter significantly more than stated: ``chi^2_nu(1 - MISFIT_LEVEL) / nu`` with
    ``nu = segments - 1``. The segments' gradients are nearly independent (overlapping Hann
    segments' periodograms correlate by 0.03 at 50 %: :func:`segments_dof`), so where the model
    holds the ratio is about chi^2_nu / nu; 2.2 for six segments, 3.8 for two. Widening by any
    excess instead (the limit 1) would widen 42 % of the windows the model explains, by 0.24 of
    their variance on average at six segments and 0.48 at two, and keep 87 % (85 %) of their
    information ``E[1 / max(1, r)]``; past the limit 1 in 20 is widened and 97 % (96 %) is kept,
    while a misfit of the second simulator's (ratios of 5-14) is widened all the same."""
    nu = segments - 1
    return float(scipy.stats.chi2.ppf(1.0 - MISFIT_LEVEL, nu) / nu)


def conditioned_sandwich(cov: np.ndarray, sandwich: np.ndarray, a: np.ndarray,
                         var: float) -> np.ndarray:
    """The sandwich covariance (:func:`sandwich_covariance`) of :func:`conditioned`'s theta':
    ``theta' = M theta + g mean`` with ``M = I - g a^T`` is linear in theta and the
    pseudo-measurement's error is its own, so ``V' = M V M^T + var g g^T`` (Joseph's form, which
    gives :func:`conditioned`'s cov' for V = cov)."""
    g = _kalman_gain(cov, a, var)
    M = np.eye(a.size) - np.outer(g, a)
    return M @ sandwich @ M.T + var * np.outer(g, g)


@dataclass(frozen=True)
class GainPrior:
    """What the baseline knows of a corner's DTPS gain relative to its tyre stiffness,
    ``u = log g_p - log(k_t ratio)`` (:data:`GAIN_TO_TYRE`): normal, ``mean`` and ``std``.

    Both fall alike with pressure: ``k_t`` as ``alpha + (1 - alpha) p / p0`` and ``g_p`` as the
    absolute pressure ``(p + 101 kPa) / (p0 + 101 kPa)``, so that ``du/dp`` is 0.007 of
    ``dlog(k_t)/dp`` at 230 kPa and u moves by 0.3 % of a 35 % under-inflation: u is a constant
    of the corner's sensor and tyre, learned with the baseline, that no fault moves. Within
    a window u and k_t are correlated (0.7-0.95: the DTPS level is explained by either), so
    knowing u sharpens k_t two to four times. ``std`` holds the baseline's uncertainty of u, its
    scatter and :data:`GAIN_DRIFT`.
    """

    mean: float
    std: float


#: What the baseline and the decisions follow of each corner, in this order: the log ratios of
#: the three fault parameters and u (:class:`GainPrior`), v = T theta
#: (CornerIdentification.monitored).
MONITORED = (*PARAMETER_NAMES, "dtps_gain_to_tyre")
#: u = a^T theta with a = e(log g_p) - e(log k_t ratio) (:class:`GainPrior`).
GAIN_TO_TYRE = np.zeros(len(Theta))
GAIN_TO_TYRE[Theta.LOG_DTPS_GAIN_KPA_PER_M] = 1.0
GAIN_TO_TYRE[Theta.LOG_TYRE_STIFFNESS_RATIO] = -1.0
#: T (len(MONITORED), len(Theta)): v = T theta (CornerIdentification.monitored).
MONITORED_FROM_THETA = np.vstack([
    np.eye(len(Theta))[[ratio_index(name) for name in PARAMETER_NAMES]], GAIN_TO_TYRE])
#: Allowance for the DTPS gain to drift from its baseline (sensor temperature and ageing, a gain
#: only roughly proportional to absolute pressure), as a std of u.
GAIN_DRIFT = 0.03


def identify_window(window: Window, params: VehicleParameters,
                    warm_start: dict[str, CornerIdentification] | None = None,
                    noise: SensorNoise = SensorNoise(),
                    gain_priors: Mapping[str, GainPrior] | None = None
                    ) -> dict[str, CornerIdentification]:
    """:func:`identify_corner` at every instrumented corner of the window, keyed by position;
    ``gain_priors``: position -> the baseline's prior, where it has one."""
    warm_start, gain_priors = warm_start or {}, gain_priors or {}
    return {p: identify_corner(window, params, p, warm_start.get(p), noise, gain_priors.get(p))
            for p in window.positions}
