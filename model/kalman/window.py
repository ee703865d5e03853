"""One analysis window through the filter: estimates, innovations, NIS, log-likelihood, ride
metrics.

Speed comes from the speed channel: its mean over blocks of :data:`SPEED_BLOCK_S`
is rounded to a geometric grid of ratio :data:`SPEED_BIN_RATIO` (model speed
within 0.5 % of the true one: a 2 % error already lowered the NIS by 2.7 %,
more than its 95 % band on a minute of data), consecutive blocks in one bin
form a segment, and each segment runs the steady-state filter of its speed
(models and gains are cached per bin, about 15 ms to build one), the state
carried over from one to the next.

The data's Gaussian log-likelihood under the model is, from the innovations
``e[k]`` and their covariance ``S`` (steady per segment)::

    log L = sum_k -1/2 (log det(2 pi S) + e[k]' S^-1 e[k])

over the samples after the burn-in (the steady-state filter starts from x = 0,
not from the data's state). ``e' S^-1 e`` is the normalised innovation squared
(NIS); for a consistent filter its mean over N samples is chi^2(N n_y) / N.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import scipy.stats

from model.comfort import ComfortReport, comfort_report
from model.parameters import CORNERS, Faults, ParameterError, VehicleParameters, apply_faults

from .discrete import MIN_SPEED_KMH, QUANTITIES, AntiAlias, Sensors, filter_model
from .filters import (
    SteadyStateFilter,
    run_steady_state,
    smooth_steady_state,
    smoother_gains,
    steady_state,
)
from .resample import ANALYSIS_FS_HZ, decimate
from .road import RoadModel

#: Speed grid ratio between neighbouring model speeds.
SPEED_BIN_RATIO = 1.01
#: Block over which the speed channel is averaged before binning, s.
SPEED_BLOCK_S = 1.0
#: Samples left out of the likelihood and the NIS test at the start of a window, s.
BURN_IN_S = 2.0
#: Contact force below this share of the static load counts as near lift-off.
LIFT_OFF_MARGIN = 0.1


def speed_segments(speed_kmh, n_samples: int, fs_hz: float,
                   bin_ratio: float = SPEED_BIN_RATIO) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-constant model speed: (boundaries (n_seg + 1,) sample indices, speeds (n_seg,)
    km/h).

    A scalar speed is one segment at that speed. An array (n_samples,) is averaged
    per block of SPEED_BLOCK_S, rounded to v_min r^round(log(v / v_min) / log r)
    (v_min = MIN_SPEED_KMH, r = ``bin_ratio``), and equal neighbours are merged.
    """
    v = np.asarray(speed_kmh, dtype=float)
    if v.ndim == 0:
        return np.array([0, n_samples]), np.array([float(v)])
    if v.shape != (n_samples,):
        raise ParameterError("speed_kmh",
                             f"must be a scalar or have shape ({n_samples},), got {v.shape}")
    if not np.all(np.isfinite(v)) or np.any(v < 0):
        raise ParameterError("speed_kmh", "must be finite and >= 0")
    block = max(1, int(round(SPEED_BLOCK_S * fs_hz)))
    starts = np.arange(0, n_samples, block)
    mean = np.add.reduceat(v, starts) / np.diff(np.append(starts, n_samples))
    step = np.log(bin_ratio)
    grid = np.round(np.log(np.maximum(mean, MIN_SPEED_KMH) / MIN_SPEED_KMH) / step)
    change = np.flatnonzero(np.diff(grid)) + 1
    first = np.concatenate([[0], change])
    return np.append(starts[first], n_samples), MIN_SPEED_KMH * np.exp(grid[first] * step)


@dataclass(frozen=True)
class NisTest:
    """Chi-square consistency of the mean NIS over ``n_samples`` samples of ``dof`` channels.

    Under the model N * mean_nis ~ chi^2(N dof) (white innovations); the band is
    the two-sided ``1 - alpha`` interval of mean_nis, ``p_value`` two-sided.
    """

    mean_nis: float
    dof: int
    n_samples: int
    lower: float
    upper: float
    alpha: float
    p_value: float

    @property
    def consistent(self) -> bool:
        return self.lower <= self.mean_nis <= self.upper


