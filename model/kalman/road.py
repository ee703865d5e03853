"""The road as the filter sees it: ISO 8608 tracks made by shaping filters of white noise.

In distance ``x`` along a track (spatial angular frequency ``s = j 2 pi n``, n in
cycles/m) the road height is the output of a rational filter ``H(s)`` driven by
white noise ``eta(x)`` of unit intensity (``E eta(x) eta(x') = delta(x - x')``),
so its one-sided PSD is ``G(n) = 2 |H(j 2 pi n)|^2`` (m^3). The target is ISO 8608,
``G_d(n) = G_d(n0) (n / n0)^-w``, ``n0 = 0.1`` cycles/m, over a band
``[n_min, n_max]``::

    H(s) = b / ((s + 2 pi n_min) (1 + s / (2 pi n_max))) * T_alpha(s)

* ``1 / (s + 2 pi n_min)`` is the ``n^-2`` of waviness 2, flattened below
  ``n_min`` so the height has a finite variance;
* ``1 / (1 + s / (2 pi n_max))`` is the tyre's enveloping of waves shorter than
  its contact patch (``n_max`` = 5 cycles/m, 0.2 m): it makes the road's slope a
  state, so tyre damping and accelerations stay finite (:func:`envelope_tracks`
  applies the same roll-off to synthesised tracks);
* ``T_alpha(s) ~ (s / (2 pi n0))^alpha``, ``alpha = (2 - w) / 2``, tilts the slope to
  waviness ``w``: Oustaloup's recursive approximation, three pole-zero pairs
  spaced evenly in log n over the band (|T|^2 within about 4 % of
  ``(n / n0)^(2 alpha)`` inside it); for ``w = 2`` exactly it is 1;
* ``b`` sets ``G(n0)`` without the band edges to ``G_d(n0)``: ``2 b^2 / (2 pi n0)^2 = G_d(n0)``.

Left and right tracks of an axle agree at long wavelengths: with the sum
``(z_L + z_R) / 2`` shaped by ``H F_sum`` and the difference ``(z_L - z_R) / 2`` by
``H F_diff``, independent, ``|F_sum|^2 + |F_diff|^2 = 1`` keeps each track's PSD
at G and ``|F_sum|^2 - |F_diff|^2 = gamma(n) = 1 / (1 + (n / n_c)^2)`` is their
coherence (one extra pole each). Each axle has its own pair (rear
independent of front: see model.kalman.discrete).

In time at speed ``v`` the tracks pass under the wheels as ``z(t) = z(v t)``:
``dxi/dx = A xi + B eta``, ``z = C xi`` becomes ``A_t = v A``, ``B_t = B`` with white
noise of intensity ``v`` in time (temporal PSD ``G(f / v) / v``); the road's rate
is ``dz/dt = v C A xi`` (``C B = 0``: H has relative degree 2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy import fft, signal

from model.parameters import CORNERS, ParameterError
from model.roads import ISO8608_N0_CPM, RoadTracks, iso8608_gd_n0_m3

#: Pole-zero pairs of the waviness tilt (Oustaloup order N = 1: 2 N + 1 = 3 pairs).
TILT_PAIRS = 3


@dataclass(frozen=True)
class RoadModel:
    """The filter's road: ISO 8608 level ``gd_n0_m3`` (m^3), waviness ``w``, band (cycles/m).

    ``band_cpm`` = (n_min, n_max): the long-wave corner and the tyre-enveloping
    corner. ``coherence_cpm``: n_c of the left-right coherence
    ``gamma(n) = 1 / (1 + (n / n_c)^2)`` of each axle's two tracks (None:
    independent tracks). The default 0.045 cycles/m is calibrated on
    model.roads' synthesis default (coherence ``exp(-n / 0.1)``, rear wheels on
    the front tracks): there the tyre-stiffness maximum-likelihood estimate is
    unbiased within 0.3 % at 30, 60 and 100 km/h, where independent tracks give
    +0.9, +2.0 and +3.6 % and 0.064 (equal coherence bandwidth) -2 %. The
    body-band fit is that sensitive to it: treat it as a nuisance parameter
    (``road_coherence_cpm`` in model.kalman.likelihood) where roads differ.
    """

    gd_n0_m3: float = iso8608_gd_n0_m3("C")
    waviness: float = 2.0
    band_cpm: tuple[float, float] = (0.01, 5.0)
    coherence_cpm: float | None = 0.045

    def __post_init__(self) -> None:
        if not (np.isfinite(self.gd_n0_m3) and self.gd_n0_m3 > 0):
            raise ParameterError("gd_n0_m3",
                                 f"must be a finite positive number, got {self.gd_n0_m3!r}")
        if not (np.isfinite(self.waviness) and 1.0 <= self.waviness <= 3.0):
            raise ParameterError("waviness", f"must lie in [1, 3], got {self.waviness!r}")
        n_min, n_max = self.band_cpm
        if not 0 < n_min < ISO8608_N0_CPM < n_max:
            raise ParameterError("band_cpm",
                                 f"need 0 < n_min < n0 = 0.1 < n_max, got {self.band_cpm!r}")
        if self.coherence_cpm is not None and not (np.isfinite(self.coherence_cpm)
                                                   and self.coherence_cpm > 0):
            raise ParameterError("coherence_cpm",
                                 f"must be None or a positive number, got {self.coherence_cpm!r}")

    @classmethod
    def of_class(cls, road_class: str, waviness: float = 2.0) -> RoadModel:
        """The geometric-mean level of an ISO 8608 class (A-H)."""
        return cls(gd_n0_m3=iso8608_gd_n0_m3(road_class), waviness=waviness)


@dataclass(frozen=True)
class RoadBlock:
    """The four wheels' road in distance: ``dxi/dx = A xi + B eta``, ``z_r = C xi`` (corner order).

    ``A`` (n_r, n_r) 1/m, ``B`` (n_r, 4), ``C`` (4, n_r); ``eta`` (4,) unit white
    noise in x, one per component track: per axle the sum ``(z_L + z_R) / 2`` and
    the difference ``(z_L - z_R) / 2`` with coherence, else the two tracks.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    states: tuple[str, ...]

    @property
    def n_states(self) -> int:
        return self.A.shape[0]


