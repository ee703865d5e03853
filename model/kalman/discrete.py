"""The filter's discrete-time model: the 7-DOF vehicle driven by the four wheels' ISO 8608 road.

State ``x = [x_v, xi]``: the 14 vehicle states ``[q, q']`` and the road's shaping
filter states (:mod:`model.kalman.road`: per axle a sum and a difference
track, 3 states each for waviness 2, 6 otherwise). In continuous time, at speed v::

    x_v' = A x_v + B u,   u = [z_r; dz_r] = [C_r; v C_r A_r] xi,   xi' = v A_r xi + B_r eta
    x'   = A_a x + G eta,   A_a = [[A, B C_u], [0, v A_r]],   G = [0; B_r]

with ``eta`` (4,) white of intensity ``v`` each (road.py). Every output of
:func:`model.system.state_space` is ``y = C x_v + D u``, in the augmented state
the row ``[C, D C_u]``: the road enters the outputs only through its states,
never as white noise, because the tracks have relative degree 2. The DTPS
reading ``g_p (z_r1 - z_u1)`` has the direct road term ``g_p C_r xi``; the
strut-top acceleration has none (its ``D`` row is 0: the road reaches the
body only through the wheel).

**Rear wheels.** They really roll over the front tracks a wheelbase later,
``z_r3(t) = z_r1(t - (l1 + l2) / v)``. The filter gives the rear axle its own
tracks of the same spectrum instead. A Pade approximant of the delay would
need an order well above ``2 f_max (l1 + l2) / v`` (about 25 at 60 km/h for a
50 Hz band) per track, a shift register of the delayed front road
``(l1 + l2) / (v dt)`` states (50 at 60 km/h and 200 Hz, 750 at 20 km/h and 1 kHz):
both far more states than the information is worth, since the front
sensors see the rear input only through the heavily damped pitch mode. The
filter then ignores what the front wheels told it about the rear road: it is
suboptimal, not inconsistent (NIS in its chi-square band on data from the
delayed road, tests), and it moves the tyre-stiffness estimate by under 1 %.

**Discretisation.** ``Phi = e^{A_a h}`` and the process noise
``Q = int_0^h e^{A_a s} G Qc G' e^{A_a' s} ds`` exactly, by Van Loan's method
(:func:`van_loan`). Sensor samples at the sensors' own rate are instantaneous,
``y[k] = H x[k] + v[k]``, with white ``v`` of variance ``d^2 fs / 2`` per channel
from the noise density ``d`` (units per sqrt(Hz)). Decimated data carry the
decimator's low-pass: the model is built at the source rate with the low-pass
as states and decimated itself (:func:`decimated`), so it is exact for them too.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg
from scipy import signal

from model.parameters import CORNERS, ParameterError, VehicleParameters
from model.roads import KMH_TO_MS
from model.system import N_STATES, STATES, state_space

from .road import RoadModel, road_block

#: Below this speed the model is built at it: the road barely moves under the wheels.
MIN_SPEED_KMH = 1.0

#: What the filter estimates by default (names of :data:`model.system.OUTPUTS`).
QUANTITIES: tuple[str, ...] = (
    tuple(f"tyre_deflection_{c}" for c in CORNERS)
    + tuple(f"suspension_travel_{c}" for c in CORNERS)
    + ("heave", "pitch", "roll")
    + tuple(f"body_acceleration_{c}" for c in CORNERS)
    + tuple(f"tyre_force_{c}" for c in CORNERS))


@dataclass(frozen=True)
class Sensors:
    """Which corners carry which node, and the sensors' white-noise densities.

    ``accelerometers``: corners with a strut-top accelerometer (reads ``ddz_s``
    above the corner, m/s^2); ``dtps``: corners with a dynamic tyre-pressure
    sensor (reads ``g_p (z_r - z_u)``, kPa). Noise densities in m/s^2/sqrt(Hz)
    and kPa/sqrt(Hz): at 200 Hz the defaults are 0.01 m/s^2 and 0.05 kPa RMS
    (0.17 mm of tyre deflection at 0.3 kPa/mm).
    """

    accelerometers: tuple[str, ...] = ("front_left",)
    dtps: tuple[str, ...] = ("front_left",)
    accelerometer_noise_ms2_rthz: float = 1e-3
    dtps_noise_kpa_rthz: float = 5e-3

    def __post_init__(self) -> None:
        for field_name in ("accelerometers", "dtps"):
            for corner in getattr(self, field_name):
                if corner not in CORNERS:
                    raise ParameterError(field_name, f"unknown corner {corner!r}; "
                                                     f"known: {', '.join(CORNERS)}")
        if not (self.accelerometers or self.dtps):
            raise ParameterError("sensors", "a vehicle needs at least one sensor")
        for field_name in ("accelerometer_noise_ms2_rthz", "dtps_noise_kpa_rthz"):
            value = getattr(self, field_name)
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(field_name, f"must be a finite positive number, got {value!r}")

    @property
    def measurements(self) -> tuple[str, ...]:
        """Output names of the measured channels, the row order of ``y``."""
        return (tuple(f"body_acceleration_{c}" for c in self.accelerometers)
                + tuple(f"dtps_pressure_{c}" for c in self.dtps))

    def noise_density(self) -> np.ndarray:
        """One-sided noise density d of each channel, (n_y,) units per sqrt(Hz)."""
        return np.array([self.accelerometer_noise_ms2_rthz] * len(self.accelerometers)
                        + [self.dtps_noise_kpa_rthz] * len(self.dtps))

    def noise_std(self, fs_hz: float) -> np.ndarray:
        """Per-sample noise std of each channel sampled at ``fs_hz``: sigma = d sqrt(fs / 2),
        (n_y,)."""
        return self.noise_density() * np.sqrt(fs_hz / 2.0)


@dataclass(frozen=True)
class AntiAlias:
    """The decimator's low-pass: a digital Butterworth of ``order`` at ``cutoff_hz`` run at
    ``source_fs_hz``.

    :func:`model.kalman.resample.decimate` filters the stream with it and keeps
    every ``factor``-th output, one source sample late (the strictly causal
    ``G(z) = z^-1 H(z)``, so the kept sample is a function of the filter's state).
    The filter model carries the same G as states on each channel.
    """

    source_fs_hz: float
    factor: int
    cutoff_hz: float
    order: int = 2

    def __post_init__(self) -> None:
        if not (np.isfinite(self.source_fs_hz) and self.source_fs_hz > 0):
            raise ParameterError("source_fs_hz",
                                 f"must be a finite positive number, got {self.source_fs_hz!r}")
        if not (isinstance(self.factor, int) and self.factor >= 2):
            raise ParameterError("factor", f"must be an integer >= 2, got {self.factor!r}")
        if not (np.isfinite(self.cutoff_hz) and 0 < self.cutoff_hz < 0.5 * self.source_fs_hz):
            raise ParameterError("cutoff_hz", f"must lie in (0, {0.5 * self.source_fs_hz}), "
                                              f"got {self.cutoff_hz!r}")

    @property
    def fs_hz(self) -> float:
        """The decimated rate, source_fs / factor."""
        return self.source_fs_hz / self.factor

    def ba(self) -> tuple[np.ndarray, np.ndarray]:
        """H(z) = b(z) / a(z): scipy.signal.butter at the source rate (bilinear, prewarped)."""
        return signal.butter(self.order, self.cutoff_hz, fs=self.source_fs_hz)

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C) of G(z) = z^-1 H(z) for one channel: states [s_H; o],
        o[j+1] = C_H s_H + D_H u."""
        A_h, B_h, C_h, D_h = signal.tf2ss(*self.ba())
        m = A_h.shape[0]
        A = np.zeros((m + 1, m + 1))
        A[:m, :m], A[m, :m] = A_h, C_h[0]
        C = np.zeros((1, m + 1))
        C[0, m] = 1.0
        return A, np.vstack([B_h, D_h]), C


@dataclass(frozen=True)
class AugmentedSystem:
    """Continuous vehicle and road, ``x' = A x + G eta`` (eta white, two-sided intensity ``Qc``).

    ``C`` (n_out, n): every output of model.system.OUTPUTS as a function of the state.
    """

    A: np.ndarray
    G: np.ndarray
    Qc: np.ndarray
    C: np.ndarray
    states: tuple[str, ...]
    outputs: tuple[str, ...]


def augmented_system(params: VehicleParameters, road: RoadModel,
                     speed_kmh: float) -> AugmentedSystem:
    """The vehicle driven by the four wheels' road at ``speed_kmh`` (module docstring)."""
    v_ms = max(speed_kmh, MIN_SPEED_KMH) * KMH_TO_MS
    vehicle = state_space(params)
    block = road_block(road)
    C_u = np.vstack([block.C, v_ms * block.C @ block.A]) if vehicle.has_rate_inputs else block.C
    A = scipy.linalg.block_diag(vehicle.A, v_ms * block.A)
    A[:N_STATES, N_STATES:] = vehicle.B @ C_u
    G = np.vstack([np.zeros((N_STATES, 4)), block.B])
    C = np.hstack([vehicle.C, vehicle.D @ C_u])
    states = STATES + block.states
    return AugmentedSystem(A=A, G=G, Qc=v_ms * np.eye(4), C=C, states=states,
                           outputs=vehicle.outputs)


def van_loan(A: np.ndarray, W: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of ``x' = A x + w``, ``E w w' = W delta``: (Phi, Q).

    expm([[-A, W], [0, A']] h) = [[., Phi^-1 Q], [0, Phi']]  (Van Loan 1978), so
    Phi = (lower-right block)' and Q = Phi (upper-right block), symmetrised.
    ``A``, ``W`` (n, n); ``dt_s`` the step h.
    """
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, W, A.T
    E = scipy.linalg.expm(M * dt_s)
    Phi = E[n:, n:].T
    Q = Phi @ E[:n, n:]
    return Phi, 0.5 * (Q + Q.T)


@dataclass(frozen=True, eq=False)
class FilterModel:
    """``x[k+1] = Phi x[k] + w[k]``, ``y[k] = H x[k] + v[k]``, w ~ N(0, Q), v ~ N(0, R).

    ``C_q`` (n_q, n) maps the state to the estimated ``quantities`` (output
    names, units of model.system.OUTPUT_UNITS). Arrays are read-only (models are cached).
    """

    Phi: np.ndarray  #: (n, n)
    Q: np.ndarray  #: (n, n)
    H: np.ndarray  #: (n_y, n)
    R: np.ndarray  #: (n_y, n_y) diagonal
    C_q: np.ndarray  #: (n_q, n)
    states: tuple[str, ...]
    measurements: tuple[str, ...]
    quantities: tuple[str, ...]
    fs_hz: float
    speed_kmh: float
    anti_alias: AntiAlias | None
    params: VehicleParameters
    sensors: Sensors
    road: RoadModel

    @property
    def n_states(self) -> int:
        return self.Phi.shape[0]

    def stationary_covariance(self) -> np.ndarray:
        """P solving P = Phi P Phi' + Q (the state's stationary covariance), (n, n)."""
        return scipy.linalg.solve_discrete_lyapunov(self.Phi, self.Q)


#: White noise left on a decimated sample, as a share of the per-sample variance at the decimated
#: rate (the sensor noise itself runs through the low-pass states; R must be positive definite).
RESIDUAL_NOISE_SHARE = 1e-4


def decimated(Phi: np.ndarray, Q: np.ndarray, H: np.ndarray, noise_var: np.ndarray,
              anti_alias: AntiAlias) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The model at the source rate seen through the decimator: (Phi_q, Q_q, H_q) at the
    decimated rate.

    Source-rate state [x; s] with the low-pass G fed by each channel y = H x + v
    (v white, variances ``noise_var``)::

        [x; s][j+1] = A [x; s][j] + w,  A = [[Phi, 0], [B_G H, A_G]],
        Q_a = diag(Q, B_G diag(noise_var) B_G')

    kept every q-th sample: Phi_q = A^q, Q_q = sum_{i<q} A^i Q_a A^i', H_q = [0, C_G].
    """
    A_g, B_g, C_g = anti_alias.state_space()
    eye_y = np.eye(H.shape[0])
    A_G, B_G, C_G = np.kron(eye_y, A_g), np.kron(eye_y, B_g), np.kron(eye_y, C_g)
    n = Phi.shape[0]
    A = np.block([[Phi, np.zeros((n, A_G.shape[0]))], [B_G @ H, A_G]])
    Q_a = scipy.linalg.block_diag(Q, B_G @ np.diag(noise_var) @ B_G.T)
    Phi_q, Q_q = np.eye(A.shape[0]), np.zeros_like(A)
    for _ in range(anti_alias.factor):  # Q <- A Q A' + Q_a, Phi <- A Phi
        Q_q = A @ Q_q @ A.T + Q_a
        Phi_q = A @ Phi_q
    return Phi_q, 0.5 * (Q_q + Q_q.T), np.hstack([np.zeros((H.shape[0], n)), C_G])


@lru_cache(maxsize=512)
def filter_model(params: VehicleParameters, sensors: Sensors = Sensors(),
                 road: RoadModel = RoadModel(), fs_hz: float = 200.0, speed_kmh: float = 60.0,
                 anti_alias: AntiAlias | None = None,
                 quantities: tuple[str, ...] = QUANTITIES) -> FilterModel:
    """The discrete model of ``params`` with ``sensors`` on ``road`` at ``fs_hz`` and ``speed_kmh``.

    ``anti_alias``: the decimator the data went through to reach ``fs_hz`` (from
    :func:`model.kalman.resample.decimate`; the model is then built at its source
    rate and decimated exactly, :func:`decimated`), or None for data at the
    sensors' own rate (R = diag(d^2 fs / 2)). Cached: the same arguments return
    the same (read-only) model.
    """
    if not (np.isfinite(fs_hz) and fs_hz > 0):
        raise ParameterError("fs_hz", f"must be a finite positive number, got {fs_hz!r}")
    if not (np.isfinite(speed_kmh) and speed_kmh >= 0):
        raise ParameterError("speed_kmh", f"must be a finite number >= 0, got {speed_kmh!r}")
    if anti_alias is not None and not np.isclose(anti_alias.fs_hz, fs_hz):
        raise ParameterError("anti_alias",
                             f"decimates to {anti_alias.fs_hz} Hz, not to fs_hz = {fs_hz}")
    system = augmented_system(params, road, speed_kmh)
    rows = {name: i for i, name in enumerate(system.outputs)}
    for name in quantities:
        if name not in rows:
            raise ParameterError("quantities", f"unknown output {name!r}")
    H = system.C[[rows[m] for m in sensors.measurements]]
    C_q = system.C[[rows[q] for q in quantities]]
    states = system.states
    W = system.G @ system.Qc @ system.G.T
    if anti_alias is None:
        Phi, Q = van_loan(system.A, W, 1.0 / fs_hz)
        R = np.diag(sensors.noise_std(fs_hz) ** 2)
    else:
        Phi, Q = van_loan(system.A, W, 1.0 / anti_alias.source_fs_hz)
        Phi, Q, H = decimated(Phi, Q, H, sensors.noise_std(anti_alias.source_fs_hz) ** 2,
                              anti_alias)
        n_g = (Phi.shape[0] - C_q.shape[1]) // H.shape[0]
        C_q = np.hstack([C_q, np.zeros((C_q.shape[0], Phi.shape[0] - C_q.shape[1]))])
        states += tuple(f"anti_alias_{m}_{j}" for m in sensors.measurements for j in range(n_g))
        R = np.diag(RESIDUAL_NOISE_SHARE * sensors.noise_std(fs_hz) ** 2)
    for a in (Phi, Q, H, R, C_q):
        a.setflags(write=False)
    return FilterModel(Phi=Phi, Q=Q, H=H, R=R, C_q=C_q, states=states,
                       measurements=sensors.measurements, quantities=tuple(quantities),
                       fs_hz=float(fs_hz), speed_kmh=float(speed_kmh),
                       anti_alias=anti_alias, params=params, sensors=sensors, road=road)
