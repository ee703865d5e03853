"""Kalman filtering of a :class:`FilterModel`: filterpy's KalmanFilter (reference) and the fast path.

Each sample ``k`` (prior ``x-``, posterior ``x+``)::

    e = y - H x-              innovation
    S = H P- H' + R           its covariance
    K = P- H' S^-1            gain
    x+ = x- + K e             update
    x-[k+1] = Phi x+          predict, P-[k+1] = Phi P+ Phi' + Q

The model is time-invariant, so P- converges to the solution of the discrete
algebraic Riccati equation ``P = Phi (P - P H' (H P H' + R)^-1 H P) Phi' + Q``
(scipy.linalg.solve_discrete_are) and the filter becomes one fixed linear system::

    x-[k+1] = F x-[k] + Phi K y[k],   F = Phi (I - K H)

The fast path runs that system as a recursion vectorised over columns: many
streams (vehicles, windows) and, for few streams, chunks of each stream
stitched together exactly by superposition (:func:`run_steady_state`). The
modal form (diagonalise F, one scipy.signal.lfilter per mode) was tried
first and dropped: F has slow, nearly repeated modes (absolute heave and the
rear road are barely observable; the accelerometer's spectrum vanishes at DC),
its eigenvector matrix had cond(V) ~ 1e8 and the estimates lost four digits.
After the transient of the time-varying filter (P- settling from its start to
the DARE solution) both give the same estimates.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg
from filterpy.kalman import KalmanFilter

from .discrete import FilterModel

@dataclass(frozen=True, eq=False)
class SteadyStateFilter:
    """The steady-state filter of ``model`` (shapes: n states, n_y channels, n_q quantities).

    Covariances are constant: ``P_prior``, ``P_post`` (n, n), ``S`` (n_y, n_y);
    ``quantity_covariance`` = C_q P+ C_q' (n_q, n_q). ``F`` = Phi (I - K H).
    """

    model: FilterModel
    P_prior: np.ndarray
    P_post: np.ndarray
    K: np.ndarray  #: (n, n_y)
    F: np.ndarray  #: (n, n)
    S: np.ndarray
    S_inv: np.ndarray
    log_det_2pi_S: float  #: log det(2 pi S)
    quantity_covariance: np.ndarray

    def output_maps(self, estimates: bool) -> tuple[np.ndarray, np.ndarray]:
        """(M_x, M_y): [e; C_q x+] = M_x x- + M_y y, with e = y - H x-, C_q x+ = C_q (I - K H) x- + C_q K y."""
        model = self.model
        M_x, M_y = -model.H, np.eye(model.H.shape[0])
        if estimates:
            I_KH = np.eye(model.n_states) - self.K @ model.H
            M_x = np.vstack([M_x, model.C_q @ I_KH])
            M_y = np.vstack([M_y, model.C_q @ self.K])
        return M_x, M_y


@lru_cache(maxsize=512)
def steady_state(model: FilterModel) -> SteadyStateFilter:
    """Steady-state gain from the DARE (cached per model)."""
    Phi, Q, H, R = model.Phi, model.Q, model.H, model.R
    P = scipy.linalg.solve_discrete_are(Phi.T, H.T, Q, R)
    P = 0.5 * (P + P.T)
    S = H @ P @ H.T + R  # S = H P H' + R
    S_inv = np.linalg.inv(S)
    K = P @ H.T @ S_inv  # K = P H' S^-1
    I_KH = np.eye(model.n_states) - K @ H
    P_post = I_KH @ P @ I_KH.T + K @ R @ K.T  # Joseph form
    _, log_det = np.linalg.slogdet(2 * np.pi * S)
    return SteadyStateFilter(model=model, P_prior=P, P_post=P_post, K=K, F=Phi @ I_KH, S=S, S_inv=S_inv,
                             log_det_2pi_S=float(log_det), quantity_covariance=model.C_q @ P_post @ model.C_q.T)


@dataclass(frozen=True)
class FilterRun:
    """What a run over samples k = 0..N-1 gives (leading axes: streams).

    ``innovations`` (..., n_y, N); ``estimates`` (..., n_q, N) posterior means of
    the model's quantities (None if not asked for); ``x_next`` (..., n) the prior
    state at sample N, to continue with.
    """

    innovations: np.ndarray
    estimates: np.ndarray | None
    x_next: np.ndarray


#: Columns (streams times chunks) a step of the recursion works on at once.
BLOCK_COLUMNS = 512
#: Shortest chunk a stream is cut into, samples.
MIN_CHUNK = 64


def run_steady_state(ssf: SteadyStateFilter, y: np.ndarray, x0: np.ndarray | None = None,
                     estimates: bool = True) -> FilterRun:
    """Run the steady-state filter over ``y`` (..., n_y, N) from prior state ``x0`` (..., n) (default 0).

    The recursion ``x-[k+1] = F x-[k] + Phi K y[k]`` steps all columns at once
    (one matrix product per sample over blocks of about :data:`BLOCK_COLUMNS`
    columns), then ``[e; C_q x+] = M_x x- + M_y y`` for all samples in one
    product (:meth:`SteadyStateFilter.output_maps`). Few streams are cut into
    chunks of L samples run side by side: each chunk's zero-state end state is
    ``x_c = sum_k F^(L-1-k) Phi K y[k]`` (one product with the Krylov matrix),
    the true starts follow from ``x_start[c + 1] = F^L x_start[c] + x_c``, and
    the chunks then run from those starts: exact, by superposition.
    """
    y = np.asarray(y, dtype=float)
    lead, (n_y, n_samples) = y.shape[:-2], y.shape[-2:]
    n = ssf.model.n_states
    y3 = y.reshape((-1, n_y, n_samples))
    x0 = np.zeros((y3.shape[0], n)) if x0 is None else np.broadcast_to(x0, lead + (n,)).reshape(-1, n)
    M_x, M_y = ssf.output_maps(estimates)
    step = np.hstack([ssf.F, ssf.model.Phi @ ssf.K])
    readout = np.hstack([M_x, M_y])
    outputs = np.empty((y3.shape[0], readout.shape[0], n_samples))
    x_next = np.empty((y3.shape[0], n))
    for i in range(0, y3.shape[0], BLOCK_COLUMNS):
        block = slice(i, i + BLOCK_COLUMNS)
        x_next[block] = _run_block(step, readout, y3[block], x0[block], outputs[block])
    outputs = outputs.reshape(lead + outputs.shape[1:])
    return FilterRun(innovations=outputs[..., :n_y, :], estimates=outputs[..., n_y:, :] if estimates else None,
                     x_next=x_next.reshape(lead + (n,)))


def _run_block(step: np.ndarray, readout: np.ndarray, y: np.ndarray, x0: np.ndarray,
               outputs: np.ndarray) -> np.ndarray:
    """Streams y (S, n_y, N) from x0 (S, n): fills ``outputs`` (S, n_out, N), returns the prior state at N (S, n).

    ``step`` = [F, Phi K] (n, n + n_y), ``readout`` = [M_x, M_y] (n_out, n + n_y).
    Column s * chunks + c of the work array is chunk c of stream s;
    ``w[k] = [x-[k]; y[k]]`` for the local steps k = 0..L.
    """
    n_streams, n_y, n_samples = y.shape
    n = step.shape[0]
    length = -(-n_samples // int(np.clip(BLOCK_COLUMNS // n_streams, 1, max(1, n_samples // MIN_CHUNK))))
    chunks = -(-n_samples // length)  # every chunk holds samples
    padded = np.zeros((n_streams, n_y, chunks * length))
    padded[..., :n_samples] = y
    y_steps = padded.reshape(n_streams, n_y, chunks, length).transpose(3, 1, 0, 2).reshape(length, n_y, -1)
    w = np.empty((length + 1, n + n_y, n_streams * chunks))
    w[:length, n:] = y_steps
    w[length, n:] = 0.0
    start = np.zeros((n, n_streams, chunks))
    start[:, :, 0] = x0.T
    if chunks > 1:
        F, G = step[:, :n], step[:, n:]
        krylov = np.empty((n, length, n_y))  # krylov[:, k] = F^(L-1-k) G
        power = G
        for k in range(length - 1, -1, -1):
            krylov[:, k] = power
            power = F @ power
        x_end = (krylov.reshape(n, -1) @ y_steps.reshape(-1, n_streams * chunks)).reshape(n, n_streams, chunks)
        F_L = np.linalg.matrix_power(F, length)
        for c in range(1, chunks):
            start[:, :, c] = F_L @ start[:, :, c - 1] + x_end[:, :, c - 1]
    w[0, :n] = start.reshape(n, -1)
    for k in range(length):  # x-[k+1] = F x-[k] + Phi K y[k]
        np.matmul(step, w[k], out=w[k + 1, :n])
    out = np.matmul(readout, w[:length]).reshape(length, -1, n_streams, chunks)  # (L, n_out, S, chunks)
    full = (chunks - 1) * length
    if chunks > 1:
        outputs[..., :full].reshape(n_streams, -1, chunks - 1, length)[...] = out[..., :-1].transpose(2, 1, 3, 0)
    k_next = n_samples - full  # local step of sample N in the last chunk
    outputs[..., full:] = out[:k_next, :, :, -1].transpose(2, 1, 0)
    return w[k_next, :n].reshape(n, n_streams, chunks)[:, :, -1].T


@dataclass(frozen=True)
class ReferenceRun:
    """filterpy's time-varying filter over N samples: priors, posteriors, innovations and S_k."""

    x_prior: np.ndarray  #: (n, N)
    x_post: np.ndarray  #: (n, N)
    innovations: np.ndarray  #: (n_y, N)
    S: np.ndarray  #: (N, n_y, n_y)

    def estimates(self, model: FilterModel) -> np.ndarray:
        """Posterior quantities C_q x+, (n_q, N)."""
        return model.C_q @ self.x_post


