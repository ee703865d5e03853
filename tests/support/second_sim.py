"""A second, independently written 7-DOF ride simulator for the test suite.

Written from ``/work/shared/spec/vehicle-model.md`` alone (no code of ``model/``,
``detectors/`` or ``app/`` was read or used), so that the fault detectors, which were
developed on the project's own simulator, can be tested on data they have never seen.

Physics (spec section 2), all motions small deviations about static equilibrium,
positive upwards, corners 0..3 = front left, front right, rear left, rear right
(the spec's 1..4)::

    body above corner i:  z_si = z_s + x_i theta + y_i phi
        x_i = (l1, l1, -l2, -l2),  y_i = (w_f/2, -w_f/2, w_r/2, -w_r/2)
    suspension stroke:    s_i = z_si - z_ui          (> 0: extension / rebound)
    suspension force on the body (upwards):
        F_si = -k_i s_i - c_i(ds_i) ds_i + F_bump,i(s_i)
    tyre force on the wheel (upwards, dynamic part):
        F_ti = k_ti (z_ri - z_ui) + c_ti (dz_ri - dz_ui)   [>= -F_ti,static with lift-off]
    body:   M_b [ddz_s, ddtheta, ddphi] = sum_i [1, x_i, y_i] F_si
            M_b = diag(m_s, I_p, I_r) + payload terms (see :class:`VehicleConfig`)
    wheels: m_ui ddz_ui = F_ti - F_si

Integration: classical fixed-step RK4 (default 2 kHz), vectorised over a batch of vehicles:
the state is ``(n_vehicles, 2, 7)`` = [q, dq] with q = [z_s, theta, phi, z_u1..z_u4]; one
Python loop over time steps serves the whole batch. Parameters (faults, payload) are piecewise
constant over blocks of ``block_s`` (default 0.1 s). Output comes in time chunks from a carried
state (:class:`BatchSimulator.run`, :func:`simulate_batch`), so long drives never sit in memory
at the integration rate.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property

import numpy as np
from scipy import signal

# --- constants and state layout ------------------------------------------------------------

GRAVITY_M_S2 = 9.81
ATMOSPHERE_KPA = 101.0
CORNER_NAMES = ("front_left", "front_right", "rear_left", "rear_right")
FRONT_LEFT, FRONT_RIGHT, REAR_LEFT, REAR_RIGHT = range(4)
N_CORNERS = 4
N_COORDINATES = 7  # z_s, theta, phi, z_u1..z_u4
N_STATES = 2 * N_COORDINATES
HEAVE, PITCH, ROLL = 0, 1, 2
BODY = slice(0, 3)  # body coordinates within q
WHEELS = slice(3, 7)  # wheel coordinates within q
POS, VEL = 0, 1  # first state axis: displacements q, velocities dq
LEFT, RIGHT = 0, 1  # road tracks
CORNER_TRACK = (LEFT, RIGHT, LEFT, RIGHT)  # the track each corner runs on
REAR_CORNERS = (REAR_LEFT, REAR_RIGHT)

#: ISO 8608 displacement PSD at n0 = 0.1 cycles/m: the geometric means of classes A-D
#: (class bounds 0-32, 32-128, 128-512, 512-2048 x 1e-6 m^3); E-H continue by factors of 4.
ISO_8608_GD_N0_M3 = {"A": 16e-6, "B": 64e-6, "C": 256e-6, "D": 1024e-6,
                     "E": 4096e-6, "F": 16384e-6, "G": 65536e-6, "H": 262144e-6}
ISO_8608_N0_CPM = 0.1

FAULT_KINDS = ("tyre_pressure", "damper", "spring")
KERNEL_SHAPES = ("rectangular", "triangular", "hann")


def corner_index(corner: int | str) -> int:
    """0..3 for a corner name of :data:`CORNER_NAMES` or an index."""
    if isinstance(corner, str):
        return CORNER_NAMES.index(corner)
    if not 0 <= corner < N_CORNERS:
        raise ValueError(f"corner index {corner} not in 0..3")
    return int(corner)


# --- vehicle parameters --------------------------------------------------------------------

Quad = tuple[float, float, float, float]


@dataclass(frozen=True)
class CarParameters:
    """Physical constants (spec section 3 defaults). Per-corner values are 4-tuples FL, FR, RL, RR.

    Static loads follow the lever rule with equal left/right shares (the springs are taken as
    preloaded to level ride height, so the static loads do not depend on k):
    sprung load per front corner ``F_f = g m_s l2 / (2 L)``, rear ``F_r = g m_s l1 / (2 L)``,
    ``L = l1 + l2``; static tyre load = sprung corner load + ``m_u g``.
    """

    m_s_kg: float = 1290.0
    I_p_kg_m2: float = 6430.0
    I_r_kg_m2: float = 5340.0
    l1_m: float = 2.13
    l2_m: float = 2.0
    w_f_m: float = 1.74
    w_r_m: float = 1.70
    m_u_kg: Quad = (90.0, 90.0, 85.0, 85.0)
    k_n_per_m: Quad = (36297.0, 36297.0, 19620.0, 19620.0)
    c_ns_per_m: Quad = (3924.0, 3924.0, 2943.0, 2943.0)
    k_t_n_per_m: Quad = (182470.0, 182470.0, 182470.0, 182470.0)
    c_t_ns_per_m: Quad = (0.0, 0.0, 0.0, 0.0)
    tyre_pressure_kpa: float = 230.0  #: nominal gauge pressure p0
    carcass_share: float = 0.3  #: alpha in k_t(p) = k_t0 (alpha + (1 - alpha) p / p0)
    dtps_gain_kpa_per_mm: float = 0.3  #: g_p at nominal pressure

    @property
    def wheelbase_m(self) -> float:
        return self.l1_m + self.l2_m

    @property
    def corner_x_m(self) -> np.ndarray:
        """Longitudinal position of each corner from the CG, forward positive."""
        return np.array([self.l1_m, self.l1_m, -self.l2_m, -self.l2_m])

    @property
    def corner_y_m(self) -> np.ndarray:
        """Lateral position of each corner from the CG, left positive (roll sign of the spec)."""
        return np.array([self.w_f_m, -self.w_f_m, self.w_r_m, -self.w_r_m]) / 2.0

    def static_sprung_load_n(self, payload_kg: float = 0.0,
                             payload_x_m: float = 0.0) -> np.ndarray:
        """Static suspension force per corner (N): lever rule, equal left/right shares.

        ``F_front = g (m_s l2 + m_p (l2 + x_p)) / (2 L)``, ``F_rear = g (m_s l1 + m_p (l1 - x_p))
        / (2 L)`` with the payload ``m_p`` at ``x_p`` (forward of the CG positive).
        """
        wheelbase = self.wheelbase_m
        front = GRAVITY_M_S2 * (self.m_s_kg * self.l2_m
                                + payload_kg * (self.l2_m + payload_x_m)) / (2 * wheelbase)
        rear = GRAVITY_M_S2 * (self.m_s_kg * self.l1_m
                               + payload_kg * (self.l1_m - payload_x_m)) / (2 * wheelbase)
        return np.array([front, front, rear, rear])

    def static_tyre_load_n(self, payload_kg: float = 0.0, payload_x_m: float = 0.0) -> np.ndarray:
        """Static tyre force per corner: sprung corner load + m_u g."""
        return (self.static_sprung_load_n(payload_kg, payload_x_m)
                + GRAVITY_M_S2 * np.asarray(self.m_u_kg))

    def static_tyre_deflection_m(self) -> np.ndarray:
        """Static tyre load over k_t (no payload)."""
        return self.static_tyre_load_n() / np.asarray(self.k_t_n_per_m)

    def wheel_hop_hz(self) -> np.ndarray:
        """Undamped hop frequency of each wheel on a fixed body: sqrt((k + k_t) / m_u) / (2 pi)."""
        return np.sqrt((np.asarray(self.k_n_per_m) + np.asarray(self.k_t_n_per_m))
                       / np.asarray(self.m_u_kg)) / (2 * np.pi)

    def with_corner_offsets(self, rng: np.random.Generator, max_pct: float) -> CarParameters:
        """Each per-corner k, c, k_t, c_t, m_u times its own factor, uniform in 1 +- max_pct/100."""
        if not 0 <= max_pct < 100:
            raise ValueError("max_pct must be in [0, 100)")
        if max_pct == 0:
            return self
        names = ("m_u_kg", "k_n_per_m", "c_ns_per_m", "k_t_n_per_m", "c_t_ns_per_m")
        factors = 1.0 + rng.uniform(-max_pct, max_pct, (len(names), N_CORNERS)) / 100.0
        return replace(self, **{name: tuple(float(v) for v in np.asarray(getattr(self, name)) * f)
                                for name, f in zip(names, factors)})


# --- faults and nonlinear options ----------------------------------------------------------

@dataclass(frozen=True)
class Fault:
    """One fault at one corner from ``onset_s``: a step, or a linear ramp over ``ramp_s``.

    * ``tyre_pressure``: gauge pressure ``p = p0 (1 - P/100)``, ``k_t = k_t0 (alpha + (1 - alpha)
      p / p0)``; the DTPS gain follows the absolute pressure ``(p + 101 kPa) / (p0 + 101 kPa)``.
    * ``damper``: ``c`` scaled by ``1 - D/100`` (both rebound and compression).
    * ``spring``: ``k`` scaled by ``1 - S/100``.
    With a ramp the size grows linearly from 0 at ``onset_s`` to ``size_pct`` at
    ``onset_s + ramp_s`` (a slow leak).
    """

    kind: str = "tyre_pressure"
    corner: int | str = "front_left"
    size_pct: float = 20.0
    onset_s: float = 0.0
    ramp_s: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise ValueError(f"fault kind {self.kind!r} not in {FAULT_KINDS}")
        corner_index(self.corner)
        if not 0 <= self.size_pct < 100 or self.ramp_s < 0 or self.onset_s < 0:
            raise ValueError("need 0 <= size_pct < 100, onset_s >= 0, ramp_s >= 0")

    def size_at(self, t_s: float) -> float:
        """The fault size (percent) active at time ``t_s``."""
        if t_s < self.onset_s:
            return 0.0
        if self.ramp_s == 0:
            return self.size_pct
        return self.size_pct * min(1.0, (t_s - self.onset_s) / self.ramp_s)


@dataclass(frozen=True)
class NonlinearOptions:
    """Optional nonlinearities (defaults: the linear model).

    * asymmetric damper: ``c_rebound = r c_compression`` with the mean kept,
      ``c_compression = 2 c / (1 + r)``, ``c_rebound = 2 r c / (1 + r)``; rebound = extension
      (``ds > 0``).
    * bump stops: ``F_bump = k_b max(0, -s - d_c) - k_b max(0, s - d_r)`` (compression
      clearance ``d_c``, rebound clearance ``d_r``; None = no stop on that side).
    * tyre lift-off: total tyre force ``F_t,static + F_t >= 0`` (the tyre cannot pull).
    """

    damper_ratio: float = 1.0
    bump_stop_clearance_m: float | None = None
    rebound_stop_clearance_m: float | None = None
    bump_stop_stiffness_n_per_m: float = 5.0e5
    tyre_lift_off: bool = False

    def __post_init__(self) -> None:
        if self.damper_ratio <= 0:
            raise ValueError("damper_ratio must be positive")

    def damper_coefficients(self, c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(c_compression, c_rebound) with mean c: 2c/(1+r) and 2rc/(1+r)."""
        ratio = self.damper_ratio
        return 2 * c / (1 + ratio), 2 * ratio * c / (1 + ratio)


