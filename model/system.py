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
    S = np.hstack([-T, np.eye(4)])  # suspension deflection z_u - z_s,corner
    E = np.hstack([np.zeros((4, 3)), np.eye(4)])  # wheel displacement
    k, c = params.corner_array("k"), params.corner_array("c")
    k_t, c_t = params.corner_array("k_t"), params.corner_array("c_t")
    M = np.diag([params.m_s, params.I_p, params.I_r, *params.m_u])
    K = S.T @ np.diag(k) @ S + E.T @ np.diag(k_t) @ E
    C = S.T @ np.diag(c) @ S + E.T @ np.diag(c_t) @ E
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

    def select(self, outputs: list[str] | tuple[str, ...]) -> "StateSpace":
        """The same system keeping only the named outputs (aliases allowed)."""
        names = tuple(output_name(o) for o in outputs)
        rows = [self.outputs.index(n) for n in names]
        return StateSpace(self.A, self.B, self.C[rows], self.D[rows], self.states,
                          self.inputs, names, self.params)


def _output_maps(params: VehicleParameters, T: np.ndarray):
    """Output = Cq q + Cv q' + Ca q'' + Dz z_r + Dv z_r', one row per output in OUTPUTS."""
    n_out = len(OUTPUTS)
    Cq, Cv, Ca = (np.zeros((n_out, N_DOF)) for _ in range(3))
    Dz, Dv = np.zeros((n_out, 4)), np.zeros((n_out, 4))
    row = {name: i for i, name in enumerate(OUTPUTS)}
    k_t, c_t = params.corner_array("k_t"), params.corner_array("c_t")
    g_p = params.dtps_gain_kpa_per_m()
    for i, corner in enumerate(CORNERS):
        body = np.zeros(N_DOF)
        body[:3] = T[i]
        wheel = np.zeros(N_DOF)
        wheel[3 + i] = 1.0
        Cq[row[f"body_displacement_{corner}"]] = body
        Cv[row[f"body_velocity_{corner}"]] = body
        Ca[row[f"body_acceleration_{corner}"]] = body
        Cq[row[f"wheel_displacement_{corner}"]] = wheel
        Cv[row[f"wheel_velocity_{corner}"]] = wheel
        Ca[row[f"wheel_acceleration_{corner}"]] = wheel
        Cq[row[f"tyre_deflection_{corner}"]] = wheel
        Dz[row[f"tyre_deflection_{corner}"], i] = -1.0
        Cq[row[f"suspension_travel_{corner}"]] = body - wheel
        r = row[f"tyre_force_{corner}"]
        Cq[r], Cv[r] = -k_t[i] * wheel, -c_t[i] * wheel
        Dz[r, i], Dv[r, i] = k_t[i], c_t[i]
        r = row[f"dtps_pressure_{corner}"]
        Cq[r], Dz[r, i] = -g_p * wheel, g_p
    for j, (disp, vel, acc) in enumerate([("heave", "heave_velocity", "heave_acceleration"),
                                          ("pitch", "pitch_velocity", "pitch_acceleration"),
                                          ("roll", "roll_velocity", "roll_acceleration")]):
        Cq[row[disp], j] = Cv[row[vel], j] = Ca[row[acc], j] = 1.0
    return Cq, Cv, Ca, Dz, Dv


def state_space(params: VehicleParameters) -> StateSpace:
    """The continuous state space of ``params`` with every output of :data:`OUTPUTS`.

    Accelerations use q'' = M^-1 (K_r z_r + C_r z_r' - K q - C q'), so
    C = [Cq - Ca M^-1 K, Cv - Ca M^-1 C] and D = [Dz + Ca M^-1 K_r, Dv + Ca M^-1 C_r].
    """
    sys2 = second_order(params)
    Minv = np.diag(1.0 / np.diag(sys2.M))
    A = np.block([[np.zeros((N_DOF, N_DOF)), np.eye(N_DOF)],
                  [-Minv @ sys2.K, -Minv @ sys2.C]])
    B = np.vstack([np.zeros((N_DOF, 8)), np.hstack([Minv @ sys2.K_r, Minv @ sys2.C_r])])
    Cq, Cv, Ca, Dz, Dv = _output_maps(params, sys2.T)
    C = np.hstack([Cq - Ca @ Minv @ sys2.K, Cv - Ca @ Minv @ sys2.C])
    D = np.hstack([Dz + Ca @ Minv @ sys2.K_r, Dv + Ca @ Minv @ sys2.C_r])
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