def run_filterpy(model: FilterModel, y: np.ndarray, x0: np.ndarray | None = None,
                 P0: np.ndarray | None = None) -> ReferenceRun:
    """The reference: filterpy.kalman.KalmanFilter, update then predict at each sample of ``y`` (n_y, N).

    Starts from prior ``x0`` (n,) (default 0) and ``P0`` (n, n) (default: the
    state's stationary covariance, the exact prior of a stationary record).
    """
    y = np.asarray(y, dtype=float)
    n, (n_y, n_samples) = model.n_states, y.shape
    kf = KalmanFilter(dim_x=n, dim_z=n_y)
    kf.F, kf.Q, kf.H, kf.R = (np.array(a) for a in (model.Phi, model.Q, model.H, model.R))
    kf.x = np.zeros((n, 1)) if x0 is None else np.asarray(x0, dtype=float).reshape(n, 1)
    kf.P = model.stationary_covariance() if P0 is None else np.array(P0, dtype=float)
    x_prior, x_post = np.empty((n, n_samples)), np.empty((n, n_samples))
    innovations, S = np.empty((n_y, n_samples)), np.empty((n_samples, n_y, n_y))
    for k in range(n_samples):
        x_prior[:, k] = kf.x[:, 0]
        kf.update(y[:, k])
        x_post[:, k], innovations[:, k], S[k] = kf.x[:, 0], kf.y[:, 0], kf.S
        kf.predict()
    return ReferenceRun(x_prior=x_prior, x_post=x_post, innovations=innovations, S=S)
