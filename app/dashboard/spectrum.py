"""One window's spectra: what the identification measured against what its fit says.

The identification (:mod:`detectors.identification`) fits the model's cross-spectrum of
[strut-top acceleration, DTPS pressure] at a corner (or the one of either node alone),

    S(f; theta) = D_g H(f) S_rr(f) H(f)^H D_g + N,

to Welch's estimate ``S_hat(f)`` over the window's steady, moving 8 s segments. A stored window
keeps theta but neither ``S_hat`` nor the road terms (the speed quantiles of its segments), so
both are computed again from the stored samples: the window is cut as the worker cuts it
(:func:`detectors.windows.analysis_windows` on the same samples), ``S_hat`` is
:func:`~detectors.identification.measured_spectra` over its segments, and ``S(f; theta)`` the
identification's own evaluation at the stored theta, so the curve is the one the fit
minimised against, not a copy of its formula. The baseline curve is the same theta with the
corner's tyre, damper and spring log ratios at the baseline's: the healthy car on the window's
road, payload and sensors. (The fit may have left out a segment that its score statistic
flagged; the measured estimate here averages all the window's steady segments.)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from detectors.identification import CornerModel, measured_spectra, model_spectrum, ratio_index
from detectors.vocabulary import PARAMETER_NAMES
from detectors.windows import Window
from model.parameters import VehicleParameters

#: theta's entries the baseline curve replaces by the baseline's log ratios.
BASELINE_THETA = {name: ratio_index(name) for name in PARAMETER_NAMES}


@dataclass(frozen=True, eq=False)
class CornerSpectra:
    """PSDs (n_f,) of acceleration ((m/s^2)^2/Hz) and pressure (kPa^2/Hz): ``measured``,
    ``fitted`` and ``baseline`` (None without baseline levels), each (r, n_f) for the corner's
    r nodes."""

    f_hz: np.ndarray
    measured: np.ndarray
    fitted: np.ndarray
    baseline: np.ndarray | None
    segments: int


def _psd(S: np.ndarray) -> np.ndarray:
    """(n_f, r, r) cross-spectral matrices -> (r, n_f) their real diagonals."""
    return np.real(np.diagonal(S, axis1=-2, axis2=-1)).T


def corner_spectra(window: Window, params: VehicleParameters, position: str, theta,
                   baseline_log_ratios: Mapping[str, float] | None) -> CornerSpectra:
    """The window's measured PSDs at ``position`` against the model's at ``theta`` (the stored
    fit) and at the baseline's ratios (``baseline_log_ratios``: tyre_stiffness, damper,
    spring)."""
    sensors = window.sensors_at(position)
    spectra = measured_spectra(np.stack([window.channel(sensor, position) for sensor in sensors]),
                               window.rate_hz, window.analysis_speed_kmh, window.segment_starts)
    model = CornerModel(params=params, position=position, sensors=sensors)

    def model_psd(th: np.ndarray) -> np.ndarray:
        return _psd(model_spectrum(model, th, spectra))

    theta = np.asarray(theta, float)
    baseline = None
    if baseline_log_ratios is not None:
        healthy = theta.copy()
        for name, k in BASELINE_THETA.items():
            healthy[k] = baseline_log_ratios[name]
        baseline = model_psd(healthy)
    return CornerSpectra(spectra.f_hz, _psd(spectra.S_hat), model_psd(theta), baseline,
                         len(window.segment_starts))