def damper_force_n(stroke_rate_m_s, c_compression, c_rebound):
    """Damper force on the body: ``-c(ds) ds`` with ``c = c_rebound`` if ``ds > 0`` else c_comp."""
    stroke_rate_m_s = np.asarray(stroke_rate_m_s)
    return -np.where(stroke_rate_m_s > 0, c_rebound, c_compression) * stroke_rate_m_s


# --- roads ---------------------------------------------------------------------------------

def iso8608_psd_m3(n_cpm, gd_n0_m3: float, waviness: float, n_min_cpm: float = 0.0):
    """One-sided displacement PSD ``G_d(n) = G_d(n0) (n / n0)^-w`` (m^3), flat below n_min."""
    n = np.maximum(np.asarray(n_cpm, dtype=float), n_min_cpm)
    with np.errstate(divide="ignore"):
        return gd_n0_m3 * (n / ISO_8608_N0_CPM) ** (-waviness)


def track_coherence(n_cpm, coherence: float, corner_cpm: float = math.inf):
    """Left/right magnitude-squared coherence model ``gamma^2(n) = g0 / (1 + (n / n_c)^2)``.

    ``g0`` = ``coherence`` (long waves); ``n_c`` = ``corner_cpm`` (inf: the same at all n).
    Short waves decorrelate first, as measured on real roads. Realised by mixing two white
    noises: ``Z_L = H W_1``, ``Z_R = H (rho W_1 + sqrt(1 - rho^2) W_2)``, ``rho = sqrt(gamma^2)``.
    """
    n = np.asarray(n_cpm, dtype=float)
    if math.isinf(corner_cpm):
        return np.full_like(n, coherence)
    return coherence / (1.0 + (n / corner_cpm) ** 2)


@dataclass(frozen=True)
class RoadSegment:
    """A stretch of road of one ISO 8608 class (or an explicit ``gd_n0_m3``) and waviness."""

    length_m: float = math.inf
    iso_class: str = "B"
    waviness: float = 2.0
    gd_n0_m3: float | None = None

    @property
    def psd_level_m3(self) -> float:
        return self.gd_n0_m3 if self.gd_n0_m3 is not None else ISO_8608_GD_N0_M3[self.iso_class]


@dataclass(frozen=True)
class Envelopment:
    """Tyre envelopment: the tyre sees the road averaged over ``contact_length_m`` by a kernel.

    Kernel on the grid offsets ``u = j dx``, ``|j| <= m``, ``m = round(l / (2 dx))``:
    rectangular ``1``; triangular ``1 - |u| / ((m + 1) dx)``; hann (half-cosine)
    ``cos^2(pi u / (2 (m + 1) dx))``; normalised to unit sum (unit static gain).
    """

    shape: str = "hann"
    contact_length_m: float = 0.2

    def __post_init__(self) -> None:
        if self.shape not in KERNEL_SHAPES:
            raise ValueError(f"kernel shape {self.shape!r} not in {KERNEL_SHAPES}")

    def kernel(self, spacing_m: float) -> np.ndarray:
        half = int(round(self.contact_length_m / (2 * spacing_m)))
        offsets = np.arange(-half, half + 1, dtype=float)
        span = half + 1.0
        if self.shape == "rectangular":
            weights = np.ones_like(offsets)
        elif self.shape == "triangular":
            weights = 1.0 - np.abs(offsets) / span
        else:
            weights = np.cos(np.pi * offsets / (2 * span)) ** 2
        return weights / weights.sum()


@dataclass(frozen=True)
class RoadConfig:
    """A random road: ISO 8608 segments + potholes and joints, seen through the tyre.

    Grid spacing 0.02 m: at least 5 samples over the shortest contact length (0.1 m), a grid
    Nyquist of 25 cycles/m (9x the ISO 8608 upper band edge 2.83 cycles/m, far above the
    contact filter's cut-off), and at 130 km/h still one grid point per integration step at 2 kHz.

    Random part: white noise through a zero-phase FIR shaping filter designed by frequency
    sampling, ``|H(n)| = sqrt(G_d(n) / (2 dx))`` (one-sided PSD of unit white noise on the grid
    is ``2 dx``), streamed along the distance. The PSD is held flat below ``n_min_cpm``.
    Class changes blend the outputs of both segments' filters (same noise) with raised-cosine
    weights over ``transition_m`` centred on the join, so the road stays continuous.

    Potholes: Poisson in distance (``potholes_per_km``), one track chosen at random, a negative
    haversine ``-d/2 (1 - cos(2 pi u / l))`` with depth d in ``event_depth_m`` and length l in
    ``pothole_length_m``. Joints (``joints_per_km``): full width, a rectangular dip of depth d
    (step down and return) over ``joint_length_m``. Events are added before the envelopment.
    """

    segments: tuple[RoadSegment, ...] = (RoadSegment(),)
    coherence: float = 0.0
    coherence_corner_cpm: float = math.inf
    spacing_m: float = 0.02
    n_min_cpm: float = 0.01
    transition_m: float = 20.0
    envelopment: Envelopment | None = None
    potholes_per_km: float = 0.0
    joints_per_km: float = 0.0
    event_depth_m: tuple[float, float] = (0.015, 0.040)
    pothole_length_m: tuple[float, float] = (0.3, 1.0)
    joint_length_m: tuple[float, float] = (0.05, 0.2)

    def __post_init__(self) -> None:
        if not 0 <= self.coherence < 1:
            raise ValueError("coherence must be in [0, 1)")
        if not self.segments:
            raise ValueError("a road needs at least one segment")

    @property
    def segment_starts_m(self) -> np.ndarray:
        """Start distance of each segment (the first starts at -inf, the road's beginning)."""
        lengths = np.array([s.length_m for s in self.segments[:-1]], dtype=float)
        return np.concatenate([[-math.inf], np.cumsum(lengths)])


_ROAD_BLOCK_SAMPLES = 1 << 16  # raw road generated 1311 m at a time
_ROAD_BLOCKS = 10  # parameter blocks whose road inputs are computed together


def _smooth_step(u: np.ndarray) -> np.ndarray:
    """0 for u <= -1/2, 1 for u >= 1/2, (1 + sin(pi u)) / 2 between."""
    return 0.5 * (1.0 + np.sin(np.pi * np.clip(u, -0.5, 0.5)))


