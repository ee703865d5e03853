"""The transfer functions behind a fault's evidence: the corner's own-wheel FRFs, baseline
against current parameter ratios (the same outputs the identification reads its peaks from).

For the fault's corner ``i`` and parameter ratios ``r`` (tyre stiffness, damper, spring, to the
profile's nominal values) the model is the profile with ``k_t_i``, ``c_i``, ``k_i`` scaled by
``r``; the curves are ``|H(f)|`` of body displacement and tyre deflection at that corner per
metre of road displacement under that wheel (m/m), from :func:`model.frf.frequency_response`.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from model.frf import frequency_response
from model.parameters import CORNERS, Faults, VehicleParameters, apply_faults
from model.system import state_space

#: Frequencies of the plotted curves, Hz: log-spaced over body (~1 Hz) and wheel hop (~8-9 Hz).
F_HZ = np.geomspace(0.3, 25.0, 240)
#: Outputs of the curves (quantity at the corner) and their units per metre of road.
CURVE_OUTPUTS = {"body_displacement": "m/m", "tyre_deflection": "m/m"}


def corner_parameters(params: VehicleParameters, position: str,
                      ratios: Mapping[str, float]) -> VehicleParameters:
    """``params`` with the corner's k_t, c, k multiplied by the ratios (``tyre_stiffness``,
    ``damper``, ``spring``; a missing one is 1)."""
    return apply_faults(params, Faults(
        tyre_stiffness_scale={position: ratios.get("tyre_stiffness", 1.0)},
        damper_scale={position: ratios.get("damper", 1.0)},
        spring_scale={position: ratios.get("spring", 1.0)}))


def corner_curves(params: VehicleParameters, position: str, baseline: Mapping[str, float],
                  current: Mapping[str, float], f_hz: np.ndarray = F_HZ) -> dict[str, np.ndarray]:
    """|H| (2, n_freq) per output of :data:`CURVE_OUTPUTS`: row 0 baseline, row 1 current."""
    systems = [state_space(corner_parameters(params, position, r)) for r in (baseline, current)]
    fr = frequency_response(systems, f_hz, outputs=[f"{q}_{position}" for q in CURVE_OUTPUTS],
                            inputs=(f"z_r{CORNERS.index(position) + 1}",))
    mag = np.abs(fr.H[:, :, :, 0])  # (2, n_freq, n_out)
    return {q: mag[:, :, k] for k, q in enumerate(CURVE_OUTPUTS)}
