"""Road inputs of the ride model: speed bumps and ISO 8608 random roads.

Every input is a road height under each wheel, ``z_r`` (m, positive up), and its
rate ``dz_r/dt = v dz/dx`` (m/s) for the tyre dampers, both shaped ``(4, n)`` in
corner order front_left, front_right, rear_left, rear_right (spec section 4).
The front axle is at distance ``x(t)`` along the road, the rear axle at
``x(t) - wheelbase``, so the rear wheels see what the front ones saw
``wheelbase / v`` earlier.

**Bumps** span the road: left and right of an axle see the same profile. A bump of
height ``a`` and length ``L`` has ``z = a g(x/L)`` for ``0 <= x < L`` and 0 outside,
with the normalised shapes ``g(xi)``:

* ``paper``: the study's convention ``1/2 sin(pi xi)``, i.e. in time
  ``u(t) = (a/2) sin(2 pi F_p t)``, ``F_p = v / (2 L)``: peak ``a/2``;
* ``half_sine``: ``sin(pi xi)``, peak ``a``;
* ``haversine``: ``1/2 (1 - cos(2 pi xi))``, peak ``a``, smooth at both ends;
* ``plateau``: a trapezoid, ramps of ``ramp_fraction * L`` up and down, flat top ``a``.

**Random roads** follow ISO 8608: one-sided displacement PSD
``G_d(n) = G_d(n0) (n / n0)^-w`` (m^3, i.e. m^2 per cycle/m) with ``n0 = 0.1``
cycles/m, class A ``G_d(n0) = 16e-6 m^3`` and each class up four times, waviness
``w`` (2 by default). Two tracks (left, right) are synthesised by inverse FFT
with uniformly random phases over a band ``[n_min, n_max]``; their coherence is
our modelling choice ``gamma(n) = exp(-n / n_c)`` (equal at long wavelengths,
independent at short ones), see :func:`track_coherence`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy import fft
from scipy.integrate import cumulative_trapezoid

from model.parameters import ParameterError

#: km/h -> m/s.
KMH_TO_MS = 1.0 / 3.6

# --- speed bumps ----------------------------------------------------------------------


def _paper(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return 0.5 * np.sin(np.pi * xi), 0.5 * np.pi * np.cos(np.pi * xi)


def _half_sine(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.sin(np.pi * xi), np.pi * np.cos(np.pi * xi)


def _haversine(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return 0.5 * (1.0 - np.cos(2 * np.pi * xi)), np.pi * np.sin(2 * np.pi * xi)


def _plateau(xi: np.ndarray, r: float) -> tuple[np.ndarray, np.ndarray]:
    g = np.minimum(np.minimum(xi, 1.0 - xi) / r, 1.0)
    slope = (xi < r) / r - (xi > 1.0 - r) / r
    return g, slope


#: Normalised bump shapes xi -> (g(xi), dg/dxi) on 0 <= xi < 1 (``plateau`` also takes its
#: ramp fraction).
_SHAPES: dict[str, Callable[..., tuple[np.ndarray, np.ndarray]]] = {
    "paper": _paper, "half_sine": _half_sine, "haversine": _haversine, "plateau": _plateau}
BUMP_SHAPES: tuple[str, ...] = tuple(_SHAPES)


@dataclass(frozen=True)
class Bump:
    """A full-width speed bump: height ``a`` (m), length ``L`` along the road (m), shape.

    ``ramp_fraction`` is the share of ``L`` taken by each ramp of the ``plateau``
    shape (0 < r <= 0.5; 0.5 is a triangle); the other shapes ignore it.
    """

    height_m: float
    length_m: float
    shape: str = "paper"
    ramp_fraction: float = 0.25

    def __post_init__(self) -> None:
        for name in ("height_m", "length_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ParameterError(name, f"must be a finite positive number, got {value!r}")
        if self.shape not in _SHAPES:
            raise ParameterError("shape", f"unknown bump shape {self.shape!r}; known: "
                                          f"{', '.join(_SHAPES)}")
        if not 0.0 < self.ramp_fraction <= 0.5:
            raise ParameterError("ramp_fraction",
                                 f"must lie in (0, 0.5], got {self.ramp_fraction!r}")

    def duration_s(self, speed_kmh: float) -> float:
        """Time a wheel spends on the bump, L / v, s."""
        return self.length_m / (speed_kmh * KMH_TO_MS)


def bump_profile(x_m, bump: Bump) -> tuple[np.ndarray, np.ndarray]:
    """Bump height z(x) = a g(x/L) (m) and slope dz/dx = (a/L) g'(x/L) (m/m), 0 outside [0, L).

    ``x_m``: distance from the start of the bump, any shape; both outputs have its shape.
    """
    xi = np.asarray(x_m, dtype=float) / bump.length_m
    on = (xi >= 0.0) & (xi < 1.0)
    shape = _SHAPES[bump.shape]
    g, dg = shape(xi, bump.ramp_fraction) if bump.shape == "plateau" else shape(xi)
    return (np.where(on, bump.height_m * g, 0.0),
            np.where(on, bump.height_m / bump.length_m * dg, 0.0))


#: The study's bumps (spec section 4): 0.5 m long, 50, 70 and 100 mm high.
STUDY_BUMPS: dict[int, Bump] = {1: Bump(0.050, 0.5), 2: Bump(0.070, 0.5), 3: Bump(0.100, 0.5)}
#: The study's crossing speeds, km/h.
STUDY_SPEEDS_KMH: tuple[float, ...] = (8.0, 11.0, 16.0, 24.0, 32.0)
#: The field bump of the validation run: 0.50 m long, 0.050 m high, 5.80 m wide, at 8 km/h.
FIELD_BUMP = Bump(0.050, 0.50)
FIELD_BUMP_WIDTH_M = 5.80
FIELD_SPEED_KMH = 8.0


def _axle_positions(x_front_m: np.ndarray, wheelbase_m: float) -> np.ndarray:
    """Road position under the front and the rear axle, (2, n) m: x and x - wheelbase."""
    return np.stack([x_front_m, x_front_m - wheelbase_m])


def bump_inputs(t_s, bump: Bump, speed_kmh: float, wheelbase_m: float,
                t_front_s: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Road input of a bump crossed at constant speed: (z_r (4, n) m, dz_r (4, n) m/s).

    The front wheels reach the bump at ``t_front_s``, the rear ones ``wheelbase / v``
    later: z_ri(t) = z(x_i(t)), x_front = v (t - t_front), x_rear = x_front - wheelbase,
    dz_ri/dt = v dz/dx(x_i). ``t_s``: (n,) s.
    """
    if not (np.isfinite(speed_kmh) and speed_kmh > 0):
        raise ParameterError("speed_kmh", f"must be a finite positive number, got {speed_kmh!r}")
    v_ms = speed_kmh * KMH_TO_MS
    x_front = v_ms * (np.asarray(t_s, dtype=float) - t_front_s)
    z_axle, dz_dx = bump_profile(_axle_positions(x_front, wheelbase_m), bump)
    return np.repeat(z_axle, 2, axis=0), v_ms * np.repeat(dz_dx, 2, axis=0)


