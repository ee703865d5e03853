"""Prognosis: the trend of a corner's parameter against its baseline, and when it reaches a limit.

For one corner and parameter (tyre stiffness, damper, spring), usable windows n at data
times t_n (days, 0 at the latest window) give log ratios to the baseline
``y_n = x_n - mu_b`` with stds ``s_n = sqrt(sigma_n^2 + tau^2)`` (as the decision's, see
:mod:`detectors.decision`). Each is taken to the contract's quantity q_n (pressure drop in %
of nominal through ``k_t(p) = k_t0 (alpha + (1 - alpha) p / p0)``, or damping / stiffness
change in %), std ``|dq/dy| s_n``: a leak is a straight line in pressure, not in log
stiffness. Weighted least squares of the line ``q = a + b t``:

    beta = (X^T W X)^-1 X^T W q,   X = [1, t_n],   W = diag(1 / sd(q_n)^2),
    cov(beta) = (X^T W X)^-1 max(1, chi^2 / (n - 2))

so ``a`` is the value now and ``b`` its rate per day; the reduced chi-square inflates the
covariance when the windows scatter more than their stds say. The limit ``q_h``
(:data:`LIMITS`) is the size the service calls a fault worth acting on. If ``a`` is past it
the limit is reached (0 days); else, if the trend towards it is significant
(``|b| > 1.96 sd(b)``, the right sign), it is reached after

    T = (q_h - a) / b   days,   var(T) = (var(a) + 2 T cov(a, b) + T^2 var(b)) / b^2

(delta method), otherwise there is no prediction.

The time axis is data time, so a slow leak shows as kPa per calendar day, observed while
driving (the trend needs windows on more than one drive to be precise).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from model.parameters import VehicleParameters, pressure_drop_pct

from .baseline import ParameterBaseline
from .identification import Z95

#: The limits in the contract's units, from the baseline: UN R141's tyre-pressure warning at
#: 20 % low, and the damper and spring changes the service's targets call faults.
LIMITS = {"tyre_stiffness": ("pressure_drop_pct", 20.0), "damper": ("damping_change_pct", -30.0),
          "spring": ("stiffness_change_pct", -25.0)}
#: Fewest windows for a trend (a line through fewer says nothing about its scatter).
MIN_WINDOWS = 10
DAY_S = 86400.0


@dataclass(frozen=True)
class Trend:
    """A weighted straight line ``q = a + b t``: ``level`` a (now), ``rate_per_day`` b,
    ``covariance`` 2x2 of (a, b); ``windows``, ``span_days``: what it is fitted to;
    ``chi2_reduced``: scatter about the line relative to the stds."""

    level: float
    rate_per_day: float
    covariance: tuple[tuple[float, float], tuple[float, float]]
    windows: int
    span_days: float
    chi2_reduced: float


@dataclass(frozen=True)
class Prognosis:
    """A parameter's value and rate in the contract's units, and the days until its limit.

    ``quantity``: ``pressure_drop_pct``, ``damping_change_pct`` or ``stiffness_change_pct``;
    ``now``/``now_std`` its value on the line at the latest window, ``rate_per_day``/``_std``
    its rate; ``limit`` the value the service calls a fault; ``days_to_limit`` (0 if reached;
    None without a significant trend towards it), ``days_to_limit_std`` and the 95 % interval;
    ``rate_kpa_per_day`` for tyres (a leak is positive).
    """

    quantity: str
    now: float
    now_std: float
    rate_per_day: float
    rate_per_day_std: float
    limit: float
    days_to_limit: float | None
    days_to_limit_std: float | None
    days_to_limit_ci: tuple[float, float] | None
    windows: int
    span_days: float
    rate_kpa_per_day: float | None = None
    rate_kpa_per_day_std: float | None = None


def fit_trend(t_days: np.ndarray, q: np.ndarray, q_std: np.ndarray) -> Trend:
    """Weighted least squares of ``q = a + b t`` (``t_days`` with 0 at the latest window),
    ``q_std`` the stds of ``q``; the covariance inflated by the reduced chi-square if over 1."""
    t_days, q, q_std = (np.asarray(v, dtype=float) for v in (t_days, q, q_std))
    if t_days.size < MIN_WINDOWS:
        raise ValueError(f"a trend needs {MIN_WINDOWS} windows or more, not {t_days.size}")
    x = np.column_stack([np.ones_like(t_days), t_days])
    w = 1.0 / q_std**2
    information = x.T @ (w[:, None] * x)
    beta = np.linalg.solve(information, x.T @ (w * q))
    chi2_reduced = float(w @ (q - x @ beta) ** 2 / (t_days.size - 2))
    covariance = np.linalg.inv(information) * max(1.0, chi2_reduced)
    return Trend(float(beta[0]), float(beta[1]), tuple(map(tuple, covariance.tolist())),
                 int(t_days.size), float(np.ptp(t_days)), chi2_reduced)


def days_to_limit(trend: Trend, limit: float) -> tuple[float, float] | None:
    """(T, sd T) until the line reaches ``limit`` from the baseline's side (0 is the baseline):
    (0, 0) if past it now, None without a significant trend towards it."""
    (var_a, cov_ab), (_, var_b) = trend.covariance
    towards = np.sign(limit)
    if (trend.level - limit) * towards >= 0:
        return 0.0, 0.0
    b = trend.rate_per_day
    if b * towards <= Z95 * np.sqrt(var_b):
        return None
    days = (limit - trend.level) / b
    return float(days), float(np.sqrt(var_a + 2 * days * cov_ab + days**2 * var_b) / abs(b))


def quantity(name: str, log_ratio: np.ndarray, params: VehicleParameters
             ) -> tuple[np.ndarray, np.ndarray]:
    """The contract's quantity of log ratios to the baseline, and dq/dy."""
    ratio = np.exp(np.asarray(log_ratio, dtype=float))
    if name == "tyre_stiffness":
        alpha = params.tyre_carcass_share
        return pressure_drop_pct(ratio, alpha), -100.0 * ratio / (1.0 - alpha)
    return 100.0 * (ratio - 1.0), 100.0 * ratio


