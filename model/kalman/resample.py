"""Decimation of sensor streams to the analysis rate, in a form the filter can model exactly.

A sharp zero-phase decimator (scipy.signal.decimate, resample_poly) removes
everything above the new Nyquist frequency, but the exact discrete model of a
road driven vehicle keeps the power folded down from above it: for the
``f^-2`` road seen by the tyre-pressure sensor the folded power at Nyquist is
``pi^2 / 4 = 2.5`` times the in-band power, and the innovations (whose variance
sits mostly at high frequency) came out 6-16 % below their predicted
covariance at 20-130 km/h after resample_poly from 1 kHz to 200 Hz; modelling
the low-pass as an analogue filter still left the NIS 1 % low (the bilinear
transform's warping near the source Nyquist). So the decimation here is a causal digital
Butterworth low-pass (:class:`~model.kalman.discrete.AntiAlias`, order 2 at
0.4 times the new rate: 80 Hz for 200 Hz) followed by keeping every q-th
sample, and the filter's model carries the same digital low-pass as states on
each channel at the source rate before it is itself decimated
(:func:`model.kalman.discrete.decimated`): what aliasing is left is in the
model too, exactly.

The default analysis rate for the detectors is 200 Hz (:data:`ANALYSIS_FS_HZ`):
5 to 20 times the 1 Hz and 8-9 Hz modes' band, W_k to 80 Hz. The factor q is an
integer, the largest with ``fs / q >= target`` (1 kHz -> 200 Hz, 500 Hz -> 250 Hz,
10 kHz -> 200 Hz; at or below the target the stream is left as it is).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import signal

from model.parameters import ParameterError

from .discrete import AntiAlias

#: Default analysis rate of the detectors, Hz.
ANALYSIS_FS_HZ = 200.0
#: Anti-alias cut-off as a share of the decimated rate.
CUTOFF_SHARE = 0.4


@dataclass(frozen=True)
class Decimated:
    """A stream at the analysis rate: ``y`` (..., N'), its rate, and the low-pass it went
    through."""

    y: np.ndarray
    fs_hz: float
    factor: int
    anti_alias: AntiAlias | None  #: None when the stream was kept at its own rate


def decimation_factor(fs_hz: float, target_fs_hz: float = ANALYSIS_FS_HZ) -> int:
    """q = floor(fs / target) (at least 1), so that fs / q >= target."""
    if not (np.isfinite(fs_hz) and fs_hz > 0):
        raise ParameterError("fs_hz", f"must be a finite positive number, got {fs_hz!r}")
    if not (np.isfinite(target_fs_hz) and target_fs_hz > 0):
        raise ParameterError("target_fs_hz",
                             f"must be a finite positive number, got {target_fs_hz!r}")
    return max(1, int(np.floor(fs_hz / target_fs_hz * (1 + 1e-9))))


def decimate(y, fs_hz: float, target_fs_hz: float = ANALYSIS_FS_HZ) -> Decimated:
    """Low-pass ``y`` (..., N) sampled at ``fs_hz`` and keep every q-th sample (time on the last
    axis).

    y_lp = lfilter(b, a, y) from rest (Butterworth, order 2, at 0.4 fs / q), and the
    k-th kept sample is y_lp[k q - 1] (0 for k = 0): the output of the strictly
    causal z^-1 H(z) at source sample k q, so the decimated stream stays on the
    grid t_k = k q / fs. The filter's start-up lies inside the Kalman burn-in.
    """
    y = np.asarray(y, dtype=float)
    q = decimation_factor(fs_hz, target_fs_hz)
    if q == 1:
        return Decimated(y=y, fs_hz=float(fs_hz), factor=1, anti_alias=None)
    anti_alias = AntiAlias(source_fs_hz=float(fs_hz), factor=q, cutoff_hz=CUTOFF_SHARE * fs_hz / q)
    y_lp = signal.lfilter(*anti_alias.ba(), y, axis=-1)
    kept = np.zeros(y.shape[:-1] + ((y.shape[-1] + q - 1) // q,))
    kept[..., 1:] = y_lp[..., q - 1:-1:q][..., :kept.shape[-1] - 1]
    return Decimated(y=kept, fs_hz=anti_alias.fs_hz, factor=q, anti_alias=anti_alias)
