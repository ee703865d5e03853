"""Equations of motion of the 7-DOF full-vehicle ride model and its state space.

Coordinates ``q = [z_s, theta, phi, z_u1, z_u2, z_u3, z_u4]`` (spec section 1),
small motions about static equilibrium, positive up. The body above corner i
moves as ``z_si = z_s + x_i theta + y_i phi`` with ``x = [l1, l1, -l2, -l2]``
and ``y = [w_f/2, -w_f/2, w_r/2, -w_r/2]``, i.e. ``z_s,corner = T q_body``.

Suspension deflection ``d = z_u - T q_body = S q`` with ``S = [-T, I4]`` and tyre
compression ``z_r - z_u`` give the energy forms, hence (spec section 2)::

    M q'' + C q' + K q = K_r z_r + C_r z_r'
    M = diag(m_s, I_p, I_r, m_u1..m_u4)
    K = S' diag(k) S + E' diag(k_t) E,      K_r = E' diag(k_t)
    C = S' diag(c) S + E' diag(c_t) E,      C_r = E' diag(c_t)

with ``E = [0, I4]`` selecting the wheels. In state space ``x = [q, q']``::

    x' = A x + B u,   y = C x + D u,   A = [[0, I], [-M^-1 K, -M^-1 C]]

The inputs ``u`` are the four road displacements ``z_r1..z_r4`` and, where any
tyre damping is non-zero, their rates ``dz_r1..dz_r4``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .parameters import CORNERS, VehicleParameters

N_DOF = 7
N_STATES = 14
COORDINATES = ("z_s", "theta", "phi", "z_u1", "z_u2", "z_u3", "z_u4")
STATES = COORDINATES + tuple(f"d{c}" for c in COORDINATES)

#: Per-corner output quantities and their units; output names are ``<quantity>_<corner>``.
CORNER_QUANTITIES: dict[str, str] = {
    "body_displacement": "m",  # z_si
    "body_velocity": "m/s",  # dz_si
    "body_acceleration": "m/s^2",  # ddz_si (what a strut-top accelerometer feels)
    "wheel_displacement": "m",  # z_ui
    "wheel_velocity": "m/s",  # dz_ui
    "wheel_acceleration": "m/s^2",  # ddz_ui
    "tyre_deflection": "m",  # z_ui - z_ri (road holding)
    "suspension_travel": "m",  # z_si - z_ui (rattle space)
    "tyre_force": "N",  # F_ti = k_ti (z_ri - z_ui) + c_ti (dz_ri - dz_ui), dynamic, + compression
    "dtps_pressure": "kPa",  # dp = g_p (z_ri - z_ui)
}
#: Outputs at the centre of gravity and their units.
CG_OUTPUTS: dict[str, str] = {
    "heave": "m",
    "pitch": "rad",
    "roll": "rad",
    "heave_velocity": "m/s",
    "pitch_velocity": "rad/s",
    "roll_velocity": "rad/s",
    "heave_acceleration": "m/s^2",
    "pitch_acceleration": "rad/s^2",
    "roll_acceleration": "rad/s^2",
}
OUTPUTS: tuple[str, ...] = tuple(
    f"{q}_{c}" for q in CORNER_QUANTITIES for c in CORNERS) + tuple(CG_OUTPUTS)
OUTPUT_UNITS: dict[str, str] = {
    **{f"{q}_{c}": u for q, u in CORNER_QUANTITIES.items() for c in CORNERS}, **CG_OUTPUTS}
#: The spec's symbols as aliases of output names.
OUTPUT_ALIASES: dict[str, str] = {
    "z_s": "heave", "theta": "pitch", "phi": "roll", "ddz_s": "heave_acceleration",
    **{f"z_s{i + 1}": f"body_displacement_{c}" for i, c in enumerate(CORNERS)},
    **{f"dz_s{i + 1}": f"body_velocity_{c}" for i, c in enumerate(CORNERS)},
    **{f"ddz_s{i + 1}": f"body_acceleration_{c}" for i, c in enumerate(CORNERS)},
    **{f"z_u{i + 1}": f"wheel_displacement_{c}" for i, c in enumerate(CORNERS)},
}
ROAD_INPUTS = tuple(f"z_r{i + 1}" for i in range(4))
ROAD_RATE_INPUTS = tuple(f"dz_r{i + 1}" for i in range(4))


def output_name(name: str) -> str:
    """The canonical output name for a name or a spec alias; ValueError if unknown."""
    canonical = OUTPUT_ALIASES.get(name, name)
    if canonical not in OUTPUT_UNITS:
        raise ValueError(f"unknown output {name!r}; known: {', '.join(OUTPUTS)} "
                         f"(aliases {', '.join(OUTPUT_ALIASES)})")
    return canonical


@dataclass(frozen=True)
class SecondOrderSystem:
    """``M q'' + C q' + K q = K_r z_r + C_r z_r'`` (SI units, shapes (7, 7) and (7, 4))."""

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    K_r: np.ndarray
    C_r: np.ndarray
    T: np.ndarray  #: (4, 3) body coordinates -> body displacement above each corner


def corner_geometry(params: VehicleParameters) -> np.ndarray:
    """T (4, 3): z_s,corner = T [z_s, theta, phi]."""
    return np.column_stack([np.ones(4), params.corner_x_m, params.corner_y_m])


def second_order(params: VehicleParameters) -> SecondOrderSystem:
    """Assemble M, C, K, K_r, C_r from the energy forms (module docstring)."""
    T = corner_geometry(params)
    S = suspension_selector(params)  # suspension deflection z_u - z_s,corner
    E = np.hstack([np.zeros((4, 3)), np.eye(4)])  # wheel displacement
    k, c = params.corner_array("k"), params.corner_array("c")
    k_t, c_t = params.corner_array("k_t"), params.corner_array("c_t")
    M = np.diag([params.m_s, params.I_p, params.I_r, *params.m_u])
    K = (S.T * k) @ S + (E.T * k_t) @ E
    C = (S.T * c) @ S + (E.T * c_t) @ E
    return SecondOrderSystem(M=M, C=C, K=K, K_r=E.T * k_t, C_r=E.T * c_t, T=T)


@dataclass(frozen=True)
class StateSpace:
    """Continuous state space ``x' = A x + B u``, ``y = C x + D u`` with named rows.

    ``A`` (14, 14), ``B`` (14, n_in), ``C`` (n_out, 14), ``D`` (n_out, n_in).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    params: VehicleParameters

    @property
    def has_rate_inputs(self) -> bool:
        """True when the road rates dz_r are inputs (some tyre damping c_t > 0)."""
        return len(self.inputs) == 8

    def select(self, outputs: list[str] | tuple[str, ...]) -> StateSpace:
        """The same system keeping only the named outputs (aliases allowed)."""
        names = tuple(output_name(o) for o in outputs)
        rows = [self.outputs.index(n) for n in names]
        return StateSpace(self.A, self.B, self.C[rows], self.D[rows], self.states,
                          self.inputs, names, self.params)