class RoadStream:
    """Left/right tracks of one road on the grid ``x_k = x_origin + k dx``, streamed forward.

    Raw tracks (random + events) are generated in blocks of 2^16 samples and dropped once the
    rear axle has passed; :meth:`sample` returns the enveloped tracks and their slopes at any
    distances ahead of the last released point.
    """

    def __init__(self, config: RoadConfig, rng: np.random.Generator, x_origin_m: float):
        self.config = config
        self._rng = rng
        self._x_origin_m = x_origin_m
        self._dx = config.spacing_m
        self._fir_taps = 1 << int(math.ceil(math.log2(6.0 / (config.n_min_cpm * self._dx))))
        self._noise_tail = rng.standard_normal((2, self._fir_taps - 1))
        self._kernel = (config.envelopment.kernel(self._dx) if config.envelopment
                        else np.ones(1))
        self._half_kernel = self._kernel.size // 2
        self._filters: dict[int, np.ndarray] = {}
        self._raw = np.zeros((2, 0))
        self._raw_start = 0  # grid index of self._raw[:, 0]
        self._pending_events: list[tuple[float, float, tuple[int, ...], str, float]] = []

    @property
    def x_origin_m(self) -> float:
        return self._x_origin_m

    def shaping_filters(self, segment_index: int) -> np.ndarray:
        """(3, taps) FIR filters: left from W1; right = common part from W1 + own part from W2."""
        if segment_index not in self._filters:
            seg, cfg = self.config.segments[segment_index], self.config
            n_cpm = np.fft.rfftfreq(self._fir_taps, self._dx)
            amplitude = np.sqrt(iso8608_psd_m3(n_cpm, seg.psd_level_m3, seg.waviness,
                                               cfg.n_min_cpm) / (2 * self._dx))
            rho = np.sqrt(track_coherence(n_cpm, cfg.coherence, cfg.coherence_corner_cpm))
            taper = signal.windows.tukey(self._fir_taps, 0.25)
            shapes = (amplitude, amplitude * rho, amplitude * np.sqrt(1.0 - rho ** 2))
            self._filters[segment_index] = np.stack(
                [np.fft.fftshift(np.fft.irfft(s, self._fir_taps)) * taper for s in shapes])
        return self._filters[segment_index]

    def _events(self, x_start: float, x_end: float) -> None:
        """Draw the potholes and joints starting in [x_start, x_end) into the pending list."""
        cfg, rng, length_km = self.config, self._rng, (x_end - x_start) / 1000.0
        for kind, per_km, lengths in (("pothole", cfg.potholes_per_km, cfg.pothole_length_m),
                                      ("joint", cfg.joints_per_km, cfg.joint_length_m)):
            for _ in range(rng.poisson(per_km * length_km) if per_km > 0 else 0):
                x0 = rng.uniform(x_start, x_end)
                tracks = (int(rng.integers(2)),) if kind == "pothole" else (LEFT, RIGHT)
                self._pending_events.append(
                    (x0, x0 + rng.uniform(*lengths), tracks, kind, rng.uniform(*cfg.event_depth_m)))

    def _generate_block(self) -> None:
        cfg, taps, count = self.config, self._fir_taps, _ROAD_BLOCK_SAMPLES
        first = self._raw_start + self._raw.shape[1]
        x = self._x_origin_m + self._dx * np.arange(first, first + count)
        noise = self._rng.standard_normal((2, count))
        extended = np.concatenate([self._noise_tail, noise], axis=1)
        self._noise_tail = extended[:, -(taps - 1):]
        block = np.zeros((2, count))
        starts = cfg.segment_starts_m
        ends = np.concatenate([starts[1:], [math.inf]])
        for index, (start, end) in enumerate(zip(starts, ends)):
            weight = (_smooth_step((x - start) / cfg.transition_m)
                      - _smooth_step((x - end) / cfg.transition_m))
            if not weight.any():
                continue
            left, common, own = self.shaping_filters(index)
            conv = [signal.fftconvolve(extended[track], h, mode="valid")
                    for track, h in ((LEFT, left), (LEFT, common), (RIGHT, own))]
            block[LEFT] += weight * conv[0]
            block[RIGHT] += weight * (conv[1] + conv[2])
        self._events(x[0], x[-1] + self._dx)
        x_last = x[-1]
        still_pending = []
        for event in self._pending_events:
            x0, x1, tracks, kind, depth = event
            inside = (x >= x0) & (x <= x1)
            if inside.any():
                u = (x[inside] - x0) / (x1 - x0)
                shape = (-0.5 * depth * (1 - np.cos(2 * np.pi * u)) if kind == "pothole"
                         else np.full(u.shape, -depth))
                for track in tracks:
                    block[track, inside] += shape
            if x1 > x_last:
                still_pending.append(event)
        self._pending_events = still_pending
        self._raw = np.concatenate([self._raw, block], axis=1)

    def raw(self, i0: int, i1: int) -> np.ndarray:
        """Raw tracks (2, i1 - i0) on grid indices [i0, i1) (i0 not yet released)."""
        if i0 < self._raw_start:
            raise ValueError("road samples already released")
        while self._raw_start + self._raw.shape[1] < i1:
            self._generate_block()
        return self._raw[:, i0 - self._raw_start:i1 - self._raw_start]

    def enveloped(self, i0: int, i1: int) -> np.ndarray:
        """What the tyre sees (2, i1 - i0): raw tracks convolved with the contact kernel."""
        half = self._half_kernel
        raw = self.raw(i0 - half, i1 + half)
        if half == 0:
            return raw.copy()
        return np.stack([np.convolve(raw[t], self._kernel, mode="valid") for t in (LEFT, RIGHT)])

    def sample(self, x_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Enveloped tracks (2, len(x)) and their slopes dz/dx at ``x_m`` (linear interpolation)."""
        position = (np.asarray(x_m, dtype=float) - self._x_origin_m) / self._dx
        i0 = int(np.floor(position.min()))
        i1 = int(np.floor(position.max())) + 2
        track = self.enveloped(i0, i1)
        floor = np.floor(position)
        index = floor.astype(int) - i0
        frac = position - floor
        here = track[:, index]
        slope = (track[:, index + 1] - here) / self._dx
        return here + frac * slope * self._dx, slope

    def release_before(self, i: int) -> None:
        """Forget raw samples below grid index ``i - half kernel``."""
        drop = i - self._half_kernel - self._raw_start
        if drop > 0:
            self._raw = self._raw[:, drop:]
            self._raw_start += drop

    def grid_index(self, x_m: float) -> int:
        return int(np.floor((x_m - self._x_origin_m) / self._dx))


def synthesize_road(config: RoadConfig, length_m: float, seed: int = 0,
                    enveloped: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """x (k,) from 0 and the (2, k) left/right tracks over ``length_m`` (for checks and plots)."""
    lead_in = 1 + (int(round(config.envelopment.contact_length_m / config.spacing_m))
                   if config.envelopment else 0)  # grid samples before x = 0
    stream = RoadStream(config, np.random.default_rng(seed), -lead_in * config.spacing_m)
    count = int(round(length_m / config.spacing_m))
    i0, i1 = lead_in, lead_in + count
    tracks = stream.enveloped(i0, i1) if enveloped else stream.raw(i0, i1).copy()
    return config.spacing_m * np.arange(count), tracks


# --- speed profiles ------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class SpeedProfile:
    """Piecewise-linear speed v(t) through knots (``time_s``, ``speed_kmh``); constant after.

    Distance ``x(t) = X_k + v_k dt + a_k dt^2 / 2`` (exact integral, ``dt = t - t_k``).
    """

    time_s: np.ndarray
    speed_kmh: np.ndarray

    def __post_init__(self) -> None:
        t, v = np.asarray(self.time_s, float), np.asarray(self.speed_kmh, float)
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "speed_kmh", v)
        if t.ndim != 1 or t.shape != v.shape or t.size < 1 or t[0] != 0:
            raise ValueError("knots must be 1-D, of equal length, starting at t = 0")
        if np.any(np.diff(t) <= 0) or np.any(v < 0):
            raise ValueError("knot times must increase and speeds be >= 0")

    @classmethod
    def constant(cls, speed_kmh: float) -> SpeedProfile:
        return cls(np.array([0.0]), np.array([float(speed_kmh)]))

    @cached_property
    def _acceleration_m_s2(self) -> np.ndarray:
        a = np.diff(self.speed_kmh / 3.6) / np.diff(self.time_s)
        return np.concatenate([a, [0.0]])

    @cached_property
    def _distance_at_knots_m(self) -> np.ndarray:
        v = self.speed_kmh / 3.6
        return np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(self.time_s))])

    def _segment(self, t_s):
        t = np.maximum(np.asarray(t_s, dtype=float), 0.0)
        k = np.clip(np.searchsorted(self.time_s, t, side="right") - 1, 0, self.time_s.size - 1)
        return t, k, t - self.time_s[k]

    def speed_kmh_at(self, t_s) -> np.ndarray:
        t = np.asarray(t_s, dtype=float)
        return np.interp(t, self.time_s, self.speed_kmh)

    def distance_m_at(self, t_s) -> np.ndarray:
        _, k, dt = self._segment(t_s)
        return (self._distance_at_knots_m[k] + self.speed_kmh[k] / 3.6 * dt
                + 0.5 * self._acceleration_m_s2[k] * dt ** 2)

    @property
    def max_acceleration_m_s2(self) -> float:
        return float(np.abs(self._acceleration_m_s2).max())

    def driving_s_at(self, t_s, threshold_kmh: float = 5.0) -> np.ndarray:
        """Cumulative seconds in [0, t] with true speed above ``threshold_kmh`` (exact)."""
        t_knots, v_knots = self.time_s, self.speed_kmh
        dvdt = np.concatenate([np.diff(v_knots) / np.diff(t_knots), [0.0]])  # km/h per s

        def above(t0, v0, rate, t1):
            """Time with v0 + rate (s - t0) > threshold for s in [t0, t1]."""
            span = t1 - t0
            with np.errstate(divide="ignore", invalid="ignore"):
                cross = (threshold_kmh - v0) / rate
            rising = np.clip(span - np.clip(cross, 0, None), 0, span)
            falling = np.clip(cross, 0, span)
            flat = np.where(v0 > threshold_kmh, span, 0.0)
            return np.where(rate > 0, rising, np.where(rate < 0, falling, flat))

        full = above(t_knots[:-1], v_knots[:-1], dvdt[:-1], t_knots[1:])
        cumulative = np.concatenate([[0.0], np.cumsum(full)])
        t, k, _ = self._segment(t_s)
        return cumulative[k] + above(t_knots[k], v_knots[k], dvdt[k], t)


@dataclass(frozen=True)
class DriveMix:
    """Parameters of a random drive: cruise levels, cruise and stop durations, stop odds."""

    level_kmh: tuple[float, float]
    cruise_s: tuple[float, float]
    stop_probability: float
    stop_s: tuple[float, float]
    accel_m_s2: tuple[float, float] = (0.8, 2.0)
    brake_m_s2: tuple[float, float] = (1.0, 2.5)
    first_stop_s: tuple[float, float] = (2.0, 10.0)


DRIVE_MIXES = {
    # stop after half of the cruises, stops 5-45 s: about a third of the time stopped
    "urban": DriveMix((15.0, 50.0), (5.0, 40.0), 0.5, (5.0, 45.0)),
    "rural": DriveMix((40.0, 100.0), (20.0, 120.0), 0.04, (5.0, 30.0)),
    "motorway": DriveMix((90.0, 130.0), (30.0, 300.0), 0.0, (0.0, 0.0)),
    "mixed": DriveMix((20.0, 110.0), (10.0, 120.0), 0.12, (5.0, 40.0)),
}


def random_drive(mix: str | DriveMix, duration_s: float, rng: np.random.Generator) -> SpeedProfile:
    """A random drive from rest: ramps (finite acceleration <= 2.5 m/s^2), cruises and stops."""
    spec = DRIVE_MIXES[mix] if isinstance(mix, str) else mix
    times, speeds = [0.0], [0.0]

    def hold(seconds: float) -> None:
        times.append(times[-1] + seconds)
        speeds.append(speeds[-1])

    def ramp_to(speed_kmh: float) -> None:
        change = speed_kmh - speeds[-1]
        rate = rng.uniform(*(spec.accel_m_s2 if change > 0 else spec.brake_m_s2))
        times.append(times[-1] + abs(change) / 3.6 / rate)
        speeds.append(speed_kmh)

    hold(rng.uniform(*spec.first_stop_s))
    while times[-1] < duration_s:
        if speeds[-1] > 0 and rng.random() < spec.stop_probability:
            ramp_to(0.0)
            hold(rng.uniform(*spec.stop_s))
        else:
            level = rng.uniform(*spec.level_kmh)
            if abs(level - speeds[-1]) > 1.0:
                ramp_to(level)
            hold(rng.uniform(*spec.cruise_s))
    t, v = np.array(times), np.array(speeds)
    keep = t < duration_s
    end_speed = np.interp(duration_s, t, v)
    return SpeedProfile(np.append(t[keep], duration_s), np.append(v[keep], end_speed))


def urban_drive(duration_s: float, rng: np.random.Generator) -> SpeedProfile:
    """15-50 km/h stop-and-go, about a third of the time stopped."""
    return random_drive("urban", duration_s, rng)


def rural_drive(duration_s: float, rng: np.random.Generator) -> SpeedProfile:
    """40-100 km/h, rare stops."""
    return random_drive("rural", duration_s, rng)


def motorway_drive(duration_s: float, rng: np.random.Generator) -> SpeedProfile:
    """90-130 km/h after the start."""
    return random_drive("motorway", duration_s, rng)


def mixed_drive(duration_s: float, rng: np.random.Generator) -> SpeedProfile:
    """20-110 km/h with ramps and a few stops."""
    return random_drive("mixed", duration_s, rng)


def stop_intervals(profile: SpeedProfile, min_s: float = 10.0) -> list[tuple[float, float]]:
    """(start, end) of the stops (speed 0 between two knots) at least ``min_s`` long."""
    t, v = profile.time_s, profile.speed_kmh
    return [(t[i], t[i + 1]) for i in range(t.size - 1)
            if v[i] == 0 and v[i + 1] == 0 and t[i + 1] - t[i] >= min_s]


def random_payload_changes(profile: SpeedProfile, rng: np.random.Generator,
                           max_changes: int = 3,
                           payload_kg: tuple[float, float] = (0.0, 400.0)
                           ) -> tuple[tuple[float, float], ...]:
    """Payload changes (time_s, kg) in the middle of randomly chosen stops."""
    stops = stop_intervals(profile)
    if not stops or max_changes <= 0:
        return ()
    chosen = rng.choice(len(stops), size=min(max_changes, len(stops)), replace=False)
    return tuple((0.5 * (stops[i][0] + stops[i][1]), float(rng.uniform(*payload_kg)))
                 for i in sorted(chosen))


# --- time-domain road inputs (tests, bumps) ------------------------------------------------

RoadInput = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


def zero_road_input(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A flat road: z_r = dz_r = 0 at all four corners."""
    zeros = np.zeros((np.size(t_s), N_CORNERS))
    return zeros, zeros


def sine_road_input(amplitude_m: float, frequency_hz: float,
                    corners: Sequence[int] = (FRONT_LEFT,)) -> RoadInput:
    """``z_r = a sin(2 pi f t)`` at the given corners, zero elsewhere (with its rate)."""
    mask = np.zeros(N_CORNERS)
    mask[list(corners)] = 1.0
    omega = 2 * np.pi * frequency_hz

    def road(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t_s, dtype=float)[:, None]
        return (amplitude_m * np.sin(omega * t) * mask,
                amplitude_m * omega * np.cos(omega * t) * mask)
    return road


# --- sensors -------------------------------------------------------------------------------

@dataclass(frozen=True)
class SensorConfig:
    """Sensor nodes (spec section 6) and the CAN speed.

    accelerometer: ``ddz_si`` (m/s^2); DTPS: ``dp = G g_p (p_abs / p0_abs) (z_ri - z_ui)`` (kPa),
    ``p_abs = p + 101 kPa``, G = ``dtps_gain_factor``. White noise of one-sided density
    ``density * noise_factor`` (RMS ``density sqrt(fs / 2)``), added at the output rate, then
    the optional first-order high-pass (bilinear, ``highpass_hz``; 0 = none).
    """

    corners: tuple[str, ...] = ("front_left",)
    rate_hz: float = 500.0
    accel_noise_m_s2_per_rthz: float = 2e-3
    dtps_noise_kpa_per_rthz: float = 2e-3
    noise_factor: float = 1.0
    highpass_hz: float = 0.0
    dtps_gain_factor: float = 1.0
    speed_rate_hz: float = 10.0
    speed_quantum_kmh: float = 0.0  #: 0: unquantised; 1.0: rounded to whole km/h

    def __post_init__(self) -> None:
        for corner in self.corners:
            corner_index(corner)
        if not 0 <= self.highpass_hz < self.rate_hz / 2:
            raise ValueError("highpass_hz out of range")


class Decimator:
    """Anti-alias filter + decimation by an integer factor, with carried filter state.

    Chebyshev type II, order 8, 80 dB stop band from the output Nyquist frequency, as second
    order sections (``sosfilt`` with ``zi``), so chunks join seamlessly.
    """

    def __init__(self, input_hz: float, output_hz: float, channels: int):
        factor = input_hz / output_hz
        if abs(factor - round(factor)) > 1e-9 or round(factor) < 2:
            raise ValueError("input rate must be an integer multiple (>= 2) of the output rate")
        self.factor = int(round(factor))
        self.sos = signal.cheby2(8, 80, output_hz / 2, fs=input_hz, output="sos")
        self._zi = np.zeros((self.sos.shape[0], 2, channels))
        self._phase = 0  # samples of the next input to skip before the next kept one

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Filter x (n, channels) along axis 0 and keep every factor-th sample."""
        y, self._zi = signal.sosfilt(self.sos, x, axis=0, zi=self._zi)
        kept = y[self._phase::self.factor]
        self._phase = (self._phase - x.shape[0]) % self.factor
        return kept


class HighPass:
    """First-order high-pass (bilinear transform of ``s / (s + 2 pi f_c)`` with prewarping)."""

    def __init__(self, cutoff_hz: float, rate_hz: float, channels: int):
        self.active = cutoff_hz > 0
        if self.active:
            self.b, self.a = signal.butter(1, cutoff_hz, btype="highpass", fs=rate_hz)
            self._zi = np.zeros((1, channels))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        if not self.active:
            return x
        y, self._zi = signal.lfilter(self.b, self.a, x, axis=0, zi=self._zi)
        return y


# --- vehicle configuration and outputs -----------------------------------------------------

@dataclass(frozen=True)
class VehicleConfig:
    """Everything about one simulated vehicle. All randomness comes from ``seed``.

    Payload: two equal point masses at ``(payload_x_m, +-payload_y_m)`` from the CG (default
    0.3 m behind it, seats at +-0.4 m): adds ``m_p`` to the heave mass, ``m_p x_p`` heave-pitch
    coupling, ``m_p x_p^2`` pitch and ``m_p y_p^2`` roll inertia. It may change only while the
    car stands (``payload_changes``: (time_s, kg)); the car is then taken to its new static
    equilibrium (the deviation state is kept).
    ``road_input`` (a function of time giving z_r, dz_r (m, 4)) replaces the distance road.
    ``initial_state``: 14 deviations [q, dq] at t = 0.
    """

    seed: int = 0
    params: CarParameters = CarParameters()
    offset_pct: float = 0.0
    speed: SpeedProfile = field(default_factory=lambda: SpeedProfile.constant(50.0))
    road: RoadConfig = RoadConfig()
    road_input: RoadInput | None = None
    payload_kg: float = 0.0
    payload_changes: tuple[tuple[float, float], ...] = ()
    payload_x_m: float = -0.3
    payload_y_m: float = 0.4
    fault: Fault | None = None
    nonlinear: NonlinearOptions = NonlinearOptions()
    sensors: SensorConfig = SensorConfig()
    initial_state: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        for t_s, kg in self.payload_changes:
            if not 0 <= kg <= 1000:
                raise ValueError("payload out of range")
            if self.speed.speed_kmh_at(t_s) > 0:
                raise ValueError(f"payload may change only while stopped (t = {t_s} s)")

    def payload_at(self, t_s: float) -> float:
        payload = self.payload_kg
        for change_s, kg in sorted(self.payload_changes):
            if change_s <= t_s:
                payload = kg
        return payload


@dataclass(frozen=True, eq=False)
class ChannelData:
    """One node's samples: sensor, position (None for speed), rate, unit, samples (float64)."""

    sensor: str
    position: str | None
    rate_hz: float
    unit: str
    samples: np.ndarray


@dataclass(frozen=True, eq=False)
class ChunkTruth:
    """True values at ``truth_rate_hz`` over a chunk."""

    time_s: np.ndarray
    speed_kmh: np.ndarray
    distance_m: np.ndarray
    driving_s: np.ndarray  #: cumulative seconds with true speed > 5 km/h since t = 0
    payload_kg: np.ndarray
    fault_size_pct: np.ndarray


@dataclass(frozen=True, eq=False)
class VehicleChunk:
    """One vehicle's channels over [start_s, start_s + duration_s), all starting at start_s."""

    vehicle: int
    start_s: float
    duration_s: float
    channels: dict[str, ChannelData]  #: key "sensor/position", "speed" for the CAN speed
    truth: ChunkTruth


@dataclass(frozen=True, eq=False)
class RawChunk:
    """Integration-rate internals over a chunk (only with ``record_raw``): (steps, n, ...)."""

    time_s: np.ndarray
    state: np.ndarray  #: (steps, n, 2, 7): [q, dq] at the start of each step
    derivative: np.ndarray  #: (steps, n, 2, 7): [dq, ddq] at the same instants
    road_m: np.ndarray  #: (steps, n, 4) z_r as the tyre sees it
    road_rate_m_s: np.ndarray
    suspension_force_n: np.ndarray  #: (steps, n, 4) dynamic F_s on the body
    tyre_force_total_n: np.ndarray  #: (steps, n, 4) static + dynamic tyre force
    body_acceleration_m_s2: np.ndarray  #: (steps, n, 4) ddz_si
    tyre_deflection_m: np.ndarray  #: (steps, n, 4) z_ri - z_ui (tyre compression)
    suspension_travel_m: np.ndarray  #: (steps, n, 4) z_si - z_ui


@dataclass(frozen=True, eq=False)
class BatchChunk:
    start_s: float
    duration_s: float
    vehicles: tuple[VehicleChunk, ...]
    raw: RawChunk | None = None


@dataclass(frozen=True)
class VehicleTruth:
    """Constant truth of one vehicle: parameters after the per-corner offsets, the fault, gains."""

    vehicle: int
    seed: int
    params: CarParameters
    fault: Fault | None
    fault_onset_s: float | None  #: effective onset (block start at or after fault.onset_s)
    dtps_gain_kpa_per_m: float  #: at nominal pressure, times the per-vehicle gain factor
    sensors: SensorConfig


# --- the batch equations of motion ----------------------------------------------------------

@dataclass(eq=False)
class _BlockParams:
    """Per-vehicle arrays over one parameter block; shapes (n, 4) unless noted."""

    geometry: np.ndarray  #: (n, 3, 4) rows [1, x_i, y_i]
    body_gain: np.ndarray  #: (n, 3, 4) M_b^-1 [1, x_i, y_i]
    k: np.ndarray
    c: np.ndarray
    c_compression: np.ndarray
    c_rebound: np.ndarray
    k_t: np.ndarray
    c_t: np.ndarray
    inv_m_u: np.ndarray
    tyre_static_n: np.ndarray
    tyre_floor_n: np.ndarray  #: -F_t,static with lift-off, -inf without
    bump_clearance_m: np.ndarray  #: inf without
    rebound_clearance_m: np.ndarray
    k_bump: np.ndarray
    dtps_gain_kpa_per_m: np.ndarray
    fault_size_pct: np.ndarray  #: (n,)
    payload_kg: np.ndarray  #: (n,)
    asymmetric: bool
    bump_stops: bool
    lift_off: bool
    tyre_damping: bool


def _corner_forces(state: np.ndarray, road_z: np.ndarray, road_dz: np.ndarray | None,
                   p: _BlockParams) -> tuple[np.ndarray, np.ndarray]:
    """Dynamic suspension force on the body F_s and tyre force on the wheel F_t, (..., n, 4).

    ``state`` (..., n, 2, 7). Per corner: ``z_si = z_s + x_i theta + y_i phi`` (and rates),
    stroke ``s = z_si - z_ui``, ``F_s = -k s - c(ds) ds + F_bump(s)``,
    ``F_t = k_t (z_r - z_u) + c_t (dz_r - dz_u)``, ``F_t >= -F_t,static`` under lift-off.
    """
    travel = state[..., BODY] @ p.geometry - state[..., WHEELS]  # (..., n, 2, 4): s, ds
    stroke, stroke_rate = travel[..., POS, :], travel[..., VEL, :]
    damping = np.where(stroke_rate > 0, p.c_rebound, p.c_compression) if p.asymmetric else p.c
    force_s = p.k * stroke
    force_s += damping * stroke_rate
    np.negative(force_s, out=force_s)
    if p.bump_stops:
        force_s += p.k_bump * (np.maximum(-stroke - p.bump_clearance_m, 0.0)
                               - np.maximum(stroke - p.rebound_clearance_m, 0.0))
    force_t = p.k_t * (road_z - state[..., POS, WHEELS])
    if p.tyre_damping:
        force_t += p.c_t * (road_dz - state[..., VEL, WHEELS])
    if p.lift_off:
        np.maximum(force_t, p.tyre_floor_n, out=force_t)
    return force_s, force_t


def _derivative(state: np.ndarray, road_z: np.ndarray, road_dz: np.ndarray | None,
                p: _BlockParams, out: np.ndarray) -> np.ndarray:
    """``out`` = d/dt [q, dq] = [dq, ddq]: the force balance of body and wheels."""
    force_s, force_t = _corner_forces(state, road_z, road_dz, p)
    out[..., POS, :] = state[..., VEL, :]
    out[..., VEL, BODY] = (p.body_gain @ force_s[..., None])[..., 0]
    out[..., VEL, WHEELS] = (force_t - force_s) * p.inv_m_u
    return out


# --- the fast path: the linear part as matrices, nonlinear parts as corrections ------------

_ACC = slice(N_COORDINATES, N_STATES)  # accelerations ddq within a flat 14-state derivative


def _subset(p: _BlockParams, vehicles: np.ndarray) -> _BlockParams:
    """The block parameters of some vehicles only (nonlinear flags from those vehicles)."""
    taken = {name: getattr(p, name)[vehicles] for name in
             ("geometry", "body_gain", "k", "c", "c_compression", "c_rebound", "k_t", "c_t",
              "inv_m_u", "tyre_static_n", "tyre_floor_n", "bump_clearance_m",
              "rebound_clearance_m", "k_bump", "dtps_gain_kpa_per_m", "fault_size_pct",
              "payload_kg")}
    return _BlockParams(
        **taken, tyre_damping=p.tyre_damping,
        asymmetric=bool(np.any(taken["c_compression"] != taken["c_rebound"])),
        bump_stops=bool(np.any(np.isfinite(taken["bump_clearance_m"]))
                        or np.any(np.isfinite(taken["rebound_clearance_m"]))),
        lift_off=bool(np.any(np.isfinite(taken["tyre_floor_n"]))))


def _nonlinear_acceleration(state: np.ndarray, road_z: np.ndarray, road_dz: np.ndarray,
                            p: _BlockParams) -> np.ndarray:
    """The nonlinear parts of :func:`_corner_forces` as accelerations g (n, 7) to add to A x + B u.

    ``state`` (n, 14). Per corner, with stroke s and rate ds as in :func:`_corner_forces`:
    ``dF_s = -(c(ds) - c) ds + F_bump(s)`` (asymmetric damper, bump stops) and, under lift-off,
    ``dF_t = max(-F_t,static - F_t,lin, 0)`` (so that ``F_t,lin + dF_t = max(F_t,lin,
    -F_t,static)``); ``g = [M_b^-1 [1, x_i, y_i] dF_s, (dF_t - dF_s) / m_u]``. Exactly 0 where no
    nonlinearity is engaged (inside the clearances, tyre on the road, r = 1).
    """
    q, dq = state[:, :N_COORDINATES], state[:, N_COORDINATES:]
    stroke = (q[:, None, BODY] @ p.geometry)[:, 0] - q[:, WHEELS]
    stroke_rate = (dq[:, None, BODY] @ p.geometry)[:, 0] - dq[:, WHEELS]
    force_s = np.zeros_like(stroke)
    if p.asymmetric:
        damping = np.where(stroke_rate > 0, p.c_rebound, p.c_compression)
        force_s -= (damping - p.c) * stroke_rate
    if p.bump_stops:
        force_s += p.k_bump * (np.maximum(-stroke - p.bump_clearance_m, 0.0)
                               - np.maximum(stroke - p.rebound_clearance_m, 0.0))
    out = np.empty((state.shape[0], N_COORDINATES))
    out[:, BODY] = (p.body_gain @ force_s[..., None])[..., 0]
    if p.lift_off:
        force_t = p.k_t * (road_z - q[:, WHEELS])
        if p.tyre_damping:
            force_t += p.c_t * (road_dz - dq[:, WHEELS])
        lift = np.maximum(p.tyre_floor_n - force_t, 0.0)
        out[:, WHEELS] = (lift - force_s) * p.inv_m_u
    else:
        out[:, WHEELS] = -force_s * p.inv_m_u
    return out


@dataclass(eq=False)
class _LinearStep:
    """The linear part of one parameter block as matrices, and the RK4 step they give.

    ``d/dt x = A x + B u + [0, g]``, x = [q, dq] (14), u = [z_r, dz_r] (dz_r only with tyre
    damping), g the nonlinear accelerations (:func:`_nonlinear_acceleration`). A and B are the
    columns of the written-out force balance (:func:`_derivative`, nonlinear parts off) at unit
    states and unit road inputs. With ``H = h A`` and u0, u1, u2 at t, t + h/2, t + h, one
    classical RK4 step is, identically (the stage algebra of a linear right-hand side),

        x' = P x + Q0 u0 + Q1 u1 + Q2 u2 + C1 g1 + C2 g2 + C3 g3 + C4 g4
        P = I + H + H^2/2 + H^3/6 + H^4/24
        C1 = h/6 (I + H + H^2/2 + H^3/4),  C2 = h/6 (2 I + H + H^2/2),  C3 = h/6 (2 I + H),
        C4 = h/6 I,  Q0 = C1 B,  Q1 = (C2 + C3) B,  Q2 = C4 B

    with g_j = g(stage state j) (only the acceleration columns of C_j act: g has no q part).
    """

    key: bytes  #: the block parameters the matrices were built from
    state_gain: np.ndarray  #: (n, 14, 14) A
    input_gain: np.ndarray  #: (n, 14, m) B
    step: np.ndarray  #: (n, 14, 14) P
    input_step_t: np.ndarray  #: (n, 3 m, 14) [Q0, Q1, Q2] transposed
    correction: np.ndarray  #: (n, 14, 28) [C1, C2, C3, C4], acceleration columns only

    @staticmethod
    def key_of(p: _BlockParams) -> bytes:
        arrays = (p.body_gain, p.k, p.c, p.k_t, p.c_t, p.inv_m_u)
        return np.concatenate([a.ravel() for a in arrays]).tobytes() + bytes([p.tyre_damping])

    @classmethod
    def build(cls, p: _BlockParams, step_s: float) -> _LinearStep:
        n = p.k.shape[0]
        m = 2 * N_CORNERS if p.tyre_damping else N_CORNERS
        linear = replace(p, asymmetric=False, bump_stops=False, lift_off=False)
        count = N_STATES + m
        unit = np.zeros((count, n, N_STATES))
        unit[np.arange(N_STATES), :, np.arange(N_STATES)] = 1.0
        road = np.zeros((count, n, 2 * N_CORNERS))
        road[N_STATES + np.arange(m), :, np.arange(m)] = 1.0
        out = _derivative(unit.reshape(count, n, 2, N_COORDINATES), road[..., :N_CORNERS],
                          road[..., N_CORNERS:], linear,
                          np.empty((count, n, 2, N_COORDINATES)))
        columns = out.reshape(count, n, N_STATES).transpose(1, 2, 0)  # (n, 14, count)
        a, b = columns[..., :N_STATES], columns[..., N_STATES:]
        eye = np.eye(N_STATES)
        h1 = step_s * a
        h2 = h1 @ h1
        h3 = h2 @ h1
        sixth = step_s / 6.0
        c1 = sixth * (eye + h1 + h2 / 2 + h3 / 4)
        c2 = sixth * (2 * eye + h1 + h2 / 2)
        c3 = sixth * (2 * eye + h1)
        c4 = np.broadcast_to(sixth * eye, c1.shape)
        step = eye + h1 + h2 / 2 + h3 / 6 + (h3 @ h1) / 24
        inputs = np.concatenate([c1 @ b, (c2 + c3) @ b, c4 @ b], axis=-1)
        correction = np.concatenate([c[..., _ACC] for c in (c1, c2, c3, c4)], axis=-1)
        return cls(cls.key_of(p), np.ascontiguousarray(a), np.ascontiguousarray(b), step,
                   np.ascontiguousarray(inputs.transpose(0, 2, 1)), correction)


class _VehicleState:
    """Per-vehicle bookkeeping: config, rng streams, road, filters."""

    def __init__(self, index: int, config: VehicleConfig, fs_hz: float, block_steps: int):
        self.index, self.config = index, config
        offsets_seed, road_seed, sensor_seed = np.random.SeedSequence(config.seed).spawn(3)
        self.params = config.params.with_corner_offsets(np.random.default_rng(offsets_seed),
                                                        config.offset_pct)
        self.sensor_rng = np.random.default_rng(sensor_seed)
        self.road = None
        if config.road_input is None:
            origin = -(self.params.wheelbase_m + 10.0)
            self.road = RoadStream(config.road, np.random.default_rng(road_seed), origin)
        sensors = config.sensors
        self.sensor_corners = [corner_index(c) for c in sensors.corners]
        self.highpass = HighPass(sensors.highpass_hz, sensors.rate_hz,
                                 2 * len(self.sensor_corners))
        fault = config.fault
        self.fault_corner = corner_index(fault.corner) if fault else None
        self.fault_onset_s = None
        if fault:
            onset_block = math.ceil(fault.onset_s * fs_hz / block_steps - 1e-9)
            self.fault_onset_s = onset_block * block_steps / fs_hz
        self.dtps_gain_kpa_per_m = (self.params.dtps_gain_kpa_per_mm * 1000.0
                                    * sensors.dtps_gain_factor)

    def fault_size(self, t_s: float) -> float:
        fault = self.config.fault
        if fault is None or t_s < self.fault_onset_s:
            return 0.0
        return fault.size_at(max(t_s, fault.onset_s))


class BatchSimulator:
    """RK4 simulation of a batch of vehicles from a carried state, chunk by chunk.

    ``run(duration_s)`` simulates [t, t + duration) and returns a :class:`BatchChunk`.
    ``duration_s`` must be a whole number of parameter blocks and of samples of every rate.

    Two integrators of the same RK4 steps, equal to floating-point rounding:
    ``reference=True`` evaluates the written-out per-corner force balance (:func:`_derivative`)
    at every RK4 stage; the default fast path takes the linear part of that force balance as
    matrices once per parameter block (:class:`_LinearStep`), advances all vehicles by
    ``x' = P x + Q0 u0 + Q1 u1 + Q2 u2`` (the road terms batched over the whole block), and adds
    the RK4 stages of the nonlinear corrections (:func:`_nonlinear_acceleration`) only for the
    vehicles with a nonlinear option.
    """

    def __init__(self, vehicles: Sequence[VehicleConfig], integration_hz: float = 2000.0,
                 block_s: float = 0.1, truth_rate_hz: float = 10.0, record_raw: bool = False,
                 reference: bool = False):
        if integration_hz < 2000.0:
            raise ValueError("integrate at 2 kHz or faster")
        self.fs_hz = float(integration_hz)
        self.step_s = 1.0 / self.fs_hz
        self.block_steps = int(round(block_s * self.fs_hz))
        self.truth_rate_hz = truth_rate_hz
        self.record_raw = record_raw
        self.reference = reference
        self._linear_step: _LinearStep | None = None
        self._vehicles = [_VehicleState(i, v, self.fs_hz, self.block_steps)
                          for i, v in enumerate(vehicles)]
        n = len(self._vehicles)
        self.n_vehicles = n
        self._step = 0
        self._road_cache: tuple[np.ndarray, np.ndarray] | None = None
        self._road_cache_step = 0
        self._state = np.zeros((n, 2, N_COORDINATES))
        for i, v in enumerate(vehicles):
            if v.initial_state is not None:
                self._state[i] = np.asarray(v.initial_state, dtype=float).reshape(2, -1)
        rates = sorted({v.sensors.rate_hz for v in vehicles})
        self._rate_groups = {rate: [i for i, v in enumerate(vehicles) if v.sensors.rate_hz == rate]
                             for rate in rates}
        for rate in rates:
            if (self.block_steps * rate / self.fs_hz) % 1:
                raise ValueError(f"rate {rate} Hz must divide the block into whole samples")
        #: anti-alias filters per output rate over (accelerometer, DTPS) x 4 corners per vehicle
        self._decimators = {rate: Decimator(self.fs_hz, rate, len(idx) * 2 * N_CORNERS)
                            for rate, idx in self._rate_groups.items()}
        self._stack_constants()

    # -- parameters --

    def _stack_constants(self) -> None:
        params = [v.params for v in self._vehicles]

        def stack(name):
            return np.array([np.asarray(getattr(p, name), dtype=float) for p in params])

        self._base = {name: stack(name) for name in
                      ("m_u_kg", "k_n_per_m", "c_ns_per_m", "k_t_n_per_m", "c_t_ns_per_m")}
        n = self.n_vehicles
        self._geometry = np.ones((n, 3, N_CORNERS))
        self._geometry[:, PITCH] = [p.corner_x_m for p in params]
        self._geometry[:, ROLL] = [p.corner_y_m for p in params]
        self._body_inertia = np.zeros((n, 3, 3))
        for i, p in enumerate(params):
            self._body_inertia[i] = np.diag([p.m_s_kg, p.I_p_kg_m2, p.I_r_kg_m2])
        options = [v.config.nonlinear for v in self._vehicles]
        self._asymmetric = any(o.damper_ratio != 1.0 for o in options)
        self._bump = any(o.bump_stop_clearance_m is not None
                         or o.rebound_stop_clearance_m is not None for o in options)
        self._lift_off = any(o.tyre_lift_off for o in options)
        self._tyre_damping = bool(np.any(self._base["c_t_ns_per_m"] > 0))

        def clearance(value):
            return math.inf if value is None else value

        self._bump_clearance = np.array([[clearance(o.bump_stop_clearance_m)] * 4
                                         for o in options])
        self._rebound_clearance = np.array([[clearance(o.rebound_stop_clearance_m)] * 4
                                            for o in options])
        self._k_bump = np.array([[o.bump_stop_stiffness_n_per_m] * 4 for o in options])
        self._lift_off_mask = np.array([[o.tyre_lift_off] * 4 for o in options])
        #: the vehicles that get nonlinear corrections on the fast path
        self._nonlinear_vehicles = np.array(
            [i for i, o in enumerate(options) if o.damper_ratio != 1.0 or o.tyre_lift_off
             or o.bump_stop_clearance_m is not None or o.rebound_stop_clearance_m is not None],
            dtype=int)

    def params_at(self, t_s: float) -> _BlockParams:
        """The batch's parameters at time ``t_s`` (faults and payload applied)."""
        n = self.n_vehicles
        k_scale, c_scale, kt_scale, pressure_ratio = (np.ones((n, N_CORNERS)) for _ in range(4))
        fault_size = np.zeros(n)
        payload = np.zeros(n)
        tyre_static = np.zeros((n, N_CORNERS))
        inertia = self._body_inertia.copy()
        for i, v in enumerate(self._vehicles):
            cfg, p = v.config, v.params
            size = v.fault_size(t_s)
            fault_size[i] = size
            if size > 0:
                corner, kind = v.fault_corner, cfg.fault.kind
                if kind == "tyre_pressure":
                    ratio = 1.0 - size / 100.0  # p / p0
                    kt_scale[i, corner] = p.carcass_share + (1 - p.carcass_share) * ratio
                    p0 = p.tyre_pressure_kpa
                    pressure_ratio[i, corner] = ((p0 * ratio + ATMOSPHERE_KPA)
                                                 / (p0 + ATMOSPHERE_KPA))
                elif kind == "damper":
                    c_scale[i, corner] = 1.0 - size / 100.0
                else:
                    k_scale[i, corner] = 1.0 - size / 100.0
            payload[i] = m_p = cfg.payload_at(t_s)
            tyre_static[i] = p.static_tyre_load_n(m_p, cfg.payload_x_m)
            lever = np.array([1.0, cfg.payload_x_m, 0.0])
            inertia[i] += m_p * np.outer(lever, lever)
            inertia[i, ROLL, ROLL] += m_p * cfg.payload_y_m ** 2
        c = self._base["c_ns_per_m"] * c_scale
        ratio = np.array([v.config.nonlinear.damper_ratio for v in self._vehicles])[:, None]
        gain = np.array([v.dtps_gain_kpa_per_m for v in self._vehicles])[:, None]
        return _BlockParams(
            geometry=self._geometry,
            body_gain=np.linalg.solve(inertia, self._geometry),
            k=self._base["k_n_per_m"] * k_scale, c=c,
            c_compression=2 * c / (1 + ratio), c_rebound=2 * ratio * c / (1 + ratio),
            k_t=self._base["k_t_n_per_m"] * kt_scale, c_t=self._base["c_t_ns_per_m"],
            inv_m_u=1.0 / self._base["m_u_kg"],
            tyre_static_n=tyre_static,
            tyre_floor_n=np.where(self._lift_off_mask, -tyre_static, -np.inf),
            bump_clearance_m=self._bump_clearance, rebound_clearance_m=self._rebound_clearance,
            k_bump=self._k_bump, dtps_gain_kpa_per_m=gain * pressure_ratio,
            fault_size_pct=fault_size, payload_kg=payload,
            asymmetric=self._asymmetric, bump_stops=self._bump, lift_off=self._lift_off,
            tyre_damping=self._tyre_damping)

    # -- truth --

    @property
    def time_s(self) -> float:
        return self._step / self.fs_hz

    @property
    def state(self) -> np.ndarray:
        """(n, 14) current deviations [q, dq]."""
        return self._state.reshape(self.n_vehicles, N_STATES).copy()

    @property
    def truth(self) -> tuple[VehicleTruth, ...]:
        return tuple(VehicleTruth(v.index, v.config.seed, v.params, v.config.fault,
                                  v.fault_onset_s, v.dtps_gain_kpa_per_m, v.config.sensors)
                     for v in self._vehicles)

    def state_matrix(self, vehicle: int = 0, t_s: float = 0.0) -> np.ndarray:
        """A (14, 14) of the linear part: the force balance evaluated on unit states."""
        p = self.params_at(t_s)
        linear = replace(p, asymmetric=False, bump_stops=False, lift_off=False)
        unit = np.zeros((N_STATES, self.n_vehicles, 2, N_COORDINATES))
        unit.reshape(N_STATES, self.n_vehicles, N_STATES)[np.arange(N_STATES), vehicle,
                                                          np.arange(N_STATES)] = 1.0
        road = np.zeros((self.n_vehicles, N_CORNERS))
        out = _derivative(unit, road, road, linear, np.empty_like(unit))
        return out[:, vehicle].reshape(N_STATES, N_STATES).T

    # -- road inputs --

    def _road_inputs(self, times_s: np.ndarray, release: bool = True):
        """z_r, dz_r (len(times), n, 4) for every vehicle."""
        n, m = self.n_vehicles, times_s.size
        z = np.empty((n, N_CORNERS, m))  # filled vehicle by vehicle, transposed at the end
        dz = np.empty((n, N_CORNERS, m))
        axle = [int(corner in REAR_CORNERS) for corner in range(N_CORNERS)]  # 0 front, 1 rear
        for i, v in enumerate(self._vehicles):
            if v.road is None:
                z_i, dz_i = v.config.road_input(times_s)
                z[i], dz[i] = np.asarray(z_i).T, np.asarray(dz_i).T
                continue
            profile = v.config.speed
            x_front = profile.distance_m_at(times_s)
            speed_m_s = profile.speed_kmh_at(times_s) / 3.6
            x_all = np.concatenate([x_front, x_front - v.params.wheelbase_m])
            track, slope = v.road.sample(x_all)  # (2 tracks, [front, rear] x m)
            z[i] = track.reshape(2, 2, m)[CORNER_TRACK, axle]
            np.multiply(slope.reshape(2, 2, m)[CORNER_TRACK, axle], speed_m_s, out=dz[i])
            if release:
                v.road.release_before(v.road.grid_index(x_all.min()) - 1)
        return z.transpose(2, 0, 1), dz.transpose(2, 0, 1)  # views (m, n, 4)

    # -- integration --

    def _road_for_block(self) -> tuple[np.ndarray, np.ndarray]:
        """z_r, dz_r at the 2 S + 1 half-step instants of the next block (S steps).

        Computed ``_ROAD_BLOCKS`` parameter blocks at a time (fewer per-vehicle calls).
        """
        steps = self.block_steps
        first = 2 * (self._step - self._road_cache_step)
        if self._road_cache is None or first + 2 * steps + 1 > self._road_cache[0].shape[0]:
            self._road_cache_step = self._step
            first = 0
            times = (self._step + 0.5 * np.arange(2 * steps * _ROAD_BLOCKS + 1)) / self.fs_hz
            self._road_cache = self._road_inputs(times)
        z, dz = self._road_cache
        return z[first:first + 2 * steps + 1], dz[first:first + 2 * steps + 1]

    def _integrate_block(self, p: _BlockParams):
        """RK4 over one block; returns states, derivatives (steps, n, 2, 7), road z, dz."""
        if self.reference:
            return self._integrate_block_reference(p)
        return self._integrate_block_fast(p)

    def _integrate_block_fast(self, p: _BlockParams):
        """:meth:`_integrate_block_reference` by the matrices of :class:`_LinearStep`."""
        steps, h, n = self.block_steps, self.step_s, self.n_vehicles
        if self._linear_step is None or self._linear_step.key != _LinearStep.key_of(p):
            self._linear_step = _LinearStep.build(p, h)
        lin = self._linear_step
        z, dz = self._road_for_block()
        road = np.concatenate([z, dz], axis=-1) if p.tyre_damping else z  # u (2S + 1, n, m)
        # road terms of every step at once: f_i = [Q0 Q1 Q2] [u_2i, u_2i+1, u_2i+2]
        stages = np.concatenate([road[0:2 * steps:2], road[1:2 * steps:2],
                                 road[2:2 * steps + 1:2]], axis=-1)  # (S, n, 3 m)
        forcing = np.ascontiguousarray(
            (stages.transpose(1, 0, 2) @ lin.input_step_t).transpose(1, 0, 2))  # (S, n, 14)
        x = np.empty((steps + 1, n, N_STATES))
        x[0] = self._state.reshape(n, N_STATES)
        column = x[..., None]  # (S + 1, n, 14, 1) view for matmul
        step = lin.step
        nl = self._nonlinear_vehicles
        if nl.size:
            stage_g = np.empty((steps, nl.size, 4 * N_COORDINATES))
            self._nonlinear_steps(p, lin, road, z, dz, x, forcing, stage_g)
        else:
            for i in range(steps):
                np.matmul(step, column[i], out=column[i + 1])
                x[i + 1] += forcing[i]
        # derivatives at the step starts: [dq, A_acc x + B_acc u0 (+ g1)]
        derivs = np.empty((steps, n, N_STATES))
        derivs[..., :N_COORDINATES] = x[:steps, :, N_COORDINATES:]
        acc = (x[:steps].transpose(1, 0, 2) @ lin.state_gain[:, _ACC].transpose(0, 2, 1)
               + road[0:2 * steps:2].transpose(1, 0, 2) @ lin.input_gain[:, _ACC]
               .transpose(0, 2, 1))  # (n, S, 7)
        derivs[..., _ACC] = acc.transpose(1, 0, 2)
        if nl.size:
            derivs[:, nl, _ACC] += stage_g[..., :N_COORDINATES]
        self._state = x[steps].reshape(n, 2, N_COORDINATES).copy()
        self._step += steps
        shape = (steps, n, 2, N_COORDINATES)
        return (x[:steps].reshape(shape), derivs.reshape(shape),
                z[0:2 * steps:2], dz[0:2 * steps:2])

    def _nonlinear_steps(self, p: _BlockParams, lin: _LinearStep, road: np.ndarray,
                         z: np.ndarray, dz: np.ndarray, x: np.ndarray, forcing: np.ndarray,
                         stage_g: np.ndarray) -> None:
        """Fill x[1:] (S + 1, n, 14) step by step: the linear step for all vehicles, then for the
        nonlinear ones the RK4 stages ``k_j = A s_j + B u + [0, g(s_j)]``, ``s_1 = x``,
        ``s_2 = x + h/2 k_1``, ``s_3 = x + h/2 k_2``, ``s_4 = x + h k_3``, and
        ``x' += [C1 C2 C3 C4] [g_1, g_2, g_3, g_4]``. ``stage_g`` (S, n_nl, 28) gets the g_j."""
        steps, h = self.block_steps, self.step_s
        nl = self._nonlinear_vehicles
        q = _subset(p, nl)
        a, correction = lin.state_gain[nl], lin.correction[nl]
        b_u = (road[:, nl].transpose(1, 0, 2) @ lin.input_gain[nl].transpose(0, 2, 1))
        b_u = np.ascontiguousarray(b_u.transpose(1, 0, 2))  # (2S + 1, n_nl, 14): B u
        z_nl, dz_nl = z[:, nl], dz[:, nl]
        column = x[..., None]
        step = lin.step
        k = np.empty((nl.size, N_STATES))
        s = np.empty((nl.size, N_STATES))
        g = stage_g.reshape(steps, nl.size, 4, N_COORDINATES)
        for i in range(steps):
            np.matmul(step, column[i], out=column[i + 1])
            x[i + 1] += forcing[i]
            x0 = x[i, nl]
            s[:] = x0
            for stage, (j, advance) in enumerate(((0, 0.5 * h), (1, 0.5 * h), (1, h), (2, 0.0))):
                j += 2 * i
                g[i, :, stage] = _nonlinear_acceleration(s, z_nl[j], dz_nl[j], q)
                if advance:  # s_next = x + advance k, k = A s + B u + [0, g]
                    np.matmul(a, s[..., None], out=k[..., None])
                    k += b_u[j]
                    k[:, _ACC] += g[i, :, stage]
                    np.multiply(k, advance, out=s)
                    s += x0
            x[i + 1, nl] += (correction @ stage_g[i, :, :, None])[..., 0]

    def _integrate_block_reference(self, p: _BlockParams):
        """RK4 over one block by the force balance at every stage (:func:`_derivative`)."""
        steps, h = self.block_steps, self.step_s
        z, dz = self._road_for_block()
        dz_used = dz if p.tyre_damping else z  # dz is read only with tyre damping
        states = np.empty((steps,) + self._state.shape)
        derivs = np.empty_like(states)
        x = self._state
        k2, k3, k4, xs, tmp = (np.empty_like(x) for _ in range(5))
        half = 0.5 * h
        for i in range(steps):
            j = 2 * i
            k1 = derivs[i]
            states[i] = x
            _derivative(x, z[j], dz_used[j], p, k1)
            np.multiply(k1, half, out=tmp)
            np.add(x, tmp, out=xs)
            _derivative(xs, z[j + 1], dz_used[j + 1], p, k2)
            np.multiply(k2, half, out=tmp)
            np.add(x, tmp, out=xs)
            _derivative(xs, z[j + 1], dz_used[j + 1], p, k3)
            np.multiply(k3, h, out=tmp)
            np.add(x, tmp, out=xs)
            _derivative(xs, z[j + 2], dz_used[j + 2], p, k4)
            # x += h/6 (k1 + 2 k2 + 2 k3 + k4)
            np.add(k2, k3, out=tmp)
            tmp *= 2.0
            tmp += k1
            tmp += k4
            tmp *= h / 6.0
            x += tmp
        self._step += steps
        return states, derivs, z[0:2 * steps:2], dz[0:2 * steps:2]

    def run(self, duration_s: float) -> BatchChunk:
        """Simulate [t, t + duration_s) for the whole batch and return its outputs."""
        n_blocks = duration_s * self.fs_hz / self.block_steps
        if abs(n_blocks - round(n_blocks)) > 1e-9 or round(n_blocks) < 1:
            raise ValueError("duration must be a whole number (>= 1) of blocks")
        n_blocks = int(round(n_blocks))
        for v in self._vehicles:
            for rate in (v.config.sensors.speed_rate_hz, self.truth_rate_hz):
                if abs(duration_s * rate - round(duration_s * rate)) > 1e-6:
                    raise ValueError(f"duration must hold whole samples at {rate} Hz")
        start_s = self.time_s
        decimated = {rate: [] for rate in self._rate_groups}
        raw_parts = []
        for _ in range(n_blocks):
            p = self.params_at(self.time_s)
            states, derivs, z, dz = self._integrate_block(p)
            body_acc = (derivs[..., VEL, None, BODY] @ p.geometry)[..., 0, :]  # (steps, n, 4)
            deflection = z - states[..., POS, WHEELS]
            if p.lift_off:  # a lifted tyre is undeformed: dp stays at -g_p * static deflection
                floor = np.where(self._lift_off_mask, -p.tyre_static_n / p.k_t, -np.inf)
                deflection = np.maximum(deflection, floor)
            dtps = deflection * p.dtps_gain_kpa_per_m
            for rate, members in self._rate_groups.items():
                both = np.concatenate([body_acc[:, members], dtps[:, members]], axis=-1)
                decimated[rate].append(self._decimators[rate](both.reshape(both.shape[0], -1)))
            if self.record_raw:
                force_s, force_t = _corner_forces(states, z, dz, p)
                travel = (states[..., BODY] @ p.geometry)[..., POS, :] - states[..., POS, WHEELS]
                raw_parts.append((states, derivs, z, dz, force_s, force_t + p.tyre_static_n,
                                  body_acc, z - states[..., POS, WHEELS], travel))
        groups = {rate: np.concatenate(parts).reshape(-1, len(self._rate_groups[rate]), 2,
                                                      N_CORNERS)
                  for rate, parts in decimated.items()}  # (samples, members, [acc, dtps], 4)
        chunks = tuple(self._vehicle_chunk(v, start_s, duration_s, groups)
                       for v in self._vehicles)
        raw = None
        if self.record_raw:
            arrays = [np.concatenate(a) for a in zip(*raw_parts)]
            steps = arrays[0].shape[0]
            raw = RawChunk(start_s + np.arange(steps) / self.fs_hz, *arrays)
        return BatchChunk(start_s, duration_s, chunks, raw)

    def _vehicle_chunk(self, v: _VehicleState, start_s: float, duration_s: float,
                       groups: dict[float, np.ndarray]) -> VehicleChunk:
        sensors, cfg = v.config.sensors, v.config
        rate = sensors.rate_hz
        members = self._rate_groups[rate]
        mine = groups[rate][:, members.index(v.index)]  # (samples, [acc, dtps], 4)
        corners = v.sensor_corners
        signals = np.concatenate([mine[:, 0, corners], mine[:, 1, corners]], axis=1)
        densities = np.repeat([sensors.accel_noise_m_s2_per_rthz,
                               sensors.dtps_noise_kpa_per_rthz], len(corners))
        noise_rms = densities * sensors.noise_factor * math.sqrt(rate / 2.0)
        signals = signals + v.sensor_rng.standard_normal(signals.shape) * noise_rms
        signals = v.highpass(signals)
        channels: dict[str, ChannelData] = {}
        for j, corner in enumerate(corners):
            name = CORNER_NAMES[corner]
            channels[f"accelerometer/{name}"] = ChannelData(
                "accelerometer", name, rate, "m/s2", np.ascontiguousarray(signals[:, j]))
            channels[f"tyre_pressure/{name}"] = ChannelData(
                "tyre_pressure", name, rate, "kPa",
                np.ascontiguousarray(signals[:, len(corners) + j]))
        speed_samples = int(round(duration_s * sensors.speed_rate_hz))
        t_speed = start_s + np.arange(speed_samples) / sensors.speed_rate_hz
        speed = cfg.speed.speed_kmh_at(t_speed)
        if sensors.speed_quantum_kmh > 0:
            speed = np.round(speed / sensors.speed_quantum_kmh) * sensors.speed_quantum_kmh
        channels["speed"] = ChannelData("speed", None, sensors.speed_rate_hz, "km/h", speed)
        t_truth = start_s + np.arange(int(round(duration_s * self.truth_rate_hz))) \
            / self.truth_rate_hz
        truth = ChunkTruth(t_truth, cfg.speed.speed_kmh_at(t_truth),
                           cfg.speed.distance_m_at(t_truth), cfg.speed.driving_s_at(t_truth),
                           np.array([cfg.payload_at(t) for t in t_truth]),
                           np.array([v.fault_size(t) for t in t_truth]))
        return VehicleChunk(v.index, start_s, duration_s, channels, truth)


def simulate_batch(vehicles: Sequence[VehicleConfig], duration_s: float, chunk_s: float = 30.0,
                   **options) -> Iterator[BatchChunk]:
    """Chunks of ``chunk_s`` (the last may be shorter) over [0, duration_s) of a batch.

    ``options`` go to :class:`BatchSimulator` (integration_hz, block_s, truth_rate_hz,
    record_raw, reference).
    """
    simulator = BatchSimulator(vehicles, **options)
    while simulator.time_s < duration_s - 1e-9:
        yield simulator.run(min(chunk_s, duration_s - simulator.time_s))


# --- random vehicles -----------------------------------------------------------------------

def random_vehicle(seed: int, mix: str = "mixed", duration_s: float = 1200.0,
                   fault: Fault | None = None, offset_pct: float = 0.0,
                   sensors: SensorConfig | None = None,
                   nonlinear: NonlinearOptions | None = None) -> VehicleConfig:
    """A vehicle with a random drive, road (class B-C, waviness 1.8-2.5, coherence 0-0.9,
    corner 0.5-3 cycles/m, random envelopment, 0-4 potholes and 0-2 joints per km), payload
    0-400 kg changing at up to two stops and, unless ``sensors`` is given, a DTPS gain factor
    0.7-1.4 and noise factor 0.5-3, all drawn from ``seed``."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 7]))
    speed = random_drive(mix, duration_s, rng)
    road = RoadConfig(
        segments=(RoadSegment(rng.uniform(500, 3000), str(rng.choice(["B", "C"])),
                              rng.uniform(1.8, 2.5)),
                  RoadSegment(math.inf, str(rng.choice(["B", "C"])), rng.uniform(1.8, 2.5))),
        coherence=rng.uniform(0.0, 0.9), coherence_corner_cpm=rng.uniform(0.5, 3.0),
        envelopment=Envelopment(str(rng.choice(KERNEL_SHAPES)), rng.uniform(0.1, 0.3)),
        potholes_per_km=rng.uniform(0, 4), joints_per_km=rng.uniform(0, 2))
    if sensors is None:  # an unknown DTPS gain and a node-specific noise level
        sensors = SensorConfig(dtps_gain_factor=rng.uniform(0.7, 1.4),
                               noise_factor=rng.uniform(0.5, 3.0))
    return VehicleConfig(
        seed=seed, offset_pct=offset_pct, speed=speed, road=road,
        payload_kg=rng.uniform(0, 400), payload_changes=random_payload_changes(speed, rng, 2),
        fault=fault, nonlinear=nonlinear or NonlinearOptions(), sensors=sensors)
