"""Kalman filtering of a :class:`FilterModel`: filterpy's KalmanFilter (reference) and the fast
path.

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
stitched together exactly by superposition (:func:`run_steady_state`). One
matrix product advances m samples at once (the lifted system, :func:`lifted`):
with few outputs per sample it costs a third of m single steps' multiply-adds,
in products large enough for BLAS to run near its peak. The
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
        """(M_x, M_y): [e; C_q x+] = M_x x- + M_y y, with e = y - H x-,
        C_q x+ = C_q (I - K H) x- + C_q K y."""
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
    return SteadyStateFilter(model=model, P_prior=P, P_post=P_post, K=K, F=Phi @ I_KH, S=S,
                             S_inv=S_inv, log_det_2pi_S=float(log_det),
                             quantity_covariance=model.C_q @ P_post @ model.C_q.T)


@dataclass(frozen=True)
class FilterRun:
    """What a run over samples k = 0..N-1 gives (leading axes: streams).

    ``innovations`` (..., n_y, N); ``estimates`` (..., n_q, N) posterior means of
    the model's quantities (None if not asked for); ``x_next`` (..., n) the prior
    state at sample N, to continue with; ``x_prior`` (..., n, N) the priors (if kept).
    """

    innovations: np.ndarray
    estimates: np.ndarray | None
    x_next: np.ndarray
    x_prior: np.ndarray | None = None


#: Columns (streams times chunks) a step of the recursion works on at once.
BLOCK_COLUMNS = 512
#: Shortest chunk a stream is cut into, samples.
MIN_CHUNK = 64


def recursion(step: np.ndarray, readout: np.ndarray, u: np.ndarray,
              x0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``x[k+1] = A x[k] + B u[k]``, ``out[k] = C x[k] + D u[k]`` over ``u`` (..., n_u, N) from
    ``x0`` (..., n).

    ``step`` = [A, B] (n, n + n_u), ``readout`` = [C, D] (n_out, n + n_u); returns
    (out (..., n_out, N), x[N] (..., n)). All columns advance together, one
    matrix product per m samples (:func:`lifted`), over blocks of about
    :data:`BLOCK_COLUMNS` columns. Few streams are cut into chunks of L samples
    run side by side: each chunk's zero-state end state is ``x_c = sum_k A^(L-1-k) B u[k]`` (one
    product with the Krylov matrix), the true starts follow from
    ``x_start[c + 1] = A^L x_start[c] + x_c``, and the chunks then run from
    those starts: exact, by superposition.
    """
    u = np.asarray(u, dtype=float)
    lead, (n_u, n_samples) = u.shape[:-2], u.shape[-2:]
    n = step.shape[0]
    u3 = u.reshape((-1, n_u, n_samples))
    x0 = (np.zeros((u3.shape[0], n)) if x0 is None
          else np.broadcast_to(x0, lead + (n,)).reshape(-1, n))
    out = np.empty((u3.shape[0], readout.shape[0], n_samples))
    x_next = np.empty((u3.shape[0], n))
    for i in range(0, u3.shape[0], BLOCK_COLUMNS):
        block = slice(i, i + BLOCK_COLUMNS)
        x_next[block] = _run_block(step, readout, u3[block], x0[block], out[block])
    return out.reshape(lead + out.shape[1:]), x_next.reshape(lead + (n,))


def run_steady_state(ssf: SteadyStateFilter, y: np.ndarray, x0: np.ndarray | None = None,
                     estimates: bool = True, keep_states: bool = False) -> FilterRun:
    """Run the steady-state filter over ``y`` (..., n_y, N) from prior state ``x0`` (..., n)
    (default 0).

    :func:`recursion` with ``x-[k+1] = F x-[k] + Phi K y[k]`` and the readout
    ``[e; C_q x+] = M_x x- + M_y y`` (:meth:`SteadyStateFilter.output_maps`),
    plus ``x-`` itself with ``keep_states``.
    """
    model = ssf.model
    n, n_y = model.n_states, model.H.shape[0]
    M_x, M_y = ssf.output_maps(estimates)
    if keep_states:
        M_x, M_y = np.vstack([M_x, np.eye(n)]), np.vstack([M_y, np.zeros((n, n_y))])
    out, x_next = recursion(np.hstack([ssf.F, model.Phi @ ssf.K]), np.hstack([M_x, M_y]), y, x0)
    n_q = model.C_q.shape[0] if estimates else 0
    return FilterRun(innovations=out[..., :n_y, :],
                     estimates=out[..., n_y:n_y + n_q, :] if estimates else None,
                     x_next=x_next, x_prior=out[..., n_y + n_q:, :] if keep_states else None)


