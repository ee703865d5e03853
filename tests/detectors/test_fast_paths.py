"""The identification's fast formulas against the model's own (the second method each time):
the corner's responses condensed onto the body against model.frf's modal form of the full
state space."""

from __future__ import annotations

import numpy as np
import pytest

from detectors.identification import CornerModel, _responses, corner_parameters
from model.frf import frequency_response
from model.parameters import CORNERS, PROFILES, ZAFIRA_2001
from model.system import state_space


@pytest.mark.parametrize("params", [ZAFIRA_2001,
                                    PROFILES["generic-suv"].replace(c_t=(120.0, 80.0, 60.0, 40.0))],
                         ids=["study", "suv-with-tyre-damping"])
@pytest.mark.parametrize("position", CORNERS)
def test_condensed_responses_are_the_state_space_frf(params, position):
    """Body acceleration and tyre deflection per metre of each road input, for parameter sets
    about the profile (tyre damping brings in the road-rate inputs), against
    frequency_response(state_space(corner_parameters(...))) to round-off."""
    model = CornerModel(params=params, position=position)
    theta_sets = np.random.default_rng(CORNERS.index(position)).uniform(-0.4, 0.4, (5, 4))
    f_hz = np.linspace(0.25, 25.0, 120)
    fast = _responses(model, theta_sets, f_hz)
    reference = np.stack([frequency_response(state_space(corner_parameters(params, position, t)),
                                             f_hz, outputs=model.outputs).H[0]
                          for t in theta_sets])
    peak = np.abs(reference).max(axis=1, keepdims=True)  # each response's own scale
    assert fast.shape == reference.shape == (5, f_hz.size, 2, 4)
    assert np.max(np.abs(fast - reference) / peak) < 1e-11
