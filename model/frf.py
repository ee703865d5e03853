"""Frequency response of the 7-DOF model, vectorised over frequencies and vehicles.

With the modal decomposition ``A = V diag(lambda) V^-1`` the response of output
to road displacement at ``s = j w`` is (rates of the road enter as ``s z_r``)::

    G(s) = C V diag(1 / (s - lambda)) V^-1 (B_z + s B_v) + D_z + s D_v    (n_out, 4)

and a named input is a combination of the four road displacements,
``H(s) = G(s) W(s)``: a single wheel (``z_r1``..``z_r4``), an axle
(``front_axle``, ``rear_axle``), all four in phase (``all``), or a full-width
road crossed at speed v, whose rear axle follows after ``tau = (l1 + l2) / v``
(``road``: ``W = [1, 1, e^{-s tau}, e^{-s tau}]``).

A corner's transfer functions (:func:`corner_response`) are those of quantities at one corner,
``<quantity>_<corner>``, to the road under that wheel: what the detectors fit and read their
peaks from, and what the dashboard and the demo draw.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .parameters import CORNERS, VehicleParameters
from .system import OUTPUTS, StateSpace, output_name, state_space

#: Named inputs: fixed weights on [z_r1, z_r2, z_r3, z_r4]; ``road`` is built per speed.
INPUT_WEIGHTS: dict[str, tuple[float, float, float, float]] = {
    **{f"z_r{i + 1}": tuple(float(i == j) for j in range(4)) for i in range(4)},
    **{f"road_{c}": tuple(float(i == j) for j in range(4)) for i, c in enumerate(CORNERS)},
    "front_axle": (1.0, 1.0, 0.0, 0.0),
    "rear_axle": (0.0, 0.0, 1.0, 1.0),
    "all": (1.0, 1.0, 1.0, 1.0),
}
INPUTS = tuple(INPUT_WEIGHTS) + ("road",)
#: The four road displacements, one under each wheel (:data:`CORNERS` order).
ROAD_INPUTS = ("z_r1", "z_r2", "z_r3", "z_r4")


@dataclass(frozen=True)
class FrequencyResponse:
    """H[set, freq, output, input] complex, output units per metre of road input."""

    f_hz: np.ndarray  #: (n_freq,)
    H: np.ndarray  #: (n_sets, n_freq, n_out, n_in) complex
    outputs: tuple[str, ...]
    inputs: tuple[str, ...]

    def __call__(self, output: str, input: str, set_index: int = 0) -> np.ndarray:
        """The complex response (n_freq,) of one output to one input."""
        return self.H[set_index, :, self.outputs.index(output_name(output)),
                      self.inputs.index(input)]


def input_weights(inputs: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
    """W0, W1 (4, n_in): input j drives the road as ``W0[:, j] + e^{-s tau} W1[:, j]``."""
    W0 = np.zeros((4, len(inputs)))
    W1 = np.zeros((4, len(inputs)))
    for j, name in enumerate(inputs):
        if name == "road":
            W0[:, j], W1[:, j] = INPUT_WEIGHTS["front_axle"], INPUT_WEIGHTS["rear_axle"]
        elif name in INPUT_WEIGHTS:
            W0[:, j] = INPUT_WEIGHTS[name]
        else:
            raise ValueError(f"unknown input {name!r}; known: {', '.join(INPUTS)}")
    return W0, W1


def frequency_response(systems: StateSpace | Sequence[StateSpace], f_hz,
                       outputs: Sequence[str] | None = None,
                       inputs: Sequence[str] = ROAD_INPUTS,
                       speed_kmh: float | None = None) -> FrequencyResponse:
    """Frequency response of one system or of several (same outputs) at once.

    ``f_hz`` (n_freq,); ``outputs`` names (aliases allowed; default all);
    ``speed_kmh`` sets the rear delay of the ``road`` input. Returns
    :class:`FrequencyResponse` with ``H`` (n_sets, n_freq, n_out, n_in).
    """
    systems = [systems] if isinstance(systems, StateSpace) else list(systems)
    f_hz = np.atleast_1d(np.asarray(f_hz, dtype=float))
    names = tuple(output_name(o) for o in (outputs or OUTPUTS))
    rows = [systems[0].outputs.index(n) for n in names]
    s = 2j * np.pi * f_hz
    # H(s) = sum_t factor_t(s) G_t(s): G_t the response to the road shapes of term t
    W0, W1 = input_weights(inputs)
    terms = [(W0, np.ones_like(s))]
    if W1.any():
        if not speed_kmh or speed_kmh <= 0:
            raise ValueError("input 'road' needs a positive speed_kmh (rear delay (l1 + l2) / v)")
        terms.append((W1, np.exp(-s * systems[0].params.wheelbase_m / (speed_kmh / 3.6))))
    shapes = [np.vstack([W, np.zeros_like(W)]) for W, _ in terms]
    if any(sys_.has_rate_inputs for sys_ in systems):  # rate inputs dz_r = s z_r
        shapes += [np.vstack([np.zeros_like(W), W]) for W, _ in terms]
        terms += [(W, f * s) for W, f in terms]
    Wt = np.stack(shapes, axis=1)  # (8, n_terms, n_in)
    factors = np.stack([f for _, f in terms], axis=-1)  # (n_freq, n_terms)
    H = np.stack([_response(sys_, rows, s, Wt, factors) for sys_ in systems])
    return FrequencyResponse(f_hz=f_hz, H=H, outputs=names, inputs=tuple(inputs))


def _response(system: StateSpace, rows: list[int], s: np.ndarray, Wt: np.ndarray,
              factors: np.ndarray) -> np.ndarray:
    """sum_t factor_t(s) [C V diag(1/(s - lambda)) V^-1 B + D] Wt[:, t] -> (n_freq, n_out, n_in)."""
    n_in = system.B.shape[1]
    lam, V = np.linalg.eig(system.A)
    BW = np.einsum("ki,itj->ktj", system.B, Wt[:n_in])  # (14, n_terms, n_in)
    DW = np.einsum("oi,itj->otj", system.D[rows], Wt[:n_in])  # (n_out, n_terms, n_in)
    # residues P[k, o, t, j] = (C V)[o, k] (V^-1 B W)[k, t, j]; one matmul over frequencies
    P = np.einsum("ok,ktj->kotj", system.C[rows] @ V, np.linalg.solve(V, BW.reshape(14, -1))
                  .reshape(BW.shape))
    R = 1.0 / (s[:, None] - lam[None, :])  # (n_freq, 14)
    G = (R @ P.reshape(14, -1)).reshape((s.size,) + DW.shape) + DW
    return np.einsum("fotj,ft->foj", G, factors)


def corner_response(params: VehicleParameters | Sequence[VehicleParameters], position: str,
                    f_hz, quantities: Sequence[str],
                    inputs: Sequence[str] | None = None) -> FrequencyResponse:
    """The transfer functions of ``quantities`` at corner ``position`` (outputs
    ``<quantity>_<position>``, e.g. ``tyre_deflection_front_left``) for one parameter set or
    several (one batched :func:`frequency_response`), to the road displacement under that wheel
    (``z_r1``..``z_r4``) or to ``inputs``. ``H`` (n_sets, n_freq, n_quantities, n_in)."""
    sets = [params] if isinstance(params, VehicleParameters) else params
    own_wheel = (f"z_r{CORNERS.index(position) + 1}",)
    return frequency_response([state_space(p) for p in sets], f_hz,
                              outputs=[f"{q}_{position}" for q in quantities],
                              inputs=own_wheel if inputs is None else inputs)