@dataclass(frozen=True)
class KalmanResult:
    """The filter over one window of N samples at ``fs_hz`` (units of model.system.OUTPUT_UNITS).

    ``estimates``/``std`` (n_q, N): posterior mean and standard deviation of each
    of ``quantities`` (smoothed or filtered, ``smoothed``); ``covariance``
    (n_seg, n_q, n_q): their joint covariance per speed segment (for the
    smoother its steady value, which grows to the filter's over the window's
    last second or so); ``innovations`` (n_y, N) and
    ``innovation_covariance`` (n_seg, n_y, n_y); ``nis`` (N,);
    ``log_likelihood`` over samples ``burn_in`` .. N-1;
    ``segments`` (n_seg + 1,) sample boundaries with model ``segment_speed_kmh``.
    """

    fs_hz: float
    quantities: tuple[str, ...]
    measurements: tuple[str, ...]
    estimates: np.ndarray
    std: np.ndarray
    covariance: np.ndarray
    innovations: np.ndarray
    innovation_covariance: np.ndarray
    nis: np.ndarray
    log_likelihood: float
    burn_in: int
    segments: np.ndarray
    segment_speed_kmh: np.ndarray
    smoothed: bool  #: estimates from the RTS smoother (else the causal filter)
    params: VehicleParameters

    def __getitem__(self, name: str) -> np.ndarray:
        """The estimate (N,) of one quantity."""
        return self.estimates[self.quantities.index(name)]

    def std_of(self, name: str) -> np.ndarray:
        """The posterior standard deviation (N,) of one quantity."""
        return self.std[self.quantities.index(name)]

    def nis_test(self, alpha: float = 0.05) -> NisTest:
        """Chi-square test of the mean NIS after the burn-in (scipy.stats.chi2)."""
        nis = self.nis[self.burn_in:]
        n, dof = nis.size, len(self.measurements)
        chi2 = scipy.stats.chi2(n * dof)
        total = float(nis.sum())
        p = 2 * min(chi2.cdf(total), chi2.sf(total))
        return NisTest(mean_nis=total / n, dof=dof, n_samples=n, lower=chi2.ppf(alpha / 2) / n,
                       upper=chi2.ppf(1 - alpha / 2) / n, alpha=alpha, p_value=float(p))


def _segment_filters(params, sensors, road, fs_hz, speed_kmh, n_samples, anti_alias, quantities):
    bounds, speeds = speed_segments(speed_kmh, n_samples, fs_hz)
    return bounds, speeds, [steady_state(filter_model(params, sensors, road, fs_hz, float(v),
                                                      anti_alias, tuple(quantities)))
                            for v in speeds]


def _run_segments(filters: list[SteadyStateFilter], bounds: np.ndarray, y: np.ndarray,
                  estimates: bool, smooth: bool = False):
    """Innovations (..., n_y, N), NIS (..., N), per-sample log-likelihood (..., N), estimates or
    None.

    Segments run forward with the state carried over; with ``smooth`` the RTS
    pass then runs backward over them, the smoothed state carried back.
    """
    runs, x0 = [], None
    for ssf, i0, i1 in zip(filters, bounds[:-1], bounds[1:]):
        runs.append(run_steady_state(ssf, y[..., i0:i1], x0, estimates=estimates and not smooth,
                                     keep_states=estimates and smooth))
        x0 = runs[-1].x_next
    e = np.concatenate([r.innovations for r in runs], axis=-1)
    nis = np.concatenate([np.einsum("...ik,ij,...jk->...k", r.innovations, f.S_inv, r.innovations)
                          for f, r in zip(filters, runs)], axis=-1)  # e' S^-1 e
    log_det = np.repeat([f.log_det_2pi_S for f in filters], np.diff(bounds))
    ll = -0.5 * (log_det + nis)
    if not estimates:
        return e, nis, ll, None
    if not smooth:
        return e, nis, ll, np.concatenate([r.estimates for r in runs], axis=-1)
    parts, x_smooth_next = [], None
    for f, r in zip(reversed(filters), reversed(runs)):
        est, x_smooth_next = smooth_steady_state(f, r, x_smooth_next)
        parts.append(est)
    return e, nis, ll, np.concatenate(parts[::-1], axis=-1)


