"""Prognosis: the trend of a corner's parameter against its baseline, and when it reaches a limit.

For one corner and parameter (tyre stiffness, damper, spring), usable windows n at data
times t_n (days, 0 at the latest window) give log ratios to the baseline
``y_n = x_n - mu_b`` with stds ``s_n = sqrt(sigma_n^2 + tau^2)`` (as the decision's, see
:mod:`detectors.decision`). Each is taken to the contract's quantity q_n (pressure drop in % of
nominal through ``k_t(p) = k_t0 (alpha + (1 - alpha) p / p0)``, or damping / stiffness change in
%), std ``|dq/dy| s_n``: a leak is a straight line in pressure, not in log stiffness. Weighted
least squares of the line ``q = a + b t``:

    beta = (X^T W X)^-1 X^T W q,   X = [1, t_n],   W = diag(1 / sd(q_n)^2),
    cov(beta) = (X^T W X)^-1 max(1, chi^2 / (n - 2))

so ``a`` is the value now and ``b`` its rate per day; the reduced chi-square inflates the
covariance when the windows scatter more than their stds say. ``dq/dy`` is taken on the fitted
line (a second pass), not at each window's noisy value, which would weight windows with more
loss more. The baseline centre's own std ``sigma_b`` is common to every window: it adds
``(|dq/dy| sigma_b)^2`` to var(a) and not to var(b).

What the line is good for (``status``):

* ``reached``: ``a`` is past the limit ``q_h`` (the vocabulary's ``limit_pct``): 0 days;
* ``too_short``: the windows span under :data:`MIN_SPAN_DAYS`: a rate per day from one drive
  is an extrapolation, so no prediction;
* ``not_steady``: a quadratic term is significant (|c| > :data:`Z_TREND` sd(c)): the change
  is not steady (a ramp that stopped, a step), so no prediction, and ``now`` is the weighted
  mean of the last day's windows rather than the line's end;
* ``trend``: ``b`` points towards the limit beyond :data:`Z_TREND` sd(b) (one-sided: 0.13 % of
  steady chains, 1.6 % of a steady vehicle's 12), and the limit is reached after

      T = (q_h - a) / b   days,   var(T) = (var(a) + 2 T cov(a, b) + T^2 var(b)) / b^2

  (delta method), with Fieller's 95 % interval (:func:`days_to_limit`), which stays right
  for weak trends where the delta method's falls short on the far side;
* ``no_trend``: otherwise.

Without a prediction, what the windows do support is said instead: ``detectable_rate_per_day``
``= Z_TREND sd(b)``, the slowest steady change towards the limit that would have shown as a
trend (any change there is, is slower), and with it ``limit_beyond_days`` ``= (q_h - a) /``
that rate: a steady change reaching the limit sooner would have shown. With windows at a
steady rate over a span D, ``sd(b)`` falls as ``D^(-3/2)`` (n grows as D, the spread of t as
D), so twice the span of driving shows a 2.8 times slower change. ``too_short`` also says
``more_span_days``: how much longer the windows must span.

The time axis is data time, so a slow leak shows as kPa per calendar day, observed while
driving. Errors shared by the windows of one drive (tyre temperature, say) are not modelled:
the reduced chi-square takes them in only on average.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np

from model.parameters import VehicleParameters

from .baseline import ParameterBaseline
from .decision import contract_quantity
from .identification import Z95
from .vocabulary import BY_NAME, PARAMETER_NAMES, TYRE

#: Fewest windows for a trend (a line through fewer says nothing about its scatter).
MIN_WINDOWS = 10
#: Shortest span of windows that gives a rate per day, days.
MIN_SPAN_DAYS = 1.0
#: One-sided significance of a trend, and of a curvature, in standard deviations.
Z_TREND = 3.0
DAY_S = 86400.0

Status = Literal["reached", "trend", "no_trend", "too_short", "not_steady"]


@dataclass(frozen=True)
class Trend:
    """A weighted straight line ``q = a + b t``: ``level`` a (now), ``rate_per_day`` b,
    ``covariance`` 2x2 of (a, b); ``windows``, ``span_days``: what it is fitted to;
    ``chi2_reduced``: scatter about the line relative to the stds; ``curvature_z``: a
    quadratic term's estimate over its std (the line's lack of fit)."""

    level: float
    rate_per_day: float
    covariance: tuple[tuple[float, float], tuple[float, float]]
    windows: int
    span_days: float
    chi2_reduced: float
    curvature_z: float


@dataclass(frozen=True)
class Prognosis:
    """A parameter's value and rate in the contract's units, and the days until its limit.

    ``quantity``: ``pressure_drop_pct``, ``damping_change_pct`` or ``stiffness_change_pct``;
    ``now``/``now_std`` its value at the latest window, ``rate_per_day``/``_std`` its rate;
    ``limit`` the value the service calls a fault; ``status`` (see the module); with status
    ``trend``, ``days_to_limit``, its std and 95 % interval (0 days when ``reached``, else
    None); ``leak_kpa_per_day`` for tyres (pressure lost a day). Without a prediction
    (``no_trend``, ``too_short``, ``not_steady``): ``detectable_rate_per_day`` (towards the
    limit's side) and ``limit_beyond_days``; ``too_short``: ``more_span_days`` (the module).
    """

    quantity: str
    status: Status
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
    leak_kpa_per_day: float | None = None
    leak_kpa_per_day_std: float | None = None
    detectable_rate_per_day: float | None = None
    limit_beyond_days: float | None = None
    more_span_days: float | None = None


def _wls(x: np.ndarray, q: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Weighted least squares of q on the columns of x: (beta, inflated covariance, chi2_red)."""
    information = x.T @ (w[:, None] * x)
    beta = np.linalg.solve(information, x.T @ (w * q))
    chi2_reduced = float(w @ (q - x @ beta) ** 2 / (q.size - x.shape[1]))
    return beta, np.linalg.inv(information) * max(1.0, chi2_reduced), chi2_reduced


def fit_trend(t_days: np.ndarray, q: np.ndarray, q_std: np.ndarray) -> Trend:
    """Weighted least squares of ``q = a + b t`` (``t_days`` with 0 at the latest window),
    ``q_std`` the stds of ``q``; the covariance inflated by the reduced chi-square if over 1;
    and the significance of a quadratic term."""
    t_days, q, q_std = (np.asarray(v, dtype=float) for v in (t_days, q, q_std))
    if t_days.size < MIN_WINDOWS:
        raise ValueError(f"a trend needs {MIN_WINDOWS} windows or more, not {t_days.size}")
    if np.ptp(t_days) == 0.0 or not np.all(q_std > 0):
        raise ValueError("a trend needs windows at different times, with stds above zero")
    w = 1.0 / q_std**2
    line = np.column_stack([np.ones_like(t_days), t_days])
    beta, covariance, chi2_reduced = _wls(line, q, w)
    c, c_cov, _ = _wls(np.column_stack([line, t_days**2]), q, w)
    (var_a, cov_ab), (cov_ba, var_b) = covariance.tolist()
    return Trend(float(beta[0]), float(beta[1]), ((var_a, cov_ab), (cov_ba, var_b)),
                 int(t_days.size), float(np.ptp(t_days)), chi2_reduced,
                 float(c[2] / np.sqrt(c_cov[2, 2])))


def days_to_limit(trend: Trend, limit: float, level_var: float | None = None
                  ) -> tuple[float, float, tuple[float, float]] | None:
    """(T, sd T, 95 % interval) until the line reaches ``limit`` from the baseline's side (0 is
    the baseline), None without a significant trend towards it; ``level_var``: var(a) if not
    the line's. sd T by the delta method; the interval is Fieller's: the T with

        (q_h - a - b T)^2 <= 1.96^2 (var(a) + 2 T cov(a, b) + T^2 var(b)),

    the roots of a quadratic, bounded since |b| > 1.96 sd(b) (the delta method's symmetric
    interval falls short on the far side when b is only a few sd)."""
    (var_a, cov_ab), (_, var_b) = trend.covariance
    var_a = var_a if level_var is None else level_var
    b = trend.rate_per_day
    if b * np.sign(limit) <= Z_TREND * np.sqrt(var_b):
        return None
    d, z2 = limit - trend.level, Z95**2
    days = d / b
    quadratic = (b * b - z2 * var_b, -2.0 * (d * b + z2 * cov_ab), d * d - z2 * var_a)
    low, high = np.sort(np.roots(quadratic).real)
    return (float(days), float(np.sqrt(var_a + 2 * days * cov_ab + days**2 * var_b) / abs(b)),
            (max(0.0, float(low)), float(high)))


def _log_ratio(name: str, q: np.ndarray, params: VehicleParameters) -> np.ndarray:
    """The inverse of :func:`~detectors.decision.contract_quantity`."""
    if name == TYRE.name:
        alpha = params.tyre_carcass_share
        return np.log(alpha + (1.0 - alpha) * (1.0 - q / 100.0))
    return np.log1p(q / 100.0)


def prognosis(name: str, t_days: np.ndarray, log_ratio: np.ndarray, log_std: np.ndarray,
              params: VehicleParameters, baseline_std: float = 0.0) -> Prognosis:
    """The trend of parameter ``name`` (a fault parameter of :mod:`detectors.vocabulary`) from
    windows at ``t_days`` (0 at the latest) with log ratios to the baseline and their stds, in
    the contract's units; ``baseline_std``: the std of the baseline's centre (log ratio)."""
    parameter = BY_NAME[name]
    limit = parameter.limit_pct
    t_days, log_std = np.asarray(t_days, dtype=float), np.asarray(log_std, dtype=float)
    q, dq_dy = contract_quantity(name, np.asarray(log_ratio, dtype=float), params)
    first = fit_trend(t_days, q, np.abs(dq_dy) * log_std)
    on_line = np.clip(first.level + first.rate_per_day * t_days, q.min(), q.max())
    _, dq_dy_line = contract_quantity(name, _log_ratio(name, on_line, params), params)
    trend = fit_trend(t_days, q, np.abs(dq_dy_line) * log_std)
    (var_a, _), (_, var_b) = trend.covariance
    base_var = (dq_dy_line[np.argmax(t_days)] * baseline_std) ** 2
    now, now_var = trend.level, var_a + base_var
    found = None
    if abs(trend.curvature_z) > Z_TREND:
        recent = t_days > -1.0
        w = 1.0 / (dq_dy_line[recent] * log_std[recent]) ** 2
        now = float(np.sum(w * q[recent]) / np.sum(w))
        chi2_recent = float(w @ (q[recent] - now) ** 2) / max(1, w.size - 1)
        now_var = max(1.0, chi2_recent) / float(np.sum(w)) + base_var
    status: Status
    if (now - limit) * np.sign(limit) >= 0:
        status, found = "reached", (0.0, 0.0, (0.0, 0.0))
    elif trend.span_days < MIN_SPAN_DAYS:
        status = "too_short"
    elif abs(trend.curvature_z) > Z_TREND:
        status = "not_steady"
    else:
        found = days_to_limit(trend, limit, now_var)
        status = "no_trend" if found is None else "trend"
    days, days_std, days_ci = found if found is not None else (None, None, None)
    support = {}
    if status in ("no_trend", "too_short", "not_steady"):
        detectable = float(np.sign(limit) * Z_TREND * np.sqrt(var_b))
        support = {"detectable_rate_per_day": detectable,
                   "limit_beyond_days": float((limit - now) / detectable)}
        if status == "too_short":
            support["more_span_days"] = MIN_SPAN_DAYS - trend.span_days
    leak = {}
    if parameter is TYRE:
        kpa_per_pct = params.tyre_pressure_bar  # 100 kPa/bar x p0 / 100 %
        leak = {"leak_kpa_per_day": trend.rate_per_day * kpa_per_pct,
                "leak_kpa_per_day_std": float(np.sqrt(var_b)) * kpa_per_pct}
    return Prognosis(
        quantity=parameter.quantity, status=status, now=float(now),
        now_std=float(np.sqrt(now_var)), rate_per_day=trend.rate_per_day,
        rate_per_day_std=float(np.sqrt(var_b)), limit=limit, days_to_limit=days,
        days_to_limit_std=days_std, days_to_limit_ci=days_ci, windows=trend.windows,
        span_days=trend.span_days, **leak, **support)


def corner_prognoses(end_s: np.ndarray, log_ratios: Mapping[str, tuple[np.ndarray, np.ndarray]],
                     levels: Mapping[str, ParameterBaseline], params: VehicleParameters,
                     since_s: Mapping[str, float] | None = None) -> dict[str, Prognosis]:
    """A corner's prognoses from its usable windows ending at ``end_s`` (data time, s).

    ``log_ratios[name]``: the windows' log ratios to nominal and their stds (x_n, sigma_n) for
    each fault parameter; ``levels``: the baseline's; ``since_s[name]``: only windows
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
                              np.hypot(np.asarray(sigma)[keep], level.tau), params, level.std)
    return out


#: The corners that share an axle (and so the same tyres, dampers and springs when healthy).
AXLES = (("front_left", "front_right"), ("rear_left", "rear_right"))


@dataclass(frozen=True)
class BaselineWarning:
    """A ready baseline that already reads a fault: at ``position``, ``name`` (a fault
    parameter) is ``size`` in the contract's quantity (``quantity``; its 95 % interval
    ``size_ci``) from ``reference``: the profile (or its calibration), or the other corner of
    the axle."""

    position: str
    name: str
    reference: str  #: "profile" or the other corner's position
    quantity: str
    size: float
    size_ci: tuple[float, float]


def baseline_warnings(levels: Mapping[str, Mapping[str, ParameterBaseline]],
                      params: VehicleParameters) -> tuple[BaselineWarning, ...]:
    """What a ready baseline says about the car before any change: a corner whose learned level
    is past a fault's limit (``limit_pct``) with its whole 95 % interval, from the profile
    (a tyre already 30 % low when the car was registered is learned as its healthy level, so
    later windows will never call it a fault) or from the other corner of its axle (both
    instrumented: the same tyres and parts, so a gap between them is a fault whatever the
    profile says). ``levels``: position -> parameter -> the baseline's level (log ratio to the
    profile, the std of that centre). Limits are one-sided, as faults are losses."""
    out = []

    def check(position: str, name: str, reference: str, log_ratio: float, std: float) -> None:
        limit = BY_NAME[name].limit_pct
        ends = [float(contract_quantity(name, log_ratio + z * std, params)[0])
                for z in (-Z95, 0.0, Z95)]
        low, size, high = min(ends), ends[1], max(ends)
        past = low > limit if limit > 0 else high < limit  # the whole interval beyond it
        if past:
            out.append(BaselineWarning(position, name, reference, BY_NAME[name].quantity, size,
                                       (low, high)))

    for position, corner in levels.items():
        for name, level in corner.items():
            check(position, name, "profile", level.log_ratio, level.std)
    for pair in AXLES:
        if all(p in levels for p in pair):
            for position, other in (pair, pair[::-1]):
                for name in PARAMETER_NAMES:
                    a, b = levels[position][name], levels[other][name]
                    check(position, name, other, a.log_ratio - b.log_ratio,
                          float(np.hypot(a.std, b.std)))
    return tuple(out)
