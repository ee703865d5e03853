"""The transfer functions behind a fault's evidence: the corner's own-wheel FRFs, baseline
against current parameter ratios (the same outputs the identification reads its peaks from).

For the fault's corner ``i`` and parameter ratios ``r`` (tyre stiffness, damper, spring, to the
profile's nominal values) the model is the profile with ``k_t_i``, ``c_i``, ``k_i`` scaled by
``r`` (:func:`model.parameters.scale_parameters`); the curves are ``|H(f)|`` of body
displacement and tyre deflection at that corner per metre of road displacement under that wheel
(m/m), from :func:`model.frf.corner_response`.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from detectors.vocabulary import FAULT_PARAMETERS
from model.frf import corner_response
from model.parameters import VehicleParameters, scale_parameters

#: Frequencies of the plotted curves, Hz: log-spaced over body (~1 Hz) and wheel hop (~8-9 Hz).
F_HZ = np.geomspace(0.3, 25.0, 240)
#: Outputs of the curves (quantity at the corner) and their units per metre of road.
CURVE_OUTPUTS = {"body_displacement": "m/m", "tyre_deflection": "m/m"}


def corner_parameters(params: VehicleParameters, position: str,
                      ratios: Mapping[str, float]) -> VehicleParameters:
    """``params`` with the corner's k_t, c, k multiplied by the ratios, keyed by the fault
    parameters' names (a missing one is 1)."""
    return scale_parameters(params, {p.symbol: {position: ratios.get(p.name, 1.0)}
                                     for p in FAULT_PARAMETERS})


def corner_curves(params: VehicleParameters, position: str, baseline: Mapping[str, float],
                  current: Mapping[str, float], f_hz: np.ndarray = F_HZ) -> dict[str, np.ndarray]:
    """|H| (2, n_freq) per output of :data:`CURVE_OUTPUTS`: row 0 baseline, row 1 current."""
    fr = corner_response([corner_parameters(params, position, r) for r in (baseline, current)],
                         position, f_hz, tuple(CURVE_OUTPUTS))
    mag = np.abs(fr.H[:, :, :, 0])  # (2, n_freq, n_out)
    return {q: mag[:, :, k] for k, q in enumerate(CURVE_OUTPUTS)}