# --- ISO 8608 random roads ------------------------------------------------------------

#: Reference spatial frequency of ISO 8608, cycles/m.
ISO8608_N0_CPM = 0.1
ISO8608_CLASSES = "ABCDEFGH"


def iso8608_gd_n0_m3(road_class: str | float) -> float:
    """Geometric-mean G_d(n0) of an ISO 8608 class, m^3: 16e-6 * 4^k for A, B, ... (k = 0, 1, ...).

    A float passes through as G_d(n0) itself.
    """
    if isinstance(road_class, str):
        if len(road_class) != 1 or road_class.upper() not in ISO8608_CLASSES:
            raise ParameterError("road_class", f"unknown ISO 8608 class {road_class!r}; known: A-H")
        return 16e-6 * 4.0 ** ISO8608_CLASSES.index(road_class.upper())
    if not (np.isfinite(road_class) and road_class > 0):
        raise ParameterError("road_class",
                             f"G_d(n0) must be a finite positive number, got {road_class!r}")
    return float(road_class)


def road_psd(n_cpm, road_class: str | float = "A", waviness: float = 2.0) -> np.ndarray:
    """ISO 8608 one-sided displacement PSD G_d(n) = G_d(n0) (n / n0)^-w, m^3.

    ``n_cpm``: spatial frequency, cycles/m, any shape (> 0). ``road_class``: A-H or G_d(n0) in m^3.
    """
    n_ratio = np.asarray(n_cpm, dtype=float) / ISO8608_N0_CPM
    return iso8608_gd_n0_m3(road_class) * n_ratio ** -waviness