def prognosis(name: str, t_days: np.ndarray, log_ratio: np.ndarray, log_std: np.ndarray,
              params: VehicleParameters) -> Prognosis:
    """The trend of parameter ``name`` (a :data:`LIMITS` key) from windows at ``t_days`` (0 at
    the latest) with log ratios to the baseline and their stds, in the contract's units."""
    name_of_quantity, limit = LIMITS[name]
    q, dq_dy = quantity(name, log_ratio, params)
    trend = fit_trend(t_days, q, np.abs(dq_dy) * np.asarray(log_std, dtype=float))
    (var_a, _), (_, var_b) = trend.covariance
    found = days_to_limit(trend, limit)
    days, days_std = found if found is not None else (None, None)
    kpa = {}
    if name == "tyre_stiffness":
        kpa_per_pct = params.tyre_pressure_bar  # 100 kPa/bar x p0 / 100 %
        kpa = {"rate_kpa_per_day": trend.rate_per_day * kpa_per_pct,
               "rate_kpa_per_day_std": float(np.sqrt(var_b)) * kpa_per_pct}
    return Prognosis(
        quantity=name_of_quantity, now=trend.level, now_std=float(np.sqrt(var_a)),
        rate_per_day=trend.rate_per_day, rate_per_day_std=float(np.sqrt(var_b)), limit=limit,
        days_to_limit=days, days_to_limit_std=days_std,
        days_to_limit_ci=None if days is None else (max(0.0, days - Z95 * days_std),
                                                     days + Z95 * days_std),
        windows=trend.windows, span_days=trend.span_days, **kpa)


def corner_prognoses(end_s: np.ndarray, log_ratios: Mapping[str, tuple[np.ndarray, np.ndarray]],
                     levels: Mapping[str, ParameterBaseline], params: VehicleParameters,
                     since_s: Mapping[str, float] | None = None) -> dict[str, Prognosis]:
    """A corner's prognoses from its usable windows ending at ``end_s`` (data time, s).

    ``log_ratios[name]``: the windows' log ratios to nominal and their stds (x_n, sigma_n) for
    each :data:`LIMITS` parameter; ``levels``: the baseline's; ``since_s[name]``: only windows
    ending after it count. Time 0 is the corner's latest window; a parameter with fewer than
    :data:`MIN_WINDOWS` windows gets none.
    """
    end_s = np.asarray(end_s, dtype=float)
    since_s = since_s or {}
    out = {}
    for name, (x, sigma) in log_ratios.items():
        keep = end_s > since_s.get(name, -np.inf)
        if np.count_nonzero(keep) < MIN_WINDOWS:
            continue
        level = levels[name]
        out[name] = prognosis(name, (end_s[keep] - end_s.max()) / DAY_S,
                              np.asarray(x)[keep] - level.log_ratio,
                              np.hypot(np.asarray(sigma)[keep], level.tau), params)
    return out