#: First row of each per-corner quantity in OUTPUTS (4 rows each), and of the CG outputs.
_ROW = {q: 4 * i for i, q in enumerate(CORNER_QUANTITIES)}
_CG_ROW = 4 * len(CORNER_QUANTITIES)
_CORNER = np.arange(4)


def _output_maps(params: VehicleParameters, T: np.ndarray):
    """Output = Cq q + Cv q' + Ca q'' + Dz z_r + Dv z_r', rows in OUTPUTS order.

    Per corner: body rows are T on [z_s, theta, phi], wheel rows select z_ui;
    tyre deflection = z_u - z_r, suspension travel = z_s,corner - z_u, tyre
    force = k_t (z_r - z_u) + c_t (z_r' - z_u'), DTPS = g_p (z_r - z_u).
    """
    n = len(OUTPUTS)
    Cq, Cv, Ca = np.zeros((3, n, N_DOF))
    Dz, Dv = np.zeros((2, n, 4))
    k_t, c_t = params.corner_array("k_t"), params.corner_array("c_t")
    g_p = params.dtps_gain_kpa_per_m()

    def body(M, q):
        M[_ROW[q]:_ROW[q] + 4, :3] = T

    def wheel(M, q, value=1.0):
        M[_ROW[q] + _CORNER, 3 + _CORNER] = value

    body(Cq, "body_displacement")
    body(Cv, "body_velocity")
    body(Ca, "body_acceleration")
    wheel(Cq, "wheel_displacement")
    wheel(Cv, "wheel_velocity")
    wheel(Ca, "wheel_acceleration")
    wheel(Cq, "tyre_deflection")
    Dz[_ROW["tyre_deflection"] + _CORNER, _CORNER] = -1.0
    body(Cq, "suspension_travel")
    wheel(Cq, "suspension_travel", -1.0)
    wheel(Cq, "tyre_force", -k_t)
    wheel(Cv, "tyre_force", -c_t)
    Dz[_ROW["tyre_force"] + _CORNER, _CORNER] = k_t
    Dv[_ROW["tyre_force"] + _CORNER, _CORNER] = c_t
    wheel(Cq, "dtps_pressure", -g_p)
    Dz[_ROW["dtps_pressure"] + _CORNER, _CORNER] = g_p
    # heave, pitch, roll; their velocities; their accelerations (CG_OUTPUTS order)
    for j, M in enumerate((Cq, Cv, Ca)):
        M[_CG_ROW + 3 * j + np.arange(3), np.arange(3)] = 1.0
    return Cq, Cv, Ca, Dz, Dv


