"""Maximum likelihood over a few named model parameters, with confidence intervals from the
curvature.

Named parameters (values in natural units)::

    tyre_stiffness_scale_<corner>, damper_scale_<corner>, spring_scale_<corner>
        multiply k_t, c, k at that corner (model.parameters.Faults)
    dtps_gain_scale      multiplies g_p (the DTPS gain is not known exactly)
    payload_kg           payload on the centre line at the CG (Faults.payload_kg)
    road_gd_n0_m3        ISO 8608 level G_d(n0) of the filter's road, m^3
    road_waviness        its waviness w
    road_coherence_cpm   corner n_c of its left-right coherence, cycles/m

The search runs in ``theta``: the logarithm of the positive ones (scales, road
level and coherence corner), the value itself for waviness and payload. With ``H`` the
Hessian of ``-log L`` in theta at the maximum (central differences: the
observed Fisher information), ``cov(theta) = H^-1`` and the interval is
``theta +- z sigma`` mapped back (so asymmetric for the log-parametrised
ones). It is the interval of the model's likelihood: the model's own
approximations (independent rear tracks) make it somewhat optimistic.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import scipy.optimize
import scipy.stats

from model.parameters import CORNERS, Faults, ParameterError, VehicleParameters, apply_faults

from .discrete import AntiAlias, Sensors
from .road import RoadModel
from .window import BURN_IN_S, log_likelihood

_SCALES = {"tyre_stiffness_scale": "tyre_stiffness_scale", "damper_scale": "damper_scale",
           "spring_scale": "spring_scale"}
#: Every parameter name the likelihood functions take.
PARAMETER_NAMES: tuple[str, ...] = (
    tuple(f"{s}_{c}" for s in _SCALES for c in CORNERS)
    + ("dtps_gain_scale", "payload_kg", "road_gd_n0_m3", "road_waviness", "road_coherence_cpm"))
_ROAD_FIELDS = {"road_gd_n0_m3": "gd_n0_m3", "road_waviness": "waviness",
                "road_coherence_cpm": "coherence_cpm"}
#: Parameters fitted in natural units (the rest in log), each with its central-difference step.
_LINEAR = {"payload_kg": 1.0, "road_waviness": 2e-3}
_LOG_STEP = 2e-3
#: Default search bounds in natural units.
BOUNDS: Mapping[str, tuple[float, float]] = {
    **{name: (0.2, 5.0) for name in PARAMETER_NAMES if "scale" in name},
    "payload_kg": (0.0, 1000.0), "road_gd_n0_m3": (1e-7, 1e-1), "road_waviness": (1.2, 2.8),
    "road_coherence_cpm": (0.005, 1.0)}


def with_parameters(params: VehicleParameters, road: RoadModel,
                    values: Mapping[str, float]) -> tuple[VehicleParameters, RoadModel]:
    """``params`` and ``road`` with the named ``values`` applied (module docstring)."""
    # keyword arguments by field name: Any, as mypy cannot tell which field a ** entry fills
    scales: dict[str, Any] = {f: {} for f in _SCALES.values()}
    road_changes: dict[str, Any] = {}
    payload = 0.0
    for name, value in values.items():
        if name not in PARAMETER_NAMES:
            raise ParameterError(name, f"unknown parameter; known: {', '.join(PARAMETER_NAMES)}")
        value = float(value)
        if name == "dtps_gain_scale":
            params = params.replace(dtps_gain_kpa_per_mm=params.dtps_gain_kpa_per_mm * value)
        elif name == "payload_kg":
            payload = value
        elif name.startswith("road_"):
            road_changes[_ROAD_FIELDS[name]] = value
        else:
            stem, corner = next((s, name[len(s) + 1:]) for s in _SCALES if name.startswith(s + "_"))
            scales[_SCALES[stem]][corner] = value
    faulted = apply_faults(params, Faults(**scales, payload_kg=payload))
    return faulted, replace(road, **road_changes)


def log_likelihood_grid(y, fs_hz: float, speed_kmh, params: VehicleParameters,
                        candidates: Sequence[Mapping[str, float]], sensors: Sensors = Sensors(),
                        road: RoadModel = RoadModel(), *, anti_alias: AntiAlias | None = None,
                        burn_in_s: float = BURN_IN_S) -> np.ndarray:
    """log L of window ``y`` (n_y, N) for each set of named parameter values: (n_candidates,).

    Each candidate costs one model (Van Loan, DARE, modal form; about 10 ms)
    and one innovations-only run of the window.
    """
    out = np.empty(len(candidates))
    for i, values in enumerate(candidates):
        p, r = with_parameters(params, road, values)
        out[i] = log_likelihood(y, fs_hz, speed_kmh, p, sensors, r, anti_alias=anti_alias,
                                burn_in_s=burn_in_s)
    return out


@dataclass(frozen=True)
class LikelihoodFit:
    """Maximum-likelihood values of ``names`` with ``confidence`` intervals from the observed
    information.

    ``std`` and the interval are nan when the Hessian at the maximum is not positive definite.
    """

    names: tuple[str, ...]
    values: np.ndarray  #: (k,) natural units
    std: np.ndarray  #: (k,) delta-method standard deviations, natural units
    ci_low: np.ndarray  #: (k,)
    ci_high: np.ndarray  #: (k,)
    theta_covariance: np.ndarray  #: (k, k) in the search coordinates
    log_likelihood: float
    confidence: float
    converged: bool
    n_evaluations: int

    def __getitem__(self, name: str) -> float:
        return float(self.values[self.names.index(name)])

    def as_dict(self) -> dict:
        """A JSON-ready dict: name -> {value, std, ci_low, ci_high}."""
        return {n: {"value": float(v), "std": float(s), "ci_low": float(lo), "ci_high": float(hi)}
                for n, v, s, lo, hi in zip(self.names, self.values, self.std, self.ci_low,
                                           self.ci_high)}


def _to_theta(name: str, value: float) -> float:
    return value if name in _LINEAR else float(np.log(value))


def _from_theta(name: str, theta: float) -> float:
    return theta if name in _LINEAR else float(np.exp(theta))


def fit_parameters(y, fs_hz: float, speed_kmh, params: VehicleParameters,
                   initial: Mapping[str, float], sensors: Sensors = Sensors(),
                   road: RoadModel = RoadModel(), *,
                   anti_alias: AntiAlias | None = None, burn_in_s: float = BURN_IN_S,
                   bounds: Mapping[str, tuple[float, float]] | None = None,
                   confidence: float = 0.95) -> LikelihoodFit:
    """Maximise log L of window ``y`` (n_y, N) over the parameters named in ``initial`` (their
    start values).

    scipy.optimize.minimize (L-BFGS-B, bounded) on -log L / N in theta, then
    the Hessian of -log L by central differences (steps 2e-3 in log for the
    scales and road level and coherence, 2e-3 for waviness, 1 kg for payload).
    """
    names = tuple(initial)
    limits = {**BOUNDS, **(bounds or {})}
    n_samples = np.asarray(y).shape[-1]
    evaluations = 0

    def neg_ll(theta: np.ndarray) -> float:
        nonlocal evaluations
        evaluations += 1
        values = {n: _from_theta(n, t) for n, t in zip(names, theta)}
        p, r = with_parameters(params, road, values)
        return -float(log_likelihood(y, fs_hz, speed_kmh, p, sensors, r, anti_alias=anti_alias,
                                     burn_in_s=burn_in_s))

    theta0 = np.array([_to_theta(n, initial[n]) for n in names])
    theta_bounds = [tuple(_to_theta(n, b) for b in limits[n]) for n in names]
    steps = np.array([_LINEAR.get(n, _LOG_STEP) for n in names])
    opt = scipy.optimize.minimize(lambda t: neg_ll(t) / n_samples, theta0, method="L-BFGS-B",
                                  bounds=theta_bounds, options={"eps": 0.25 * steps})
    hessian = _hessian(neg_ll, opt.x, steps)
    cov = np.linalg.inv(hessian)
    # a Hessian that is not positive definite (a flat or bounded direction) gives no interval
    sigma = (np.sqrt(np.diag(cov)) if np.linalg.eigvalsh(hessian).min() > 0
             else np.full(len(names), np.nan))
    z = scipy.stats.norm.ppf(0.5 + confidence / 2)
    values = np.array([_from_theta(n, t) for n, t in zip(names, opt.x)])
    low = np.array([_from_theta(n, t - z * s) for n, t, s in zip(names, opt.x, sigma)])
    high = np.array([_from_theta(n, t + z * s) for n, t, s in zip(names, opt.x, sigma)])
    std = np.where([n in _LINEAR for n in names], sigma, values * sigma)
    return LikelihoodFit(names=names, values=values, std=std, ci_low=low, ci_high=high,
                         theta_covariance=cov, log_likelihood=-opt.fun * n_samples,
                         confidence=confidence,
                         converged=bool(opt.success), n_evaluations=evaluations)


def _hessian(f, x: np.ndarray, h: np.ndarray) -> np.ndarray:
    """Central-difference Hessian of f at x with steps h:
    (f(x + a) - f(x + b) - ...) / (4 h_i h_j)."""
    k = x.size
    H = np.empty((k, k))
    f0 = f(x)
    E = np.diag(h)
    for i in range(k):
        H[i, i] = (f(x + E[i]) - 2 * f0 + f(x - E[i])) / h[i] ** 2
        for j in range(i):
            H[i, j] = H[j, i] = (f(x + E[i] + E[j]) - f(x + E[i] - E[j]) - f(x - E[i] + E[j])
                                 + f(x - E[i] - E[j])) / (4 * h[i] * h[j])
    return H
