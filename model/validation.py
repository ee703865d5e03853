"""Comparison of a measured record with the model's prediction (the study's validation).

The measured record is resampled onto the prediction's clock and shifted by
the lag that maximises the cross-correlation (the recording's time origin is
arbitrary). Then over the overlap::

    rms_error = sqrt(mean((a_meas - a_pred)^2)),   r = corr(a_meas, a_pred),
    peak_error = max|a_meas| - max|a_pred|
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.signal


@dataclass(frozen=True)
class Comparison:
    """Measured against predicted after alignment; times on the prediction's clock."""

    t_s: np.ndarray
    measured: np.ndarray
    predicted: np.ndarray
    lag_s: float  #: shift added to the recording's clock to align it
    rms_error: float
    correlation: float
    peak_error: float  #: max|measured| - max|predicted|
    peak_measured: float
    peak_predicted: float


def compare(t_meas_s: np.ndarray, measured: np.ndarray, t_pred_s: np.ndarray,
            predicted: np.ndarray) -> Comparison:
    """Align ``measured`` (any clock, any uniform rate) to ``predicted`` and compare."""
    t_meas_s, measured = np.asarray(t_meas_s, float), np.asarray(measured, float)
    if t_meas_s.size < 8 or t_meas_s.shape != measured.shape:
        raise ValueError("the record needs at least 8 samples of time and acceleration")
    if np.any(np.diff(t_meas_s) <= 0):
        raise ValueError("the record's times must increase")
    dt = t_pred_s[1] - t_pred_s[0]
    # resample the recording at the prediction's rate on its own clock
    t_rec = np.arange(t_meas_s[0], t_meas_s[-1], dt)
    rec = np.interp(t_rec, t_meas_s, measured)
    xc = scipy.signal.correlate(predicted - predicted.mean(), rec - rec.mean(), mode="full")
    lags = scipy.signal.correlation_lags(predicted.size, rec.size, mode="full")
    lag_s = t_pred_s[0] + lags[np.argmax(xc)] * dt - t_rec[0]
    # overlap on the prediction's clock
    t = t_pred_s[(t_pred_s >= t_rec[0] + lag_s) & (t_pred_s <= t_rec[-1] + lag_s)]
    if t.size < 8:
        raise ValueError("the record and the prediction do not overlap after alignment")
    m = np.interp(t - lag_s, t_rec, rec)
    p = np.interp(t, t_pred_s, predicted)
    return Comparison(t_s=t, measured=m, predicted=p, lag_s=float(lag_s),
                      rms_error=float(np.sqrt(np.mean((m - p) ** 2))),
                      correlation=float(np.corrcoef(m, p)[0, 1]),
                      peak_error=float(np.max(np.abs(m)) - np.max(np.abs(p))),
                      peak_measured=float(np.max(np.abs(m))),
                      peak_predicted=float(np.max(np.abs(p))))