def _checked(y: np.ndarray, sensors: Sensors) -> np.ndarray:
    y = np.asarray(y, dtype=float)
    if y.ndim < 2 or y.shape[-2] != len(sensors.measurements):
        raise ParameterError("y", f"must have shape (..., {len(sensors.measurements)}, N) "
                                  f"for channels {', '.join(sensors.measurements)}; "
                                  f"got {y.shape}")
    if not np.all(np.isfinite(y)):
        raise ParameterError("y", "holds non-finite samples")
    return y


def run_kalman(y, fs_hz: float, speed_kmh, params: VehicleParameters, sensors: Sensors = Sensors(),
               road: RoadModel = RoadModel(), *, faults: Faults | None = None,
               anti_alias: AntiAlias | None = None, burn_in_s: float = BURN_IN_S,
               quantities: tuple[str, ...] = QUANTITIES, smooth: bool = True) -> KalmanResult:
    """Filter one window ``y`` (n_y, N) sampled at ``fs_hz`` (channels in
    ``sensors.measurements`` order, m/s^2 and kPa) at ``speed_kmh`` (scalar or (N,) km/h) with
    the model of ``params`` (+ ``faults``).

    ``anti_alias``: the low-pass the data went through (from :func:`decimate`), or None.
    ``smooth``: estimates and their covariance from the steady RTS smoother (the
    window is analysed after the fact: each estimate uses the samples after it
    too, which matters behind the decimator's lag: tyre deflection error 25 % ->
    7 % of its RMS at 200 Hz); else the causal filter's. Innovations, NIS and
    likelihood are the filter's either way.
    """
    y = _checked(y, sensors)
    if y.ndim != 2:
        raise ParameterError("y", f"one window of shape (n_y, N); got {y.shape} "
                                  "(use log_likelihood for batches)")
    model_params = params if faults is None else apply_faults(params, faults)
    n = y.shape[-1]
    bounds, speeds, filters = _segment_filters(model_params, sensors, road, fs_hz, speed_kmh, n,
                                               anti_alias, quantities)
    e, nis, ll, est = _run_segments(filters, bounds, y, estimates=True, smooth=smooth)
    cov = np.stack([(smoother_gains(f) if smooth else f).quantity_covariance for f in filters])
    std = np.repeat(np.sqrt(np.diagonal(cov, axis1=1, axis2=2)).T, np.diff(bounds), axis=1)
    burn_in = min(int(round(burn_in_s * fs_hz)), n - 1)
    return KalmanResult(fs_hz=float(fs_hz), quantities=tuple(quantities),
                        measurements=sensors.measurements, estimates=est, std=std,
                        covariance=cov, innovations=e,
                        innovation_covariance=np.stack([f.S for f in filters]), nis=nis,
                        log_likelihood=float(ll[burn_in:].sum()), burn_in=burn_in, segments=bounds,
                        segment_speed_kmh=speeds, smoothed=smooth, params=model_params)


def filter_window(y, fs_hz: float, speed_kmh, params: VehicleParameters,
                  sensors: Sensors = Sensors(), road: RoadModel = RoadModel(), *,
                  faults: Faults | None = None,
                  analysis_fs_hz: float = ANALYSIS_FS_HZ, burn_in_s: float = BURN_IN_S,
                  quantities: tuple[str, ...] = QUANTITIES, smooth: bool = True) -> KalmanResult:
    """:func:`run_kalman` on a raw window at the sensors' rate, decimated to
    ``analysis_fs_hz`` first."""
    d = decimate(_checked(y, sensors), fs_hz, analysis_fs_hz)
    speed = np.asarray(speed_kmh, dtype=float)
    speed = speed if speed.ndim == 0 else speed[::d.factor]
    return run_kalman(d.y, d.fs_hz, speed, params, sensors, road, faults=faults,
                      anti_alias=d.anti_alias, burn_in_s=burn_in_s, quantities=quantities,
                      smooth=smooth)


