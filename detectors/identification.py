"""Identification of one corner's physical parameters and modal peaks from one window.

Frequency-domain maximum likelihood (Whittle). At a corner i the two channels
``y = [a_i, dp_i]`` (accelerometer m/s^2, DTPS kPa) have the cross-spectral matrix

    S(f; theta) = D_g H(f) S_rr(f) H(f)^H D_g + N,     D_g = diag(1, -g_p),  N = diag(n_a^2, n_p^2)

with ``H`` (2, 4) the 7-DOF model's response of ``[body_acceleration_i, tyre_deflection_i]`` to
the four road inputs (model.frf) and ``S_rr`` the road's 4x4 spectral matrix at speed v: the
ISO 8608 PSD in ``n = f / v`` divided by v, filtered by the tyre's contact patch
(``sinc^2(n L_p)``, model.sensors), left/right coherency ``gamma(n)`` (model.roads), the rear
wheels delayed by ``L / v`` (``e^{-j 2 pi f L / v}``). Within a window the speed varies: S_rr is
averaged over the speed's quintiles. With the left (right) track driving corners 1, 3 (2, 4)
and ``h_L = H_1 + e^{-j w L/v} H_3``, ``h_R = H_2 + e^{-j w L/v} H_4``:

    H S_rr H^H = sum_q w_q G_q(f) [h_L h_L^H + h_R h_R^H + gamma (h_L h_R^H + h_R h_L^H)]

The measured matrix ``S_hat`` is Welch's estimate (Hann, ``SEGMENT_S`` segments, 50 % overlap;
every second bin, so that the bins used are nearly independent) with ``K`` equivalent
independent segments; its negative log-likelihood (complex Wishart) is

    L(theta) = K sum_f [log det S(f) + tr(S(f)^-1 S_hat(f))]

    dL/dtheta_k = K sum_f tr(S^-1 dS_k S^-1 (S - S_hat)),   F_kl = K sum_f tr(S^-1 dS_k S^-1 dS_l)

``theta`` (:data:`THETA_NAMES`): log ratios of the corner's tyre stiffness ``k_t``, damper ``c``
and spring ``k`` to the profile, log of the sprung-mass ratio (payload, at the CG), and the
nuisance parameters log road level ``G_d(n0)`` (m^3), waviness ``w`` and log DTPS gain
``g_p`` (kPa/m): the detection does not hinge on knowing the road or ``g_p``. Sensor noise
densities are the sensor specification's (model.sensors.SensorNoise). ``L`` is minimised by a
trust-region Newton method with the Fisher information as Hessian (Fisher scoring), dS from
central differences of the batched FRF; the covariance of theta is ``F^-1`` at the optimum.
Modal peaks (frequency, damping ratio, FRF amplitude) of the fitted corner follow by the
delta method.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import scipy.optimize
import scipy.signal

from model.frf import frequency_response
from model.modal import modes
from model.parameters import CORNERS, VehicleParameters
from model.roads import ISO8608_N0_CPM, KMH_TO_MS, track_coherence
from model.sensors import CONTACT_PATCH_M, SensorNoise, envelopment_gain
from model.system import state_space

from .windows import Window

THETA_NAMES = ("log_tyre_stiffness_ratio", "log_damper_ratio", "log_spring_ratio",
               "log_sprung_mass_ratio", "log_road_gd_n0_m3", "waviness", "log_dtps_gain_kpa_per_m")
N_PHYSICAL = 4
#: Band of the fit, Hz: above the accelerometer's low-frequency noise, through the wheel hop.
BAND_HZ = (0.5, 20.0)
#: Welch segment length, s (bin spacing 1/8 Hz; bins used every 1/4 Hz; 6 segments a window).
SEGMENT_S = 8.0
#: Coherency cutoff of left/right tracks assumed by the fit (model.roads' default), cycles/m.
COHERENCE_CUTOFF_CPM = 0.1
#: Speed quantiles over which S_rr is averaged.
SPEED_QUANTILES = (0.1, 0.3, 0.5, 0.7, 0.9)
Z95 = 1.959963984540054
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


def welch_dof(n_segments: int, window: np.ndarray, step: int) -> float:
    """Equivalent independent segments of Welch's average (Welch 1967):

    K_eff = K / (1 + 2 sum_{j>=1} (1 - j/K) rho_j),  rho_j = (sum w[n] w[n + j s])^2 / (sum w^2)^2.
    """
    rho = [(window[: window.size - j * step] @ window[j * step:]) ** 2 / (window @ window) ** 2
           for j in range(1, n_segments) if j * step < window.size]
    return n_segments / (1 + 2 * sum((1 - (j + 1) / n_segments) * r for j, r in enumerate(rho)))


def measured_spectra(acceleration_ms2: np.ndarray, pressure_kpa: np.ndarray, rate_hz: float,
                     speed_kmh: np.ndarray, segment_s: float = SEGMENT_S,
                     band_hz: tuple[float, float] = BAND_HZ) -> Spectra:
    """Welch cross-spectra of the two channels (n,) at ``rate_hz``, every second bin in the band."""
    y = np.stack([acceleration_ms2, pressure_kpa])
    nperseg = int(round(segment_s * rate_hz))
    f, P = scipy.signal.csd(y[None, :, :], y[:, None, :], fs=rate_hz, window="hann",
                            nperseg=nperseg, noverlap=nperseg // 2, detrend="constant", axis=-1)
    # P[i, j] = E[conj(Y_j) Y_i] = E[Y_i Y_j^*]
    pick = (f >= band_hz[0]) & (f <= band_hz[1])
    pick &= (np.arange(f.size) % 2) == 0
    n_seg = (y.shape[1] - nperseg) // (nperseg // 2) + 1
    dof = welch_dof(n_seg, scipy.signal.get_window("hann", nperseg), nperseg // 2)
    speeds = np.quantile(np.asarray(speed_kmh, float), SPEED_QUANTILES)
    return Spectra(f_hz=f[pick], S_hat=np.moveaxis(P[:, :, pick], -1, 0), dof=float(dof),
                   speeds_kmh=speeds, duration_s=y.shape[1] / rate_hz)


def corner_parameters(params: VehicleParameters, position: str, theta_physical) -> VehicleParameters:
    """``params`` with k_t, c, k of ``position`` and m_s scaled by exp(theta[:4])."""
    i = CORNERS.index(position)
    r = np.exp(np.asarray(theta_physical, float))

    def scaled(values, s):
        out = list(values)
        out[i] *= s
        return tuple(out)

    return params.replace(k_t=scaled(params.k_t, r[0]), c=scaled(params.c, r[1]),
                          k=scaled(params.k, r[2]), m_s=params.m_s * r[3])


@dataclass(frozen=True)
class CornerModel:
    """What the fit assumes about a corner: vehicle profile, position, sensors, road geometry."""

    params: VehicleParameters
    position: str
    noise: SensorNoise = SensorNoise()
    contact_patch_m: float = CONTACT_PATCH_M
    coherence_cutoff_cpm: float = COHERENCE_CUTOFF_CPM

    @property
    def outputs(self) -> tuple[str, str]:
        return (f"body_acceleration_{self.position}", f"tyre_deflection_{self.position}")


def _responses(model: CornerModel, theta_physical: np.ndarray, f_hz: np.ndarray) -> np.ndarray:
    """H (n_sets, n_f, 2, 4) for theta_physical (n_sets, 4): one batched FRF call."""
    systems = [state_space(corner_parameters(model.params, model.position, th)) for th in theta_physical]
    return frequency_response(systems, f_hz, outputs=model.outputs).H


@dataclass(frozen=True, eq=False)
class _RoadTerms:
    """Per speed quantile q: a_q(f) = w_q G_q(f)/G_d(n0) (unit road, w = 0), log(n/n0), gamma, delay."""

    unit_psd: np.ndarray  #: (n_q, n_f) s/m * sinc^2 / n_q, for G_d(n0) = 1 and w = 0
    log_n: np.ndarray  #: (n_q, n_f) log(n / n0)
    gamma: np.ndarray  #: (n_q, n_f)
    delay: np.ndarray  #: (n_q, n_f) complex e^{-j 2 pi f L / v}


def _road_terms(model: CornerModel, spectra: Spectra) -> _RoadTerms:
    v = spectra.speeds_kmh[:, None] * KMH_TO_MS
    n = spectra.f_hz[None, :] / v
    unit = envelopment_gain(n, model.contact_patch_m) ** 2 / v / v.size
    return _RoadTerms(unit_psd=unit, log_n=np.log(n / ISO8608_N0_CPM),
                      gamma=track_coherence(n, model.coherence_cutoff_cpm),
                      delay=np.exp(-2j * np.pi * spectra.f_hz[None, :] * model.params.wheelbase_m / v))


def _road_spectrum(H: np.ndarray, terms: _RoadTerms, waviness: float, log_n_weight: bool = False):
    """sum_q a_q [h_L h_L^H + h_R h_R^H + gamma (h_L h_R^H + h_R h_L^H)] for H (..., n_f, 2, 4).

    a_q = unit_psd exp(-w log(n/n0)) (times -log(n/n0) for the waviness derivative).
    """
    a = terms.unit_psd * np.exp(-waviness * terms.log_n)
    if log_n_weight:
        a = -a * terms.log_n
    d = terms.delay[..., None]  # (n_q, n_f, 1)
    hL = H[..., None, :, :, 0] + d * H[..., None, :, :, 2]  # (..., n_q, n_f, 2)
    hR = H[..., None, :, :, 1] + d * H[..., None, :, :, 3]
    outer = lambda x, y: x[..., :, None] * np.conj(y[..., None, :])  # noqa: E731
    g = terms.gamma[..., None, None]
    per_q = outer(hL, hL) + outer(hR, hR) + g * (outer(hL, hR) + outer(hR, hL))
    return np.einsum("qf,...qfij->...fij", a, per_q)


def _spectra_and_derivatives(model: CornerModel, theta: np.ndarray, spectra: Spectra,
                             terms: _RoadTerms) -> tuple[np.ndarray, np.ndarray]:
    """S (n_f, 2, 2) and dS/dtheta (7, n_f, 2, 2) at theta (7,)."""
    steps = np.vstack([np.zeros(N_PHYSICAL), _FD_STEP * np.eye(N_PHYSICAL), -_FD_STEP * np.eye(N_PHYSICAL)])
    H = _responses(model, theta[:N_PHYSICAL] + steps, spectra.f_hz)  # (9, n_f, 2, 4)
    gd, w, g = np.exp(theta[4]), theta[5], np.exp(theta[6])
    Dg = np.array([1.0, -g])
    scale = gd * Dg[:, None] * Dg[None, :]
    R = _road_spectrum(H, terms, w) * scale  # (9, n_f, 2, 2)
    S = R[0] + np.diag([model.noise.accelerometer_ms2_rthz ** 2, model.noise.dtps_kpa_rthz ** 2])
    dS = np.empty((len(THETA_NAMES),) + S.shape, dtype=complex)
    dS[:N_PHYSICAL] = (R[1:1 + N_PHYSICAL] - R[1 + N_PHYSICAL:]) / (2 * _FD_STEP)
    dS[4] = R[0]
    dS[5] = _road_spectrum(H[0], terms, w, log_n_weight=True) * scale
    P = np.diag([0.0, 1.0])
    dS[6] = P @ R[0] + R[0] @ P
    return S, dS


def whittle_nll(S: np.ndarray, S_hat: np.ndarray, dof: float) -> np.ndarray:
    """K sum_f [log det S + tr(S^-1 S_hat)] for S (..., n_f, 2, 2) -> (...,)."""
    _, logdet = np.linalg.slogdet(S)
    tr = np.real(np.trace(np.linalg.solve(S, S_hat), axis1=-2, axis2=-1))
    return dof * np.sum(logdet + tr, axis=-1)


@dataclass(frozen=True)
class Estimate:
    """A value with its standard deviation and 95 % confidence interval."""

    value: float
    std: float
    ci_low: float
    ci_high: float

    @classmethod
    def normal(cls, value: float, std: float) -> "Estimate":
        return cls(float(value), float(std), float(value - Z95 * std), float(value + Z95 * std))

    @classmethod
    def log_normal(cls, log_value: float, log_std: float) -> "Estimate":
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
    "body": ("body_displacement", (0.3, 3.0), ("heave", "pitch", "roll")),
    "wheel_hop": ("tyre_deflection", (3.0, 15.0), None),
}


def corner_peaks(params: VehicleParameters, position: str) -> dict[str, tuple[float, float, float]]:
    """(frequency_hz, damping_ratio, amplitude) of the body and wheel-hop peaks at ``position``.

    Frequency and amplitude: the maximum of |H| of body displacement (body) or tyre deflection
    (wheel hop) above the corner per metre of road under that wheel, on a 0.01 Hz grid refined
    by a parabola; damping ratio: that of the mode (model.modal; body modes for the body peak,
    wheel modes for the wheel hop) whose undamped frequency is nearest to the peak.
    """
    i = CORNERS.index(position)
    f = np.arange(0.3, 15.0, 0.01)
    fr = frequency_response(state_space(params), f,
                            outputs=[f"{q}_{position}" for q, _, _ in PEAKS.values()],
                            inputs=(f"z_r{i + 1}",))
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
        cands = [m for m in all_modes if (m.label in labels if labels else m.label not in PEAKS["body"][2])]
        nearest = min(cands, key=lambda m: abs(m.undamped_frequency_hz - f_peak))
        out[name] = (float(f_peak), nearest.damping_ratio, float(amp))
    return out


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
    body: Peak | None = None
    wheel_hop: Peak | None = None
    neg_log_likelihood: float | None = None
    iterations: int = 0
    ride: Mapping[str, float] | None = None  #: ride metrics from the Kalman filter (detectors.ride)

    def log_ratio(self, name: str) -> tuple[float, float]:
        """(log ratio, its std) of ``"tyre_stiffness"``, ``"damper"``, ``"spring"`` or ``"sprung_mass"``."""
        k = {"tyre_stiffness": 0, "damper": 1, "spring": 2, "sprung_mass": 3}[name]
        return self.theta[k], float(np.sqrt(self.covariance[k][k]))

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> "CornerIdentification":
        d = dict(d)
        for k in ("tyre_stiffness_ratio", "damper_ratio", "spring_ratio", "sprung_mass_ratio",
                  "road_gd_n0_m3", "waviness", "dtps_gain_kpa_per_mm"):
            if d.get(k) is not None:
                d[k] = Estimate(**d[k])
        for k in ("body", "wheel_hop"):
            if d.get(k) is not None:
                d[k] = Peak(**{q: Estimate(**e) for q, e in d[k].items()})
        for k in ("theta",):
            if d.get(k) is not None:
                d[k] = tuple(d[k])
        if d.get("covariance") is not None:
            d["covariance"] = tuple(tuple(r) for r in d["covariance"])
        return cls(**d)


def _initial_theta(model: CornerModel, spectra: Spectra, terms: _RoadTerms,
                   start: np.ndarray | None) -> np.ndarray:
    """Start from ``start`` (or the profile, w = 2); road level and g_p matched to the data."""
    theta = np.zeros(len(THETA_NAMES))
    theta[5] = 2.0
    if start is not None:
        theta[:N_PHYSICAL] = start[:N_PHYSICAL]
        theta[5] = start[5]
    H = _responses(model, theta[None, :N_PHYSICAL], spectra.f_hz)[0]
    unit = np.real(np.diagonal(_road_spectrum(H, terms, theta[5]), axis1=-2, axis2=-1))  # (n_f, 2)
    meas = np.real(np.diagonal(spectra.S_hat, axis1=-2, axis2=-1))
    noise = np.array([model.noise.accelerometer_ms2_rthz, model.noise.dtps_kpa_rthz]) ** 2
    ratio = np.median(np.maximum(meas - noise, 1e-3 * meas) / unit, axis=0)
    theta[4] = np.log(ratio[0])
    theta[6] = 0.5 * np.log(ratio[1] / ratio[0])
    return theta


def fit_corner(model: CornerModel, spectra: Spectra, start: np.ndarray | None = None):
    """Minimise the Whittle negative log-likelihood. Returns (theta, covariance, nll, iterations)."""
    terms = _road_terms(model, spectra)
    cache: dict[bytes, tuple] = {}

    def evaluate(theta):
        key = theta.tobytes()
        if key not in cache:
            cache.clear()
            S, dS = _spectra_and_derivatives(model, theta, spectra, terms)
            Sinv = np.linalg.inv(S)
            A = Sinv @ dS  # (7, n_f, 2, 2): S^-1 dS_k
            resid = Sinv @ (S - spectra.S_hat)
            grad = spectra.dof * np.real(np.einsum("kfij,fji->k", A, resid))
            fisher = spectra.dof * np.real(np.einsum("kfij,lfji->kl", A, A))
            cache[key] = (float(whittle_nll(S, spectra.S_hat, spectra.dof)), grad, fisher)
        return cache[key]

    x0 = _initial_theta(model, spectra, terms, start)
    res = scipy.optimize.minimize(lambda th: evaluate(th)[0], x0, jac=lambda th: evaluate(th)[1],
                                  hess=lambda th: evaluate(th)[2], method="trust-exact",
                                  options={"gtol": 1e-3, "maxiter": 60})
    nll, _, fisher = evaluate(res.x)
    return res.x, np.linalg.inv(fisher), nll, int(res.nit), bool(res.success)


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


def identify_corner(window: Window, params: VehicleParameters, position: str,
                    warm_start: CornerIdentification | None = None,
                    noise: SensorNoise = SensorNoise()) -> CornerIdentification:
    """Identify ``position``'s parameters and peaks from one window (module docstring).

    ``params``: the vehicle's profile (the ratios are to it). ``warm_start``: the previous
    usable result at this corner (its physical parameters and waviness seed the search).
    """
    base = dict(position=position, start_s=window.start_s, end_s=window.end_s)
    if not window.usable:
        return CornerIdentification(usable=False, reason=window.reason, **base)
    spectra = measured_spectra(window.acceleration_ms2[position], window.pressure_kpa[position],
                               window.rate_hz, window.speed_kmh)
    model = CornerModel(params=params, position=position, noise=noise)
    start = np.asarray(warm_start.theta) if warm_start is not None and warm_start.usable else None
    theta, cov, nll, nit, ok = fit_corner(model, spectra, start)
    sd = np.sqrt(np.maximum(np.diag(cov), 0))
    speed = float(np.mean(window.speed_kmh))
    if not ok or not np.all(np.isfinite(sd)) or np.any(np.abs(theta[:N_PHYSICAL]) > _MAX_LOG_RATIO):
        return CornerIdentification(usable=False, reason="fit_failed", mean_speed_kmh=speed,
                                    iterations=nit, **base)
    peaks = _peak_estimates(params, position, theta, cov)
    g_p = Estimate.log_normal(theta[6], sd[6])
    return CornerIdentification(
        usable=True, reason="ok", mean_speed_kmh=speed,
        theta=tuple(map(float, theta)), covariance=tuple(tuple(map(float, r)) for r in cov),
        tyre_stiffness_ratio=Estimate.log_normal(theta[0], sd[0]),
        damper_ratio=Estimate.log_normal(theta[1], sd[1]),
        spring_ratio=Estimate.log_normal(theta[2], sd[2]),
        sprung_mass_ratio=Estimate.log_normal(theta[3], sd[3]),
        road_gd_n0_m3=Estimate.log_normal(theta[4], sd[4]),
        waviness=Estimate.normal(theta[5], sd[5]),
        dtps_gain_kpa_per_mm=Estimate(*(1e-3 * x for x in dataclasses.astuple(g_p))),
        body=peaks["body"], wheel_hop=peaks["wheel_hop"], neg_log_likelihood=nll, iterations=nit,
        **base)


def identify_window(window: Window, params: VehicleParameters,
                    warm_start: dict[str, CornerIdentification] | None = None,
                    noise: SensorNoise = SensorNoise()) -> dict[str, CornerIdentification]:
    """:func:`identify_corner` at every instrumented corner of the window, keyed by position."""
    warm_start = warm_start or {}
    return {p: identify_corner(window, params, p, warm_start.get(p), noise) for p in window.positions}