def tilt_zeros_poles(alpha: float, band_cpm: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """Oustaloup's approximation of s^alpha on [w_b, w_h] = 2 pi band: zeros and poles (rad/m, < 0).

    With N = (pairs - 1) / 2, k = -N..N and r = w_h / w_b:
    zero_k = -w_b r^((k + N + (1 - alpha) / 2) / (2 N + 1)),
    pole_k = -w_b r^((k + N + (1 + alpha) / 2) / (2 N + 1)).
    """
    w_b, w_h = 2 * np.pi * np.asarray(band_cpm, dtype=float)
    n_half = (TILT_PAIRS - 1) // 2
    k = np.arange(-n_half, n_half + 1)
    r = w_h / w_b
    zeros = -w_b * r ** ((k + n_half + 0.5 * (1 - alpha)) / TILT_PAIRS)
    poles = -w_b * r ** ((k + n_half + 0.5 * (1 + alpha)) / TILT_PAIRS)
    return zeros, poles


def _zpk(road: RoadModel) -> tuple[np.ndarray, np.ndarray, float]:
    """Zeros, poles (rad/m) and gain of H(s) (module docstring)."""
    n_min, n_max = road.band_cpm
    b = 2 * np.pi * ISO8608_N0_CPM * np.sqrt(road.gd_n0_m3 / 2)
    poles = np.array([-2 * np.pi * n_min, -2 * np.pi * n_max])
    gain = b * 2 * np.pi * n_max
    zeros = np.array([])
    alpha = (2.0 - road.waviness) / 2
    if alpha != 0.0:
        tz, tp = tilt_zeros_poles(alpha, road.band_cpm)
        s0 = 2j * np.pi * ISO8608_N0_CPM  # T(j 2 pi n0) scaled to |T| = 1
        gain /= np.abs(np.prod((s0 - tz) / (s0 - tp)))
        zeros, poles = tz, np.concatenate([poles, tp])
    return zeros, poles, gain


def balanced_ss(zeros, poles, gain) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A strictly proper zpk filter as a real state space (A, B, C), diagonally balanced.

    scipy.signal.zpk2ss gives the companion form, whose entries span many decades;
    scipy.linalg.matrix_balance finds the diagonal T with T^-1 A T balanced, and
    (T^-1 A T, T^-1 B, C T) is the same filter.
    """
    A, B, C, D = signal.zpk2ss(zeros, poles, gain)
    if not np.allclose(D, 0.0):
        raise ValueError("the filter must be strictly proper")
    A_b, (t, _) = scipy.linalg.matrix_balance(np.real(A), permute=False, separate=True)
    return A_b, np.real(B) / t[:, None], np.real(C) * t[None, :]


def _coherence_factors(coherence_cpm: float) -> tuple[tuple, tuple]:
    """zpk of F_sum, F_diff with |F_sum|^2 = (1 + gamma) / 2, |F_diff|^2 = (1 - gamma) / 2.

    F_diff = (1/sqrt 2) s / (s + w_c), F_sum = (1/sqrt 2)(s + sqrt 2 w_c) / (s + w_c),
    w_c = 2 pi n_c (``coherence_cpm``): then |F_sum|^2 + |F_diff|^2 = 1 and the coherence
    |F_sum|^2 - |F_diff|^2 = 1 / (1 + (n / n_c)^2).
    """
    w_c = 2 * np.pi * coherence_cpm
    return ((np.array([-np.sqrt(2) * w_c]), np.array([-w_c]), 1 / np.sqrt(2)),
            (np.array([0.0]), np.array([-w_c]), 1 / np.sqrt(2)))


def road_block(road: RoadModel) -> RoadBlock:
    """The shaping filters of the four wheels' road as one balanced state space."""
    zeros, poles, gain = _zpk(road)
    mix: np.ndarray  # (4, 4): the four wheels' road from the components' outputs
    if road.coherence_cpm is None:
        components, mix, names = [balanced_ss(zeros, poles, gain)] * 4, np.eye(4), CORNERS
    else:
        axle = [balanced_ss(np.concatenate([zeros, z]), np.concatenate([poles, p]), gain * k)
                for z, p, k in _coherence_factors(road.coherence_cpm)]
        components, mix = axle * 2, np.kron(np.eye(2), [[1.0, 1.0], [1.0, -1.0]])
        names = ("front_sum", "front_difference", "rear_sum", "rear_difference")
    A = scipy.linalg.block_diag(*(c[0] for c in components))
    B = scipy.linalg.block_diag(*(c[1] for c in components))
    C = mix @ scipy.linalg.block_diag(*(c[2] for c in components))
    states = tuple(f"road_{name}_{j}" for name, c in zip(names, components)
                   for j in range(c[0].shape[0]))
    return RoadBlock(A=A, B=B, C=C, states=states)


def track_psd_m3(road: RoadModel, n_cpm) -> np.ndarray:
    """One-sided PSD of one wheel's track, G(n) = 2 |H(j 2 pi n)|^2, m^3; shape of n.

    (With coherence, sum and difference add up to the same: |F_sum|^2 + |F_diff|^2 = 1.)
    """
    zeros, poles, gain = _zpk(road)
    s = 2j * np.pi * np.asarray(n_cpm, dtype=float)[..., None]
    H = gain * np.prod(s - zeros, axis=-1) / np.prod(s - poles, axis=-1)
    return 2.0 * np.abs(H) ** 2


def track_coherence(road: RoadModel, n_cpm) -> np.ndarray:
    """Left-right coherence of one axle's tracks, 1 / (1 + (n / n_c)^2) (0 without coherence)."""
    n = np.asarray(n_cpm, dtype=float)
    if road.coherence_cpm is None:
        return np.zeros_like(n)
    return 1.0 / (1.0 + (n / road.coherence_cpm) ** 2)


def envelope_tracks(tracks: RoadTracks, road: RoadModel = RoadModel()) -> RoadTracks:
    """Synthesised tracks as the tyre sees them: the filter's enveloping roll-off applied.

    Z(n) -> Z(n) / (1 + j n / n_max) on the tracks' periodic grid (exact by FFT),
    slopes recomputed from the result. Tracks synthesised over a band reaching
    well past ``n_max`` (e.g. 0.01-50 cycles/m) then carry the same high-wavenumber
    spectrum as :func:`track_psd_m3`; a band cut sharply at ``n_max`` does not,
    and no low-order filter can match it.
    """
    n = tracks.z_m.shape[1]
    n_k = fft.rfftfreq(n, d=tracks.dx_m)
    spectrum = fft.rfft(tracks.z_m, axis=-1) / (1 + 1j * n_k / road.band_cpm[1])
    return RoadTracks(dx_m=tracks.dx_m, z_m=fft.irfft(spectrum, n=n, axis=-1),
                      dz_dx=fft.irfft(2j * np.pi * n_k * spectrum, n=n, axis=-1))
