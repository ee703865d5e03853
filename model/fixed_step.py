"""Fixed-step RK4 for the ride model with extra forces, long records integrated chunk by chunk
side by side.

The equations (:mod:`model.system`, :mod:`model.simulate`)::

    x' = A x + B u(t) + [0; a(x, u)],    a = M^-1 Q(x, u)  (7, n), the extra forces' accelerations

with the road inputs ``u`` piecewise linear between samples, the input the exact first-order
hold of :func:`model.simulate.discretize` assumes, so that with ``a = 0`` the two methods solve
the same problem and differ by RK4's error alone.

**Step.** Classical RK4 with ``n_sub`` equal steps per sample interval (a sample is always a step
boundary, so the input is smooth within every step): ``h = dt / n_sub``, the coarsest step with
``h <= 1 / MIN_STEP_HZ`` and ``omega_max h <= MAX_OMEGA_H``, ``omega_max`` the largest
``|lambda|`` of the system's modes and of a wheel held by its tyre, spring and (if any) bump stop,
``sqrt((k + k_t + k_b) / m_u)``. On a mode ``lambda`` RK4's growth factor per step is
``R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24 = e^z - z^5/120 + O(z^6)``, ``z = lambda h``; a forced
response of that mode has relative error about ``|z|^4 / (120 zeta)`` (the step's error over
the ``1 / (zeta |z|)`` steps the mode remembers). At 2 kHz the wheel hop of the study's car
(``|lambda|`` = 45-49 rad/s, zeta 0.36-0.51) has ``|z|`` <= 0.025 and a relative error of
at most 8e-9 (measured against the exact linear recursion: 3e-9). A bump stop of 1e7 N/m
(the CLI's largest) holds a front wheel at sqrt((k + k_t + k_b) / m_u) = 337 rad/s, ``|z|`` =
0.17 at 2 kHz, so the step shrinks to 4 a sample at 1 kHz (``|z|`` = 0.084), far inside RK4's
stability limit of 2.78. The kinks of the nonlinear forces (at zero compression rate, at the
bump stop's clearance, at zero contact force) are continuous in force, so a step across one
loses an order, not the accuracy at 1 kHz outputs: against ``solve_ivp``'s RK45 at rtol 1e-8,
outputs agree to 1e-5 of their range with a 3:1 damper, a 2e5 N/m bump stop or one-sided
tyres, and the body acceleration to 4e-4 of its range against a 1e7 N/m stop's impacts.

**Chunks side by side.** A step costs a few numpy calls whatever the width of the arrays, so
the record is cut into ``B`` chunks of ``T`` seconds integrated as ``B`` columns at once
(``x`` (14, B) for the ride model), each from a start state: in the first pass the ``guess``
(the linear solution, exact without extra forces), then the previous pass's end state of the
chunk before. Pass p reproduces the sequential integration (to round-off) on the first p chunks,
and a
start state's error decays through a chunk like the slowest mode, ``e^{-sigma T}`` with
``sigma = min(-Re lambda)`` (0.72 1/s, the study's car's roll); with ``T = CHUNK_DECAYS /
sigma`` each pass shrinks the junctions' mismatch by ``e^-CHUNK_DECAYS``. Passes stop once
every junction agrees within ``JUNCTION_RTOL`` times the state's range (over the first pass),
far below the step's error, so the result is the sequential one to that tolerance; at worst
(no decay) after B passes, exactly. The cost is passes x T of stepping, whatever the record's
length: for the study's car about 5 passes of 7 s, 70 000 steps (without extra forces the
linear guess is already the answer and one pass is enough).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

#: The coarsest RK4 step rate, Hz, and the largest |lambda| h (module docstring).
MIN_STEP_HZ = 2000.0
MAX_OMEGA_H = 0.1
#: Chunk length in time constants of the slowest mode, and its bounds, s.
CHUNK_DECAYS = 5.0
CHUNK_BOUNDS_S = (1.0, 60.0)
#: Junction tolerance, relative to each state's range over the first pass.
JUNCTION_RTOL = 1e-8

#: a(x, u) -> (n_dof, B): the extra forces' accelerations for states x (2 n_dof, B) = [q; q'] and
#: inputs u (n_in, B).
ExtraAcceleration = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class FixedStepReport:
    """How an integration went: steps per sample, chunks and passes."""

    substeps: int  #: RK4 steps per sample interval
    step_s: float
    chunks: int
    passes: int


def substeps(dt_s: float, omega_max_rad_s: float) -> int:
    """n_sub: the fewest equal RK4 steps per sample with h <= 1/MIN_STEP_HZ and omega h <=
    MAX_OMEGA_H."""
    return max(1, int(np.ceil(dt_s * MIN_STEP_HZ - 1e-9)),
               int(np.ceil(dt_s * omega_max_rad_s / MAX_OMEGA_H - 1e-9)))


def chunk_samples(dt_s: float, slowest_decay_per_s: float, n_samples: int) -> int:
    """Sample intervals per chunk: CHUNK_DECAYS time constants of the slowest mode, bounded."""
    lo, hi = CHUNK_BOUNDS_S
    chunk_s = float(np.clip(CHUNK_DECAYS / max(slowest_decay_per_s, 1e-12), lo, hi))
    return max(1, min(n_samples - 1, int(round(chunk_s / dt_s))))


def integrate(A: np.ndarray, B: np.ndarray, extra: ExtraAcceleration, u: np.ndarray,
              x0: np.ndarray, guess: np.ndarray, dt_s: float, n_sub: int,
              chunk: int) -> tuple[np.ndarray, FixedStepReport]:
    """States x (2 n_dof, n) = [q; q'] at the samples of ``u`` (n_in, n), from ``x0`` at sample 0.

    ``A`` (2 n_dof, 2 n_dof), ``B`` (2 n_dof, n_in): the linear system (the ride model's
    ``n_dof`` is 7) in second-order form, the inputs driving accelerations only (``B``'s upper
    half zero, checked); ``extra``: its extra accelerations; ``guess`` (2 n_dof, n): first start
    states of the chunks; ``n_sub`` RK4 steps per sample interval, ``chunk`` sample intervals
    per chunk (module docstring).
    """
    n, n_states = u.shape[1], A.shape[0]
    if np.any(B[:n_states // 2]):
        raise ValueError("the inputs must drive accelerations only (B's upper half zero)")
    n_chunks = max(1, -(-(n - 1) // chunk))
    # sample indices of every chunk, padded past the end by holding the last input
    index = np.minimum(np.arange(n_chunks)[:, None] * chunk + np.arange(chunk + 1), n - 1)
    U = u[:, index]  # (n_in, B, chunk + 1)
    BU = np.einsum("si,ibk->sbk", B[n_states // 2:], U)  # (n_dof, B, chunk + 1): B u, in q''
    starts = guess[:, index[:, 0]].copy()
    starts[:, 0] = x0
    X = np.empty((n_states, n_chunks, chunk + 1))
    first, passes = 0, 0
    while True:
        passes += 1
        _rk4(A, extra, U[:, first:], BU[:, first:], starts[:, first:], dt_s / n_sub, n_sub,
             out=X[:, first:])
        if passes == 1:  # each state's range over the first pass
            tol = JUNCTION_RTOL * (np.ptp(X.reshape(n_states, -1), axis=1)[:, None] + 1e-300)
        ends = X[:, :-1, chunk]
        bad = np.flatnonzero(np.any(np.abs(ends - starts[:, 1:]) > tol, axis=0))
        if bad.size == 0:
            break
        first = int(bad[0]) + 1  # chunks before it started where the one before them ended
        starts[:, first:] = ends[:, first - 1:]
    x = np.concatenate([X[:, :, :chunk].reshape(n_states, -1), X[:, -1:, chunk]], axis=1)
    # the last chunk's padding ends beyond the record: drop it
    return x[:, :n], FixedStepReport(n_sub, dt_s / n_sub, n_chunks, passes)


def _rk4(A: np.ndarray, extra: ExtraAcceleration, U: np.ndarray, BU: np.ndarray,
         x0: np.ndarray, h: float, n_sub: int, out: np.ndarray) -> None:
    """RK4 on every column at once into ``out`` (2 n_dof, B, K + 1) from x0 (2 n_dof, B); U, BU
    (., B, K + 1)."""
    n_dof = A.shape[0] // 2
    X = out
    X[:, :, 0] = x = x0
    half, sixth = h / 2.0, h / 6.0
    fractions = [(s, s + 0.5, s + 1.0) for s in range(n_sub)]

    def f(x, u, bu):  # x' = A x + [0; B u + a(x, u)]
        dx = A @ x
        dx[n_dof:] += bu + extra(x, u)
        return dx

    for k in range(U.shape[2] - 1):
        u0, du = U[:, :, k], (U[:, :, k + 1] - U[:, :, k]) / n_sub
        b0, db = BU[:, :, k], (BU[:, :, k + 1] - BU[:, :, k]) / n_sub
        for s0, s_mid, s1 in fractions:
            u_mid, b_mid = u0 + s_mid * du, b0 + s_mid * db
            k1 = f(x, u0 + s0 * du, b0 + s0 * db)
            k2 = f(x + half * k1, u_mid, b_mid)
            k3 = f(x + half * k2, u_mid, b_mid)
            k4 = f(x + h * k3, u0 + s1 * du, b0 + s1 * db)
            x = x + sixth * (k1 + 2.0 * (k2 + k3) + k4)
        X[:, :, k + 1] = x
