"""Time simulation of the 7-DOF model on sampled road inputs.

Linear tyres: the exact first-order-hold discretisation (the road is taken
piecewise linear between samples)::

    x[k+1] = Phi x[k] + Gamma0 u[k] + Gamma1 (u[k+1] - u[k])
    expm([[A h, B h, 0], [0, 0, I], [0, 0, 0]]) = [[Phi, Gamma0, Gamma1], [0, I, I], [0, 0, I]]

run in modal coordinates ``xi = V^-1 x`` (``Phi = V diag(mu) V^-1``), where each
mode is the scalar recursion ``xi[k+1] = mu xi[k] + g[k]`` that
``scipy.signal.lfilter`` runs in compiled code: ten minutes at 1 kHz cost a
few tens of milliseconds.

Nonlinear options, each off by default (then the result is the linear one, by
the same code path):

* one-sided tyres (``tyre_contact="one-sided"``): a tyre pushes but cannot
  pull, so the total contact force ``F_static + F_t`` is clipped at zero;
* an asymmetric damper (:class:`Nonlinear` ``damper_rebound_ratio`` r): with
  the suspension's compression rate ``v = d(z_u - z_s,corner)/dt``,
  ``F_d = c_c v`` in compression (v > 0) and ``c_r v`` in rebound, where
  ``c_c = 2 c / (1 + r)``, ``c_r = r c_c``: the mean rate stays ``c``, so a cycle
  of amplitude X at w dissipates ``pi w X^2 (c_c + c_r) / 2 = pi w c X^2``, as the
  linear damper does, but the rebound half dissipates r times the compression half;
* bump stops (``bump_stop_clearance_m``, ``bump_stop_stiffness_n_per_m``): a
  spring ``F_b = k_b max(d - clearance, 0)`` that acts only once the suspension is
  compressed by ``d = z_u - z_s,corner`` beyond its clearance from static.

Each adds a suspension force ``f`` (positive pushing body up and wheel down, as
``F_s``) to the linear one, a generalised force ``-S' f`` (:mod:`model.system`).
The equations become piecewise linear and are integrated with the road interpolated
linearly, by ``scipy.integrate.solve_ivp`` (``integrator="rk45"``, adaptive, for short records
such as a bump crossing) or by fixed-step RK4 with chunks side by side
(``integrator="rk4"``, :mod:`model.fixed_step`, for drives of many minutes); acceleration
outputs include the extra forces. Tyre damping is a profile setting (``c_t``),
linear, handled by the exact discretisation.

Every simulation reports lift-off: a corner lifts off when its dynamic tyre
force ``F_t = k_t (z_r - z_u) + c_t (dz_r - dz_u)`` falls below ``-F_static``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import numpy as np
import scipy.integrate
import scipy.interpolate
import scipy.linalg
import scipy.signal

from . import fixed_step
from .parameters import CORNERS, ParameterError, VehicleParameters
from .system import (
    StateSpace,
    acceleration_map,
    output_name,
    road_input_vector,
    second_order,
    state_space,
    suspension_selector,
)

TyreContact = Literal["linear", "one-sided"]
Integrator = Literal["rk45", "rk4"]


@dataclass(frozen=True)
class Nonlinear:
    """Nonlinear suspension options (module docstring); the defaults are the linear model."""

    damper_rebound_ratio: float = 1.0  #: r = c_rebound / c_compression, mean rate c kept
    bump_stop_clearance_m: float = float("inf")  #: compression from static before the stop
    bump_stop_stiffness_n_per_m: float = 0.0  #: k_b of each corner's bump stop

    def __post_init__(self) -> None:
        if not (np.isfinite(self.damper_rebound_ratio) and self.damper_rebound_ratio > 0):
            raise ParameterError("damper_rebound_ratio", "must be a finite positive number, "
                                 f"got {self.damper_rebound_ratio!r}")
        if not self.bump_stop_clearance_m >= 0:
            raise ParameterError("bump_stop_clearance_m", "must be >= 0")
        if not (np.isfinite(self.bump_stop_stiffness_n_per_m)
                and self.bump_stop_stiffness_n_per_m >= 0):
            raise ParameterError("bump_stop_stiffness_n_per_m", "must be a finite number >= 0")

    @property
    def active(self) -> bool:
        """True if any option departs from the linear model."""
        return self.damper_rebound_ratio != 1.0 or (
            np.isfinite(self.bump_stop_clearance_m) and self.bump_stop_stiffness_n_per_m > 0)


LINEAR = Nonlinear()


def with_tyre_damping(params: VehicleParameters, c_t_ns_per_m: float | None) -> VehicleParameters:
    """``params`` with tyre damping ``c_t`` at every corner (None: the profile's own)."""
    return params if c_t_ns_per_m is None else params.replace(c_t=(float(c_t_ns_per_m),) * 4)


def damper_force_n(c_ns_per_m, compression_rate_ms, rebound_ratio: float) -> np.ndarray:
    """Asymmetric damper force, N: c_c v for v > 0 (compression), r c_c v otherwise, c_c = 2c/(1+r).

    ``c_ns_per_m`` and ``compression_rate_ms`` broadcast; r = 1 is the linear c v.
    """
    v = np.asarray(compression_rate_ms, dtype=float)
    c_compression = 2.0 * np.asarray(c_ns_per_m, dtype=float) / (1.0 + rebound_ratio)
    return np.where(v > 0, c_compression, rebound_ratio * c_compression) * v


def bump_stop_force_n(compression_m, clearance_m: float, stiffness_n_per_m: float) -> np.ndarray:
    """Bump-stop force, N: k_b max(d - clearance, 0), zero within the clearance."""
    d = np.asarray(compression_m, dtype=float)
    return stiffness_n_per_m * np.maximum(d - clearance_m, 0.0)
#: Local error tolerances of the nonlinear integration (RK45, at most one sample per step).
ONE_SIDED_RTOL = 1e-8
ONE_SIDED_ATOL = 1e-10


@dataclass(frozen=True)
class DiscreteSystem:
    """First-order-hold exact discretisation of a :class:`StateSpace` at step ``dt_s``."""

    Phi: np.ndarray  #: (14, 14) state transition e^{A h}
    Gamma0: np.ndarray  #: (14, n_in) = int_0^h e^{A s} ds B
    Gamma1: np.ndarray  #: (14, n_in) ramp-input term
    dt_s: float


def discretize(system: StateSpace, dt_s: float) -> DiscreteSystem:
    """FOH discretisation via one matrix exponential of the augmented matrix (module doc)."""
    n, m = system.B.shape
    aug = np.zeros((n + 2 * m, n + 2 * m))
    aug[:n, :n] = system.A * dt_s
    aug[:n, n:n + m] = system.B * dt_s
    aug[n:n + m, n + m:] = np.eye(m)
    F = scipy.linalg.expm(aug)
    return DiscreteSystem(Phi=F[:n, :n], Gamma0=F[:n, n:n + m], Gamma1=F[:n, n + m:], dt_s=dt_s)


@dataclass(frozen=True)
class LiftOff:
    """Loss of tyre contact at one corner."""

    lifted: bool
    first_s: float | None  #: first time the contact force reaches zero, s
    time_without_contact_s: float
    min_contact_force_n: float  #: minimum of F_static + F_t (negative: a linear tyre pulling)


@dataclass(frozen=True)
class Simulation:
    """A simulated record: time, road, states and the named outputs."""

    t_s: np.ndarray  #: (n,)
    z_r: np.ndarray  #: (4, n) road displacement under each wheel, m
    x: np.ndarray  #: (14, n) states [q, q']
    outputs: Mapping[str, np.ndarray]  #: name -> (n,) in the units of system.OUTPUT_UNITS
    lift_off: Mapping[str, LiftOff]  #: keyed by corner
    tyre_contact: TyreContact
    params: VehicleParameters
    nonlinear: Nonlinear = LINEAR

    def __getitem__(self, name: str) -> np.ndarray:
        return self.outputs[output_name(name)]


def simulate(params: VehicleParameters, t_s: np.ndarray, z_r: np.ndarray,
             dz_r: np.ndarray | None = None, outputs: tuple[str, ...] | list[str] = (),
             tyre_contact: TyreContact = "linear", x0: np.ndarray | None = None,
             nonlinear: Nonlinear = LINEAR, integrator: Integrator = "rk45") -> Simulation:
    """Simulate from equilibrium (or ``x0``) on road ``z_r`` (4, n) sampled at uniform ``t_s``.

    ``dz_r`` (4, n) road rates are needed where tyre damping is non-zero.
    ``outputs``: names to compute (aliases allowed); tyre forces are always
    computed, for lift-off. ``tyre_contact``, ``nonlinear`` and ``integrator`` (used only
    where an option makes the equations nonlinear): module docstring.
    """
    t_s = np.asarray(t_s, dtype=float)
    z_r = np.asarray(z_r, dtype=float)
    if z_r.shape != (4, t_s.size):
        raise ValueError(f"z_r must have shape (4, {t_s.size}), got {z_r.shape}")
    dt = float(t_s[1] - t_s[0])
    if not np.allclose(np.diff(t_s), dt, rtol=1e-6, atol=1e-12):
        raise ValueError("t_s must be uniformly sampled")
    system = state_space(params)
    u = road_input_vector(system, z_r, dz_r)
    x0 = np.zeros(14) if x0 is None else np.asarray(x0, dtype=float)
    if tyre_contact not in ("linear", "one-sided"):
        raise ValueError(f"tyre_contact must be 'linear' or 'one-sided', got {tyre_contact!r}")
    if integrator not in ("rk45", "rk4"):
        raise ValueError(f"integrator must be 'rk45' or 'rk4', got {integrator!r}")
    names = tuple(dict.fromkeys([output_name(o) for o in outputs]
                                + [f"tyre_force_{c}" for c in CORNERS]))
    sel = system.select(names)
    if tyre_contact == "linear" and not nonlinear.active:
        x = _simulate_linear(discretize(system, dt), u, x0)
        y = sel.C @ x + sel.D @ u
    else:
        forces = _ExtraForces(system, tyre_contact == "one-sided", nonlinear)
        x = (_simulate_nonlinear(system, t_s, u, x0, forces) if integrator == "rk45"
             else _simulate_fixed_step(system, u, x0, dt, forces))
        # accelerations see the extra forces: q'' gains M^-1 Q(x, u)
        y = (sel.C @ x + sel.D @ u
             + acceleration_map(params, names) @ forces.accelerations(x, u))
    out = dict(zip(names, y))
    static = params.static_corner_load_n
    if tyre_contact == "one-sided":  # the force the road really exerts
        for i, c in enumerate(CORNERS):
            out[f"tyre_force_{c}"] = np.maximum(out[f"tyre_force_{c}"], -static[i])
    lift = {c: _lift_off(t_s, out[f"tyre_force_{c}"], static[i], dt) for i, c in enumerate(CORNERS)}
    return Simulation(t_s=t_s, z_r=z_r, x=x, outputs=out, lift_off=lift,
                      tyre_contact=tyre_contact, params=params, nonlinear=nonlinear)


def _simulate_linear(d: DiscreteSystem, u: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """x (14, n) from the FOH recursion, run mode by mode with lfilter.

    Complex modes come in conjugate pairs: only the one with Im(mu) > 0 is run
    and counted twice, x = sum_i w_i Re(V_i xi_i) with w = 2 (pairs) or 1 (real).
    """
    mu, V = np.linalg.eig(d.Phi)
    Vinv = np.linalg.inv(V)
    keep = mu.imag >= 0  # LAPACK returns real eigenvalues with an imaginary part of exactly 0
    weight = np.where(mu[keep].imag > 0, 2.0, 1.0)
    mu, V, Vinv = mu[keep], V[:, keep], Vinv[keep]
    # g[k] = (Gamma0 - Gamma1) u[k] + Gamma1 u[k+1] drives x[k+1]; one real matmul for both
    P = Vinv @ np.hstack([d.Gamma0 - d.Gamma1, d.Gamma1])  # (n_modes, 2 n_in)
    ri = np.vstack([P.real, P.imag]) @ np.vstack([u[:, :-1], u[:, 1:]])
    g = np.empty((mu.size, u.shape[1] - 1), dtype=complex)
    g.real, g.imag = ri[:mu.size], ri[mu.size:]
    xi0 = Vinv @ x0
    xi = np.empty((mu.size, u.shape[1]), dtype=complex)
    xi[:, 0] = xi0
    for i in range(mu.size):  # xi[k+1] = mu xi[k] + g[k]
        xi[i, 1:], _ = scipy.signal.lfilter([1.0], [1.0, -mu[i]], g[i], zi=[mu[i] * xi0[i]])
    Vw = V * weight
    return np.hstack([Vw.real, -Vw.imag]) @ np.vstack([xi.real, xi.imag])


class _ExtraForces:
    """The generalised forces the nonlinear options add to the linear model, Q (7, n).

    Q = -S' f_s + E' f_t: f_s the suspension's extra force (asymmetric damper minus
    c v, plus the bump stop), f_t the tension a one-sided tyre cannot carry,
    max(F_t, -F_static) - F_t, on the wheel only.
    """

    def __init__(self, system: StateSpace, one_sided: bool, nonlinear: Nonlinear):
        params = system.params
        self.S = suspension_selector(params)  # (4, 7): d = S q, compression z_u - z_s,corner
        self.minus_S_T = -self.S.T
        self.m_inv = 1.0 / np.diag(second_order(params).M)
        self.minus_static = -params.static_corner_load_n[:, None]
        self.k_t = params.corner_array("k_t")[:, None]
        self.c_t = params.corner_array("c_t")[:, None]
        self.c = params.corner_array("c")[:, None]
        self.one_sided, self.nl = one_sided, nonlinear
        self.with_rates = system.has_rate_inputs
        # the terms whose options are on; the others are zero and never computed (a long drive
        # evaluates the forces some ten million times)
        self.asymmetric = nonlinear.damper_rebound_ratio != 1.0
        self.stop = (nonlinear.bump_stop_stiffness_n_per_m > 0
                     and np.isfinite(nonlinear.bump_stop_clearance_m))

    def generalised(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Q (7, n) for states x (14, n) and inputs u (n_in, n)."""
        q, dq = x[:7], x[7:]
        f_s = None
        if self.asymmetric:
            v = self.S @ dq
            f_s = damper_force_n(self.c, v, self.nl.damper_rebound_ratio) - self.c * v
        if self.stop:
            f_b = bump_stop_force_n(self.S @ q, self.nl.bump_stop_clearance_m,
                                    self.nl.bump_stop_stiffness_n_per_m)
            f_s = f_b if f_s is None else f_s + f_b
        Q = np.zeros((7, x.shape[1])) if f_s is None else self.minus_S_T @ f_s
        if self.one_sided:
            f_t = self.k_t * (u[:4] - q[3:])
            if self.with_rates:  # some c_t > 0
                f_t += self.c_t * (u[4:] - dq[3:])
            Q[3:] += np.maximum(f_t, self.minus_static) - f_t
        return Q

    def accelerations(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """M^-1 Q (7, n): what the extra forces add to q''."""
        return self.m_inv[:, None] * self.generalised(x, u)


def _simulate_nonlinear(system: StateSpace, t_s: np.ndarray, u: np.ndarray, x0: np.ndarray,
                        forces: _ExtraForces) -> np.ndarray:
    """Integrate M q'' = -K q - C q' + K_r z_r + C_r z_r' + Q(q, q', z_r) (RK45, solve_ivp)."""
    u_of_t = scipy.interpolate.interp1d(t_s, u, axis=1, assume_sorted=True,
                                        fill_value="extrapolate")

    def rhs(t, x):
        ut = u_of_t(t)
        ddq = system.A[7:] @ x + system.B[7:] @ ut
        ddq += forces.accelerations(x[:, None], ut[:, None])[:, 0]
        return np.concatenate([x[7:], ddq])

    dt = t_s[1] - t_s[0]
    sol = scipy.integrate.solve_ivp(rhs, (t_s[0], t_s[-1]), x0, t_eval=t_s, method="RK45",
                                    max_step=dt, rtol=ONE_SIDED_RTOL, atol=ONE_SIDED_ATOL)
    if not sol.success:  # pragma: no cover - solver failure is a bug to see
        raise RuntimeError(f"nonlinear integration failed: {sol.message}")
    return sol.y


def _simulate_fixed_step(system: StateSpace, u: np.ndarray, x0: np.ndarray, dt_s: float,
                         forces: _ExtraForces) -> np.ndarray:
    """The same equations by fixed-step RK4, chunks side by side (:mod:`model.fixed_step`).

    The step resolves the fastest of the linear modes and a wheel on its tyre, spring and
    bump stop, sqrt((k + k_t + k_b) / m_u); the chunks start from the linear solution.
    """
    params = system.params
    lam = np.linalg.eigvals(system.A)
    k_b = forces.nl.bump_stop_stiffness_n_per_m if forces.stop else 0.0
    wheel = np.sqrt((params.corner_array("k") + params.corner_array("k_t") + k_b)
                    / np.asarray(params.m_u, float))
    n_sub = fixed_step.substeps(dt_s, max(float(np.abs(lam).max()), float(wheel.max())))
    chunk = fixed_step.chunk_samples(dt_s, float(-lam.real.max()), u.shape[1])
    x, _ = fixed_step.integrate(system.A, system.B, forces.accelerations, u, x0,
                                _simulate_linear(discretize(system, dt_s), u, x0), dt_s,
                                n_sub, chunk)
    return x


def _lift_off(t_s: np.ndarray, tyre_force_n: np.ndarray, static_n: float, dt_s: float) -> LiftOff:
    contact = static_n + tyre_force_n
    off = contact <= 0.0
    first = float(t_s[np.argmax(off)]) if off.any() else None
    return LiftOff(lifted=bool(off.any()), first_s=first,
                   time_without_contact_s=float(off.sum() * dt_s),
                   min_contact_force_n=float(contact.min()))