def suspension_selector(params: VehicleParameters) -> np.ndarray:
    """S (4, 7): suspension compression z_u - z_s,corner = S q, S = [-T, I4]."""
    return np.hstack([-corner_geometry(params), np.eye(4)])


def acceleration_map(params: VehicleParameters, outputs) -> np.ndarray:
    """Ca (n_out, 7): how much of q'' each named output holds (acceleration rows; 0 elsewhere).

    An extra generalised force Q adds Ca M^-1 Q to the outputs of :func:`state_space`.
    """
    Ca = _output_maps(params, corner_geometry(params))[2]
    return Ca[[OUTPUTS.index(output_name(o)) for o in outputs]]


def state_space(params: VehicleParameters) -> StateSpace:
    """The continuous state space of ``params`` with every output of :data:`OUTPUTS`.

    Accelerations use q'' = M^-1 (K_r z_r + C_r z_r' - K q - C q'), so
    C = [Cq - Ca M^-1 K, Cv - Ca M^-1 C] and D = [Dz + Ca M^-1 K_r, Dv + Ca M^-1 C_r].
    """
    sys2 = second_order(params)
    m = np.diag(sys2.M)[:, None]
    # q'' = F [q, q', z_r, z_r']: the rows of M^-1 [-K, -C, K_r, C_r]
    F = np.hstack([-sys2.K, -sys2.C, sys2.K_r, sys2.C_r]) / m
    A = np.zeros((N_STATES, N_STATES))
    A[:N_DOF, N_DOF:] = np.eye(N_DOF)
    A[N_DOF:] = F[:, :N_STATES]
    B = np.zeros((N_STATES, 8))
    B[N_DOF:] = F[:, N_STATES:]
    Cq, Cv, Ca, Dz, Dv = _output_maps(params, sys2.T)
    CaF = Ca @ F
    C = np.hstack([Cq, Cv]) + CaF[:, :N_STATES]
    D = np.hstack([Dz, Dv]) + CaF[:, N_STATES:]
    with_rates = bool(np.any(params.corner_array("c_t") > 0))
    n_in = 8 if with_rates else 4
    return StateSpace(A=A, B=B[:, :n_in], C=C, D=D[:, :n_in], states=STATES,
                      inputs=(ROAD_INPUTS + ROAD_RATE_INPUTS)[:n_in], outputs=OUTPUTS,
                      params=params)


def road_input_vector(system: StateSpace, z_r: np.ndarray, dz_r: np.ndarray | None) -> np.ndarray:
    """Stack road displacements (4, n) and, if the system takes them, rates (4, n) into u."""
    if not system.has_rate_inputs:
        return np.asarray(z_r)
    if dz_r is None:
        raise ValueError("this system has tyre damping: road rates dz_r are needed")
    return np.vstack([z_r, dz_r])