def track_coherence(n_cpm, cutoff_cpm: float) -> np.ndarray:
    """Coherency of the left and right tracks, gamma(n) = exp(-n / n_c) (real, no phase).

    The magnitude-squared coherence is gamma^2. ``cutoff_cpm`` = inf gives identical
    tracks, 0 independent ones. Our modelling choice: real tracks agree at long
    wavelengths and decorrelate at wavelengths shorter than about the track width.
    """
    n = np.asarray(n_cpm, dtype=float)
    if cutoff_cpm == 0:
        return np.zeros_like(n)
    return np.exp(-n / cutoff_cpm)


@dataclass(frozen=True, eq=False)
class RoadTracks:
    """Two synthesised road tracks on a uniform periodic grid x_k = k dx, k = 0..N-1.

    ``z_m``: (2, N) heights (left, right), m; ``dz_dx``: (2, N) their exact spectral
    slopes. The tracks are periodic with period ``length_m = N dx`` (spectral synthesis),
    so a position anywhere on the real line is valid (it wraps).
    """

    dx_m: float
    z_m: np.ndarray
    dz_dx: np.ndarray

    @property
    def length_m(self) -> float:
        return self.dx_m * self.z_m.shape[1]

    @property
    def x_m(self) -> np.ndarray:
        """The grid, (N,) m."""
        return self.dx_m * np.arange(self.z_m.shape[1])

    def at(self, x_m) -> tuple[np.ndarray, np.ndarray]:
        """Height (m) and slope of both tracks at ``x_m`` (any shape): each (2, *x.shape).

        Cubic Hermite interpolation on the samples z_k and slopes m_k (s = (x - x_k) / dx):

            z  = z_k + dx m_k s + (3 (z_k1 - z_k) - dx (2 m_k + m_k1)) s^2
                 + (2 (z_k - z_k1) + dx (m_k + m_k1)) s^3,

        and the slope returned is its exact derivative, so dz_r/dt = v dz/dx is the
        time derivative of z_r. Amplitude error about (2 pi n dx)^4 / 384 at
        spatial frequency n (4e-4 at 5 cycles/m with dx = 2 cm).
        """
        u = np.asarray(x_m, dtype=float) / self.dx_m
        i0 = np.floor(u)
        s = u - i0
        i0 = i0.astype(np.intp) % self.z_m.shape[1]
        i1 = (i0 + 1) % self.z_m.shape[1]
        z0, z1 = self.z_m[:, i0], self.z_m[:, i1]
        h0, h1 = self.dx_m * self.dz_dx[:, i0], self.dx_m * self.dz_dx[:, i1]
        c2 = 3.0 * (z1 - z0) - 2.0 * h0 - h1
        c3 = 2.0 * (z0 - z1) + h0 + h1
        z = z0 + s * (h0 + s * (c2 + s * c3))
        dz_dx = (h0 + s * (2.0 * c2 + 3.0 * s * c3)) / self.dx_m
        return z, dz_dx


