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

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .parameters import CORNERS, ParameterError, VehicleParameters, scale_parameters
from .system import OUTPUTS, StateSpace, corner_geometry, output_name, state_space


def _one_corner(i: int) -> tuple[float, float, float, float]:
    """Weight 1 on corner i's road input, 0 on the others'."""
    return float(i == 0), float(i == 1), float(i == 2), float(i == 3)


#: Named inputs: fixed weights on [z_r1, z_r2, z_r3, z_r4]; ``road`` is built per speed.
INPUT_WEIGHTS: dict[str, tuple[float, float, float, float]] = {
    **{f"z_r{i + 1}": _one_corner(i) for i in range(4)},
    **{f"road_{c}": _one_corner(i) for i, c in enumerate(CORNERS)},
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


#: The corner quantities :func:`corner_response` gives, from the body's displacement above the
#: corner z_s,i, its wheel's z_u,i and the road under it z_r,i (each per metre of a road input)
#: at s = j 2 pi f: (s, z_s, z_u, z_r) -> response.
_CORNER_FORMS = {
    "body_displacement": lambda s, z_s, z_u, z_r: z_s,
    "body_velocity": lambda s, z_s, z_u, z_r: s * z_s,
    "body_acceleration": lambda s, z_s, z_u, z_r: s**2 * z_s,
    "wheel_displacement": lambda s, z_s, z_u, z_r: z_u,
    "wheel_velocity": lambda s, z_s, z_u, z_r: s * z_u,
    "wheel_acceleration": lambda s, z_s, z_u, z_r: s**2 * z_u,
    "tyre_deflection": lambda s, z_s, z_u, z_r: z_u - z_r,
    "suspension_travel": lambda s, z_s, z_u, z_r: z_s - z_u,
}
CORNER_RESPONSE_QUANTITIES = tuple(_CORNER_FORMS)


def corner_response(params: VehicleParameters | Sequence[VehicleParameters], position: str,
                    f_hz, quantities: Sequence[str], inputs: Sequence[str] | None = None,
                    ratios: Mapping[str, Sequence[float] | np.ndarray] | None = None
                    ) -> FrequencyResponse:
    """The transfer functions of ``quantities`` (:data:`CORNER_RESPONSE_QUANTITIES`) at corner
    ``position`` (outputs ``<quantity>_<position>``, e.g. ``tyre_deflection_front_left``) to the
    road displacement under that wheel or to ``inputs`` (of ``z_r1``..``z_r4``), for several
    parameter sets at once: ``params`` as given (one or several), or, with ``ratios``
    ``{symbol: (n_sets,) factors}``, one ``params`` with the corner's value of each per-corner
    symbol (``k_t``, ``c``, ``k``, ...) or the vehicle's scalar one (``m_s``) multiplied by
    each set's factor: the sets :func:`model.parameters.scale_parameters` makes, without
    building each. ``H`` (n_sets, n_freq, n_quantities, n_in).

    The one place a corner's transfer functions are computed (the detectors' fit and peaks,
    the dashboard, the demo), from the equations of motion condensed onto the body. The wheels
    are coupled only through it (model.system: ``K_uu``, ``C_uu`` and M diagonal), so each
    wheel's equation ``z_u,j q_u,j = z_t,j z_r,j + z_s,j (T q_b)_j`` solves for its wheel and
    the 7-DOF equations become, for q_b = [z_s, theta, phi]::

        [s^2 M_b + T' diag(z_s (s^2 m_u + z_t) / z_u) T] q_b = T' diag(z_s z_t / z_u) z_r

    with per corner the suspension's impedance z_s = k + s c, the tyre's z_t = k_t + s c_t and
    the wheel's z_u = s^2 m_u + z_s + z_t: one 3x3 solve per set and frequency, batched, where
    the state space takes an eigen-decomposition per set. On :data:`MODAL_FROM_FREQUENCIES`
    frequencies or more the modal form of the state space (:func:`frequency_response`) costs
    less (the decomposition shared by every frequency) and is used instead; the two agree to
    their round-off (tests/model/test_frf.py).
    """
    unknown = [q for q in quantities if q not in _CORNER_FORMS]
    if unknown:
        raise ParameterError("quantities", f"{unknown}: known {', '.join(_CORNER_FORMS)}")
    i = CORNERS.index(position)
    inputs = (ROAD_INPUTS[i],) if inputs is None else tuple(inputs)
    if not set(inputs) <= set(ROAD_INPUTS):
        raise ParameterError("inputs", f"{inputs}: a corner's response is to {ROAD_INPUTS}")
    columns = [ROAD_INPUTS.index(name) for name in inputs]
    f_hz = np.atleast_1d(np.asarray(f_hz, float))
    sets = [params] if isinstance(params, VehicleParameters) else list(params)
    factors = None if ratios is None else _checked_ratios(sets, ratios)
    if f_hz.size >= MODAL_FROM_FREQUENCIES:
        if factors is not None:
            n_sets = len(next(iter(factors.values())))
            sets = [scale_parameters(sets[0], {name: {position: float(f[k])}
                                               if name in _PER_CORNER else float(f[k])
                                               for name, f in factors.items()})
                    for k in range(n_sets)]
        return frequency_response([state_space(p) for p in sets], f_hz,
                                  outputs=[f"{q}_{position}" for q in quantities],
                                  inputs=inputs)
    if factors is None:
        values = {name: np.stack([np.asarray(getattr(p, name), float) for p in sets])
                  for name in (*_PER_CORNER, *_BODY)}
        T = np.stack([corner_geometry(p) for p in sets])  # (n_sets, 4, 3)
    else:
        base = sets[0]
        n_sets = len(next(iter(factors.values())))
        values = {name: np.tile(np.asarray(getattr(base, name), float),
                                (n_sets,) + (1,) * np.ndim(getattr(base, name)))
                  for name in (*_PER_CORNER, *_BODY)}
        for name, factor in factors.items():
            if name in _PER_CORNER:
                values[name][:, i] *= factor
            else:
                values[name] = values[name] * factor
        T = np.broadcast_to(corner_geometry(base), (n_sets, 4, 3))
    s = 2j * np.pi * np.asarray(f_hz, float)
    s_f = s[None, :, None]
    z_s = values["k"][:, None] + s_f * values["c"][:, None]  # (n_sets, n_f, 4)
    z_t = values["k_t"][:, None] + s_f * values["c_t"][:, None]
    wheel_and_tyre = s_f**2 * values["m_u"][:, None] + z_t
    z_u = wheel_and_tyre + z_s
    M_b = np.zeros((len(values["m_s"]), 1, 3, 3))
    for k, name in enumerate(_BODY):
        M_b[:, 0, k, k] = values[name]
    T_outer = (T[:, :, :, None] * T[:, :, None, :]).reshape(-1, 4, 9)  # row j: T_j' T_j
    A_b = (s[None, :, None, None] ** 2 * M_b
           + ((z_s * wheel_and_tyre / z_u) @ T_outer).reshape(z_u.shape[:2] + (3, 3)))
    # the inputs asked for only: road j forces the body through corner j's column of T'
    forcing = (np.swapaxes(T, 1, 2)[:, None, :, columns]
               * (z_s * z_t / z_u)[:, :, None, columns])  # (n_sets, n_f, 3, n_in)
    q_b = np.linalg.solve(A_b, forcing)
    body = (T[:, None, None, i, :] @ q_b)[:, :, 0, :]  # T_i q_b: (n_sets, n_f, n_in)
    road = np.eye(4)[i, columns]
    wheel = (z_t[..., i, None] * road + z_s[..., i, None] * body) / z_u[..., i, None]
    s_q = s[None, :, None]
    H = np.stack([_CORNER_FORMS[q](s_q, body, wheel, road) for q in quantities], axis=-2)
    return FrequencyResponse(f_hz=np.asarray(f_hz, float), H=H,
                             outputs=tuple(f"{q}_{position}" for q in quantities),
                             inputs=inputs)


def _checked_ratios(sets: list[VehicleParameters],
                    ratios: Mapping[str, Sequence[float] | np.ndarray]) -> dict[str, np.ndarray]:
    """``ratios`` as arrays of one length, of finite positive factors of the parameters the
    response depends on, for one parameter set."""
    if len(sets) != 1:
        raise ParameterError("ratios", "scale one parameter set, not a list of them")
    factors = {name: np.atleast_1d(np.asarray(f, float)) for name, f in ratios.items()}
    unknown = set(factors) - {*_PER_CORNER, *_BODY}
    if unknown:
        raise ParameterError("ratios", f"{sorted(unknown)}: a corner's response depends on "
                                       f"{', '.join((*_PER_CORNER, *_BODY))}")
    if not factors or len({f.size for f in factors.values()}) != 1:
        raise ParameterError("ratios", "give each parameter one factor per set, as many sets")
    if not all(np.all(np.isfinite(f) & (f > 0)) for f in factors.values()):
        raise ParameterError("ratios", "factors must be finite and positive")
    return factors


#: From this many frequencies on, :func:`corner_response` takes the modal form: measured, one
#: set costs ~1.1 us a frequency condensed, ~0.5 us modal after a ~120 us decomposition.
MODAL_FROM_FREQUENCIES = 200
#: The per-corner parameters and the body's inertias (diagonal of M_b) the response depends on.
_PER_CORNER = ("k", "c", "k_t", "c_t", "m_u")
_BODY = ("m_s", "I_p", "I_r")