@dataclass(frozen=True, eq=False)
class SmootherGains:
    """Steady Rauch-Tung-Striebel smoother of a steady-state filter.

    ``C_s = P+ Phi' (P-)^-1`` (n, n); ``P_smooth`` solves ``P = C_s P C_s' + P+ - C_s P- C_s'``
    (the smoothed covariance away from the window's end); ``quantity_covariance`` C_q P_smooth C_q'.
    """

    C_s: np.ndarray
    P_smooth: np.ndarray
    quantity_covariance: np.ndarray


@lru_cache(maxsize=512)
def smoother_gains(ssf: SteadyStateFilter) -> SmootherGains:
    """The steady RTS smoother of ``ssf`` (cached)."""
    C_s = scipy.linalg.solve(ssf.P_prior, ssf.model.Phi @ ssf.P_post, assume_a="pos").T
    P = scipy.linalg.solve_discrete_lyapunov(C_s, ssf.P_post - C_s @ ssf.P_prior @ C_s.T)
    P = 0.5 * (P + P.T)
    return SmootherGains(C_s=C_s, P_smooth=P,
                         quantity_covariance=ssf.model.C_q @ P @ ssf.model.C_q.T)


def smooth_steady_state(ssf: SteadyStateFilter, run: FilterRun,
                        x_smooth_next: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Smoothed quantities of a run kept with states: (C_q x_s (..., n_q, N), x_s[0] (..., n)).

    x_s[k] = x+[k] + C_s (x_s[k+1] - x-[k+1]), backwards from x_s[N] =
    ``x_smooth_next`` (default ``run.x_next``: the record ends at N, so
    x_s[N-1] = x+[N-1]); x+ = x- + K e. Run as :func:`recursion` in reversed
    time with input u[k] = x+[k] - C_s x-[k+1].
    """
    C_s = smoother_gains(ssf).C_s
    C_q = ssf.model.C_q
    x_prior = run.x_prior
    assert x_prior is not None, "smoothing needs the priors: run with keep_states=True"
    x_post = x_prior + ssf.K @ run.innovations
    x_prior_next = np.concatenate([x_prior[..., 1:], run.x_next[..., None]], axis=-1)
    u = (x_post - C_s @ x_prior_next)[..., ::-1]
    start = run.x_next if x_smooth_next is None else x_smooth_next
    n = C_s.shape[0]
    out, x_first = recursion(np.hstack([C_s, np.eye(n)]), np.hstack([C_q @ C_s, C_q]), u, start)
    return out[..., ::-1], x_first


#: Samples per tile of the work array (:func:`_run_block`): its inputs copied in and outputs
#: copied out a cache-sized transpose at a time.
_TILE_SAMPLES = 64
#: Longest lifted step considered (:func:`lifted_steps`).
MAX_LIFTED_STEPS = 64


def lifted_steps(n: int, n_u: int, n_out: int) -> int:
    """The number m of samples one product advances (:func:`lifted`): the m that minimises the
    multiply-adds per sample of that product, ``(m n_out + n)(n + m n_u) / m`` (1 is the plain
    recursion, ``(n_out + n)(n + n_u)``); near ``sqrt(n^2 / (n_out n_u))``: 11 for the 32 states,
    2 channels and 2 readouts of a fleet batch, where it does 3.3 times fewer than one sample at
    a time (and in products large enough for BLAS to run near its peak)."""
    m = np.arange(1, MAX_LIFTED_STEPS + 1)
    return int(m[np.argmin((m * n_out + n) * (n + m * n_u) / m)])


def lifted(step: np.ndarray, readout: np.ndarray, m: int) -> np.ndarray:
    """The recursion's ``m`` samples as one matrix (m n_out + n, n + m n_u), for ``step`` = [A, B]
    and ``readout`` = [C, D]::

        [out[0]; ...; out[m-1]; x[m]] = L [x[0]; u[0]; ...; u[m-1]]
        out[j] = C A^j x[0] + sum_{l<j} C A^(j-1-l) B u[l] + D u[j],
        x[m] = A^m x[0] + sum_l A^(m-1-l) B u[l]

    (exact by superposition; m = 1 gives [readout; step])."""
    n = step.shape[0]
    A, B = step[:, :n], step[:, n:]
    C, D = readout[:, :n], readout[:, n:]
    n_out, n_u = C.shape[0], B.shape[1]
    L = np.zeros((m * n_out + n, n + m * n_u))
    power = np.eye(n)  # A^j
    impulse = [D]  # impulse[j] = C A^(j-1) B for j >= 1: out[l + j]'s share of u[l]
    for j in range(m):
        L[j * n_out:(j + 1) * n_out, :n] = C @ power
        if j < m - 1:
            impulse.append(C @ power @ B)
        power = A @ power
    for j in range(m):
        for k in range(j + 1):
            L[j * n_out:(j + 1) * n_out, n + k * n_u:n + (k + 1) * n_u] = impulse[j - k]
    L[m * n_out:, :n] = power
    reach = B
    for k in range(m - 1, -1, -1):  # x[m]'s share of u[k]: A^(m-1-k) B
        L[m * n_out:, n + k * n_u:n + (k + 1) * n_u] = reach
        reach = A @ reach
    return L


def _run_block(step: np.ndarray, readout: np.ndarray, y: np.ndarray, x0: np.ndarray,
               outputs: np.ndarray) -> np.ndarray:
    """Streams y (S, n_y, N) from x0 (S, n): fills ``outputs`` (S, n_out, N), returns the state
    at N (S, n).

    ``step`` = [A, B] (n, n + n_u), ``readout`` = [C, D] (n_out, n + n_u). Column
    s * chunks + c of the work array is chunk c of stream s (a chunk's length a
    multiple of m); one product advances m samples (:func:`lifted`, m from
    :func:`lifted_steps`). The work array holds a tile of lifted steps, reused
    from tile to tile (no array of the whole record's states): its step b holds
    ``w[b] = [out[b m - m .. b m - 1]; x[b m]; u[b m .. b m + m - 1]]``, so that
    the product ``w[b + 1][:m n_out + n] = L w[b][m n_out:]`` writes both the
    outputs of its m samples and the next state in place. The state at N, inside
    a lifted step of the last chunk, is carried there from that step's start one
    sample at a time.
    """
    n_streams, n_u, n_samples = y.shape
    n, n_out = step.shape[0], readout.shape[0]
    wanted = int(np.clip(BLOCK_COLUMNS // n_streams, 1, max(1, n_samples // MIN_CHUNK)))
    length = -(-n_samples // wanted)  # samples per chunk, for about ``wanted`` chunks
    m = min(lifted_steps(n, n_u, n_out), length)
    length = -(-length // m) * m
    chunks = -(-n_samples // length)  # every chunk holds samples
    full = (chunks - 1) * length  # samples in the chunks before the last
    k_next = n_samples - full  # local step of sample N in the last chunk
    A, B = step[:, :n], step[:, n:]
    n_lifted = length // m
    # the chunks before the last, sample c L + b m + j at [..., c, b, j] (views: a split axis)
    y_full = y[..., :full].reshape(n_streams, n_u, chunks - 1, n_lifted, m)
    out_full = outputs[..., :full].reshape(n_streams, n_out, chunks - 1, n_lifted, m)
    y_last, out_last = y[..., full:], outputs[..., full:]
    start = np.zeros((n, n_streams, chunks))
    start[:, :, 0] = x0.T
    if chunks > 1:
        krylov = np.empty((n, length, n_u))  # krylov[:, k] = A^(L-1-k) B
        power = B
        for k in range(length - 1, -1, -1):
            krylov[:, k] = power
            power = A @ power
        u_chunks = y_full.transpose(3, 4, 1, 0, 2).reshape(length * n_u, -1)
        x_end = (krylov.reshape(n, -1) @ u_chunks).reshape(n, n_streams, chunks - 1)
        A_L = np.linalg.matrix_power(A, length)
        for c in range(1, chunks):
            start[:, :, c] = A_L @ start[:, :, c - 1] + x_end[:, :, c - 1]
    L = lifted(step, readout, m)
    rows_out = m * n_out
    tile = max(1, _TILE_SAMPLES // m)
    w = np.empty((tile + 1, rows_out + n + m * n_u, n_streams * chunks))
    w[0, rows_out:rows_out + n] = start.reshape(n, -1)
    b_next = k_next // m  # the lifted step that sample N falls in
    for b0 in range(0, n_lifted, tile):
        nb = min(tile, n_lifted - b0)
        k0, k1 = b0 * m, (b0 + nb) * m
        valid = min(k1, k_next) - k0  # samples of the last chunk in this tile
        # u[b, j]: sample k0 + b m + j of each chunk
        u = w[:nb, rows_out + n:].reshape(nb, m, n_u, n_streams, chunks)
        u[..., :-1] = y_full[..., b0:b0 + nb, :].transpose(3, 4, 1, 0, 2)
        if valid == nb * m:
            last = y_last[..., k0:k1]
        else:  # past sample N: zeros
            last = np.zeros((n_streams, n_u, nb * m))
            last[..., :max(valid, 0)] = y_last[..., k0:k0 + max(valid, 0)]
        u[..., -1] = last.reshape(n_streams, n_u, nb, m).transpose(2, 3, 1, 0)
        for b in range(nb):  # [out[bm .. bm + m - 1]; x[bm + m]] = L [x[bm]; u[bm .. bm + m - 1]]
            np.matmul(L, w[b, rows_out:], out=w[b + 1, :rows_out + n])
        out = w[1:nb + 1, :rows_out].reshape(nb, m, n_out, n_streams, chunks)
        out_full[..., b0:b0 + nb, :] = out[..., :-1].transpose(3, 2, 4, 0, 1)
        if valid > 0:
            by_sample = out[..., -1].transpose(3, 2, 0, 1).reshape(n_streams, n_out, -1)
            out_last[..., k0:k0 + valid] = by_sample[..., :valid]
        if b0 <= b_next <= b0 + nb:
            x_state = w[b_next - b0, rows_out:rows_out + n].reshape(n, n_streams, chunks)
            x_next = x_state[:, :, -1].copy()
        w[0, rows_out:rows_out + n] = w[nb, rows_out:rows_out + n]
    for k in range(b_next * m, k_next):  # x[k + 1] = A x[k] + B u[k], to sample N
        x_next = A @ x_next + B @ y_last[..., k].T
    return x_next.T


@dataclass(frozen=True)
class ReferenceRun:
    """filterpy's time-varying filter over N samples: priors, posteriors, innovations, S_k (and
    RTS smoothing)."""

    x_prior: np.ndarray  #: (n, N)
    x_post: np.ndarray  #: (n, N)
    innovations: np.ndarray  #: (n_y, N)
    S: np.ndarray  #: (N, n_y, n_y)
    x_smooth: np.ndarray | None  #: (n, N) filterpy's rts_smoother, if asked for

    def estimates(self, model: FilterModel) -> np.ndarray:
        """Posterior quantities C_q x+, (n_q, N)."""
        return model.C_q @ self.x_post


def run_filterpy(model: FilterModel, y: np.ndarray, x0: np.ndarray | None = None,
                 P0: np.ndarray | None = None, smooth: bool = False) -> ReferenceRun:
    """The reference: filterpy.kalman.KalmanFilter, update then predict at each sample of ``y``
    (n_y, N).

    Starts from prior ``x0`` (n,) (default 0) and ``P0`` (n, n) (default: the
    state's stationary covariance, the exact prior of a stationary record).
    ``smooth``: also run filterpy's ``rts_smoother`` over the posteriors.
    """
    y = np.asarray(y, dtype=float)
    n, (n_y, n_samples) = model.n_states, y.shape
    kf = KalmanFilter(dim_x=n, dim_z=n_y)
    kf.F, kf.Q, kf.H, kf.R = (np.array(a) for a in (model.Phi, model.Q, model.H, model.R))
    kf.x = np.zeros((n, 1)) if x0 is None else np.asarray(x0, dtype=float).reshape(n, 1)
    kf.P = model.stationary_covariance() if P0 is None else np.array(P0, dtype=float)
    x_prior, x_post = np.empty((n, n_samples)), np.empty((n, n_samples))
    innovations, S = np.empty((n_y, n_samples)), np.empty((n_samples, n_y, n_y))
    P_post = np.empty((n_samples, n, n)) if smooth else None
    for k in range(n_samples):
        x_prior[:, k] = kf.x[:, 0]
        kf.update(y[:, k])
        x_post[:, k], innovations[:, k], S[k] = kf.x[:, 0], kf.y[:, 0], kf.S
        if P_post is not None:
            P_post[k] = kf.P
        kf.predict()
    x_smooth = kf.rts_smoother(x_post.T.copy(), P_post)[0].T if smooth else None
    return ReferenceRun(x_prior=x_prior, x_post=x_post, innovations=innovations, S=S,
                        x_smooth=x_smooth)
