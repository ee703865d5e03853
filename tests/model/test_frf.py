"""A corner's transfer functions (model.frf.corner_response) against an independent reference:
the state space solved frequency by frequency, ``H(s) = C (sI - A)^-1 (B_z + s B_v) + D_z +
s D_v`` (numpy's dense solve, not the modal form), for sets scaled at one corner and with tyre
damping (road rates as inputs)."""

from __future__ import annotations

import numpy as np
import pytest

from model.frf import MODAL_FROM_FREQUENCIES, ROAD_INPUTS, corner_response
from model.parameters import CORNERS, ZAFIRA_2001, ParameterError, scale_parameters
from model.system import state_space

F_HZ = np.geomspace(0.3, 25.0, 60)
SETS = (ZAFIRA_2001,
        scale_parameters(ZAFIRA_2001, {"k_t": {"rear_left": 0.7}, "c": {"rear_left": 0.8}}),
        ZAFIRA_2001.replace(c_t=(150.0,) * 4))


def solved(params, position: str, quantities, inputs) -> np.ndarray:
    """(n_freq, n_quantities, n_in) by a dense solve at each frequency."""
    system = state_space(params)
    rows = [system.outputs.index(f"{q}_{position}") for q in quantities]
    wheels = [ROAD_INPUTS.index(name) for name in inputs]
    rate = [w + 4 for w in wheels] if system.has_rate_inputs else None
    out = []
    for f in F_HZ:
        s = 2j * np.pi * f
        B, D = system.B[:, wheels], system.D[rows][:, wheels]
        if rate:
            B, D = B + s * system.B[:, rate], D + s * system.D[rows][:, rate]
        out.append(system.C[rows] @ np.linalg.solve(s * np.eye(len(system.A)) - system.A, B) + D)
    return np.array(out)


@pytest.mark.parametrize("position", CORNERS)
def test_a_corners_response_is_the_state_space_solved(position):
    quantities = ("body_acceleration", "tyre_deflection", "body_displacement")
    fr = corner_response(SETS, position, F_HZ, quantities, ROAD_INPUTS)
    assert fr.outputs == tuple(f"{q}_{position}" for q in quantities)
    own = corner_response(SETS[1], position, F_HZ, quantities)
    assert own.inputs == (ROAD_INPUTS[CORNERS.index(position)],)
    for k, params in enumerate(SETS):
        want = solved(params, position, quantities, ROAD_INPUTS)
        scale = np.abs(want).max(axis=(0, 2))  # each output's peak
        np.testing.assert_allclose(fr.H[k] / scale[:, None], want / scale[:, None], atol=1e-10)
    np.testing.assert_allclose(own.H[0], fr.H[1][:, :, [CORNERS.index(position)]], rtol=1e-12)


@pytest.mark.parametrize("position", CORNERS)
def test_ratios_condensation_and_the_modal_form_give_one_response(position):
    """Sets given as ratios equal the sets scale_parameters makes (the same arithmetic, to the
    last bits); the condensed solve (few frequencies) equals the modal form (used from
    MODAL_FROM_FREQUENCIES on) at the frequencies they share, to the modal form's round-off
    (1e-10 of each response's peak, as above)."""
    quantities = ("body_acceleration", "tyre_deflection", "suspension_travel")
    ratios = {"k_t": [1.0, 0.7], "c": [1.0, 0.8], "k": [1.0, 1.1], "m_s": [1.0, 1.05]}
    sets = [scale_parameters(ZAFIRA_2001, {name: {position: f[k]} if name != "m_s" else f[k]
                                           for name, f in ratios.items()}) for k in range(2)]
    many = np.geomspace(0.3, 25.0, MODAL_FROM_FREQUENCIES)
    few = many[::10]
    by_ratios = corner_response(ZAFIRA_2001, position, few, quantities, ROAD_INPUTS,
                                ratios=ratios).H
    by_sets = corner_response(sets, position, few, quantities, ROAD_INPUTS).H
    np.testing.assert_allclose(by_ratios, by_sets, rtol=1e-14)
    modal = corner_response(ZAFIRA_2001, position, many, quantities, ROAD_INPUTS,
                            ratios=ratios).H[:, ::10]
    scale = np.abs(modal).max(axis=1, keepdims=True)
    np.testing.assert_allclose(by_ratios / scale, modal / scale, atol=1e-10)


@pytest.mark.parametrize("ratios, field", [
    ({"l1": [1.0, 1.1]}, "ratios"),  # not a parameter the corner's response depends on
    ({"k_t": [1.0, -0.5]}, "ratios"),  # a negative stiffness
    ({"k_t": [1.0, 0.9], "c": [1.0]}, "ratios"),  # sets of different counts
])
@pytest.mark.parametrize("n_freq", [20, MODAL_FROM_FREQUENCIES])
def test_bad_ratios_are_refused_alike_either_side_of_the_modal_switch(ratios, field, n_freq):
    with pytest.raises(ParameterError) as refused:
        corner_response(ZAFIRA_2001, "front_left", np.linspace(1, 20, n_freq),
                        ("tyre_deflection",), ratios=ratios)
    assert refused.value.field == field