def log_likelihood(y, fs_hz: float, speed_kmh, params: VehicleParameters,
                   sensors: Sensors = Sensors(), road: RoadModel = RoadModel(), *,
                   faults: Faults | None = None,
                   anti_alias: AntiAlias | None = None, burn_in_s: float = BURN_IN_S) -> np.ndarray:
    """log L of each window of ``y`` (..., n_y, N) under the model: shape (...,) (module docstring).

    Innovations only (no estimates); many windows of one vehicle run at once
    (the batched recursion from 64 windows on).
    """
    y = _checked(y, sensors)
    model_params = params if faults is None else apply_faults(params, faults)
    bounds, _, filters = _segment_filters(model_params, sensors, road, fs_hz, speed_kmh,
                                          y.shape[-1], anti_alias, ())
    _, _, ll, _ = _run_segments(filters, bounds, y, estimates=False)
    return ll[..., int(round(burn_in_s * fs_hz)):].sum(axis=-1)


# --- ride metrics from the estimates -----------------------------------------------------------

@dataclass(frozen=True)
class EstimatedRideMetrics:
    """Ride metrics of one window from the filter's estimates, per corner, over ``window_s``.

    ``comfort``: ISO 2631-1 report (unweighted and W_k RMS) of the estimated
    vertical body acceleration above the corner; peaks of |suspension travel|
    and |tyre deflection| (m); ``dynamic_load_coefficient`` RMS(F_t) / F_static;
    ``near_lift_off_s``: time with estimated contact force F_static + F_t below
    ``lift_off_margin`` F_static; ``min_contact_force_n``.
    """

    window_s: tuple[float, float]
    comfort: Mapping[str, ComfortReport]
    suspension_travel_peak_m: Mapping[str, float]
    tyre_deflection_peak_m: Mapping[str, float]
    dynamic_load_coefficient: Mapping[str, float]
    near_lift_off_s: Mapping[str, float]
    min_contact_force_n: Mapping[str, float]
    lift_off_margin: float


def ride_metrics(result: KalmanResult,
                 lift_off_margin: float = LIFT_OFF_MARGIN) -> EstimatedRideMetrics:
    """Metrics of ``result`` (run with the default :data:`QUANTITIES`) over the samples after the
    burn-in.

    W_k weighting (model.comfort) runs over the whole window, so its start-up
    falls in the burn-in.
    """
    missing = [q for q in QUANTITIES if q not in result.quantities]
    if missing:
        raise ParameterError("quantities", f"ride metrics need {', '.join(missing)}")
    fs, k0, n = result.fs_hz, result.burn_in, result.estimates.shape[1]
    window = (k0 / fs, n / fs)
    static = result.params.static_corner_load_n
    comfort, travel, deflection, dlc, near, min_force = {}, {}, {}, {}, {}, {}
    for i, c in enumerate(CORNERS):
        comfort[c] = comfort_report(result[f"body_acceleration_{c}"], fs, window)
        travel[c] = float(np.max(np.abs(result[f"suspension_travel_{c}"][k0:])))
        deflection[c] = float(np.max(np.abs(result[f"tyre_deflection_{c}"][k0:])))
        force = result[f"tyre_force_{c}"][k0:]
        dlc[c] = float(np.sqrt(np.mean(force**2)) / static[i])
        near[c] = float(np.sum(static[i] + force < lift_off_margin * static[i]) / fs)
        min_force[c] = float(np.min(static[i] + force))
    return EstimatedRideMetrics(window_s=window, comfort=comfort, suspension_travel_peak_m=travel,
                                tyre_deflection_peak_m=deflection, dynamic_load_coefficient=dlc,
                                near_lift_off_s=near, min_contact_force_n=min_force,
                                lift_off_margin=lift_off_margin)