def synthesize_tracks(length_m: float, road_class: str | float = "C", waviness: float = 2.0, *,
                      seed: int | np.random.Generator = 0, dx_m: float = 0.02,
                      band_cpm: tuple[float, float] = (0.01, 5.0),
                      coherence_cutoff_cpm: float = 0.1) -> RoadTracks:
    """Left and right ISO 8608 tracks by spectral synthesis (inverse FFT, random phases).

    On N >= length / dx points (rounded up to a fast FFT length), the bins n_k = k / (N dx)
    inside ``band_cpm`` (cycles/m, default 0.01-5: wavelengths 100 m to 0.2 m; Nyquist
    bin excluded) get amplitude A_k = sqrt(2 G_d(n_k) dn),
    dn = 1 / (N dx), so that z(x) = sum_k A_k cos(2 pi n_k x + phi_k) and
    var z = sum_k G_d(n_k) dn ~ integral of G_d over the band. With independent
    uniform phase sets E1, E2 (|E| = 1) the tracks are

        Z_left = A E1,   Z_right = A (gamma E1 + sqrt(1 - gamma^2) E2),

    both of expected PSD G_d and coherency gamma(n) (:func:`track_coherence`). The
    left track's PSD is G_d bin by bin; the right one's scatters about it. Slopes
    are the exact derivative, dz/dx = IFFT(i 2 pi n_k Z_k).
    """
    for name, value in (("length_m", length_m), ("dx_m", dx_m)):
        if not (np.isfinite(value) and value > 0):
            raise ParameterError(name, f"must be a finite positive number, got {value!r}")
    n_min, n_max = band_cpm
    n_points = fft.next_fast_len(int(np.ceil(length_m / dx_m)), real=True)
    dn = 1.0 / (n_points * dx_m)
    if not 0 < n_min < n_max <= 0.5 / dx_m:
        raise ParameterError("band_cpm",
                             f"need 0 < n_min < n_max <= 1/(2 dx) = {0.5 / dx_m}, got {band_cpm!r}")
    n_k = dn * np.arange(n_points // 2 + 1)
    in_band = (n_k >= n_min) & (n_k <= n_max) & (np.arange(n_k.size) < n_points / 2)
    if not in_band.any():
        raise ParameterError("length_m", f"too short for the band: bin spacing {dn} cycles/m")
    amplitude = np.zeros_like(n_k)
    amplitude[in_band] = np.sqrt(2.0 * road_psd(n_k[in_band], road_class, waviness) * dn)
    rng = np.random.default_rng(seed)
    e1, e2 = np.exp(2j * np.pi * rng.random((2, n_k.size)))
    gamma = track_coherence(n_k, coherence_cutoff_cpm)
    spectra = 0.5 * n_points * amplitude * np.stack([e1, gamma * e1 + np.sqrt(1.0 - gamma**2) * e2])
    z_m = fft.irfft(spectra, n=n_points)
    dz_dx = fft.irfft(2j * np.pi * n_k * spectra, n=n_points)
    return RoadTracks(dx_m=dx_m, z_m=z_m, dz_dx=dz_dx)


def distance_from_speed(t_s, speed_kmh_of_t) -> np.ndarray:
    """Distance travelled x(t) = integral_0^t v dt (trapezoidal rule, x(t_0) = 0), (n,) m.

    ``speed_kmh_of_t``: speed at the samples ``t_s``, (n,) or a scalar, km/h.
    """
    t = np.asarray(t_s, dtype=float)
    v_ms = np.broadcast_to(np.asarray(speed_kmh_of_t, dtype=float) * KMH_TO_MS, t.shape)
    return cumulative_trapezoid(v_ms, t, initial=0.0)


def road_inputs_from_tracks(distance_m_of_t, tracks: RoadTracks, wheelbase_m: float,
                            speed_kmh_of_t) -> tuple[np.ndarray, np.ndarray]:
    """Road input from two tracks: (z_r (4, n) m, dz_r (4, n) m/s).

    Front wheels at x(t), rear wheels at x(t) - wheelbase; left corners on track 0,
    right corners on track 1; dz_ri/dt = v(t) dz/dx(x_i(t)). ``distance_m_of_t``: (n,) m
    (see :func:`distance_from_speed`); ``speed_kmh_of_t``: (n,) or scalar, km/h.
    """
    x_front = np.asarray(distance_m_of_t, dtype=float)
    z_m, dz_dx = tracks.at(_axle_positions(x_front, wheelbase_m))
    v_ms = np.asarray(speed_kmh_of_t, dtype=float) * KMH_TO_MS
    return _corners(z_m), v_ms * _corners(dz_dx)


def _corners(track_axle: np.ndarray) -> np.ndarray:
    """(track, axle, n) -> (4, n) corners: (front, left), (front, right), (rear, left),
    (rear, right)."""
    return track_axle.transpose(1, 0, 2).reshape(4, -1)
