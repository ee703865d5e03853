"""Modal analysis of the 7-DOF model: frequencies, damping ratios, shapes, labels.

Two different sets of frequencies, easily confused:

* the **undamped (normal) modes** solve ``K phi = w^2 M phi`` (scipy.linalg.eigh):
  the car with its dampers removed. For the study's table 0.582, 1.111, 1.507
  and 7.76-7.88 Hz. :func:`normal_modes`, :func:`undamped_modes`.
* the **damped modes** are the eigenpairs of the state matrix A: each
  under-damped mode is a conjugate pair ``lambda = -zeta w_n +/- j w_n sqrt(1 - zeta^2)``::

      w_n = |lambda|,  zeta = -Re(lambda) / |lambda|,  f_d = Im(lambda) / (2 pi)

  ``|lambda| / 2 pi`` is the damped mode's natural frequency. It equals an
  undamped frequency only when the damping is proportional (C a combination of
  M and K); the car's dampers are not, and heavy damping (zeta near 0.5) moves
  ``|lambda|`` well away: 1.664 Hz for the study's heave mode against the undamped
  1.507 Hz. :func:`modes`.

A mode is
labelled by where its kinetic energy ``|phi_j|^2 M_jj`` sits: ``heave``,
``pitch`` or ``roll`` for the body; ``wheel_hop_<corner>`` for one wheel, or
``<axle>_axle_hop`` / ``<axle>_axle_tramp`` when both wheels of an axle move
together in phase / in anti-phase (symmetric axles).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from .parameters import CORNERS, VehicleParameters
from .system import second_order, state_space

#: The labels of the body modes (the others are the wheels').
BODY_MODES = ("heave", "pitch", "roll")
_AXLES = {"front": (0, 1), "rear": (2, 3)}


@dataclass(frozen=True)
class Mode:
    """One vibration mode of the vehicle."""

    label: str
    frequency_hz: float  #: damped frequency Im(lambda) / 2 pi (0 if over-damped)
    natural_frequency_hz: float  #: |lambda| / 2 pi (not the undamped frequency: module doc)
    damping_ratio: float  #: -Re(lambda) / |lambda|
    shape: np.ndarray  #: (7,) complex displacement shape, largest entry 1
    energy_share: np.ndarray  #: (7,) share of kinetic energy per coordinate, sums to 1


def label_mode(shape: np.ndarray, masses: np.ndarray) -> str:
    """The dominant motion of a mode shape (7,) given the diagonal masses (7,)."""
    energy = np.abs(shape) ** 2 * masses
    energy = energy / energy.sum()
    if energy[:3].sum() >= energy[3:].sum():
        return BODY_MODES[int(np.argmax(energy[:3]))]
    wheels = energy[3:] / energy[3:].sum()
    main = int(np.argmax(wheels))
    for axle, (a, b) in _AXLES.items():
        if main in (a, b) and min(wheels[a], wheels[b]) > 0.25 * max(wheels[a], wheels[b]):
            in_phase = np.real(shape[3 + a] * np.conj(shape[3 + b])) > 0
            return f"{axle}_axle_{'hop' if in_phase else 'tramp'}"
    return f"wheel_hop_{CORNERS[main]}"


def modes(params: VehicleParameters) -> list[Mode]:
    """The seven damped modes of ``params`` (eigenvalues of A) sorted by |lambda|.

    Over-damped modes (real eigenvalue pairs) are reported once, with
    ``frequency_hz`` 0, w_n = sqrt(lambda_1 lambda_2) and zeta = -(l1 + l2) / (2 w_n).
    """
    masses = np.diag(second_order(params).M)
    lam, vec = np.linalg.eig(state_space(params).A)
    out: list[Mode] = []
    oscillatory = lam.imag > 1e-9
    for eigenvalue, v in zip(lam[oscillatory], vec[:, oscillatory].T):
        w_n = abs(eigenvalue)
        out.append(_mode(v[:7], masses, eigenvalue.imag / (2 * np.pi), w_n,
                         -eigenvalue.real / w_n))
    real_idx = np.flatnonzero(np.abs(lam.imag) <= 1e-9)
    if real_idx.size:
        out += _overdamped(lam[real_idx].real, vec[:7, real_idx].real, masses)
    return sorted(out, key=lambda m: m.natural_frequency_hz)


def _mode(shape, masses, f_d_hz, w_n, zeta) -> Mode:
    shape = shape / shape[np.argmax(np.abs(shape))]
    energy = np.abs(shape) ** 2 * masses
    return Mode(label_mode(shape, masses), float(f_d_hz), float(w_n / (2 * np.pi)),
                float(zeta), shape, energy / energy.sum())


def _overdamped(lam: np.ndarray, shapes: np.ndarray, masses: np.ndarray) -> list[Mode]:
    """Pair real eigenvalues by shape similarity (MAC) into over-damped modes."""
    remaining = list(range(lam.size))
    out = []
    while len(remaining) >= 2:
        i = remaining.pop(0)
        mac = [abs(shapes[:, i] @ shapes[:, j]) ** 2
               / ((shapes[:, i] @ shapes[:, i]) * (shapes[:, j] @ shapes[:, j])) for j in remaining]
        j = remaining.pop(int(np.argmax(mac)))
        w_n = np.sqrt(lam[i] * lam[j])
        out.append(_mode(shapes[:, i].astype(complex), masses, 0.0, w_n,
                         -(lam[i] + lam[j]) / (2 * w_n)))
    return out


def undamped_modes(params: VehicleParameters) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies (7,) in Hz and mass-normalised shapes (7, 7) of K phi = w^2 M phi."""
    sys2 = second_order(params)
    w2, phi = scipy.linalg.eigh(sys2.K, sys2.M)
    return np.sqrt(w2) / (2 * np.pi), phi


@dataclass(frozen=True)
class NormalMode:
    """One undamped mode: an eigenpair of (K, M)."""

    label: str
    frequency_hz: float  #: w / 2 pi with K phi = w^2 M phi
    shape: np.ndarray  #: (7,) real, mass-normalised (phi' M phi = 1)
    energy_share: np.ndarray  #: (7,) share of kinetic energy per coordinate, sums to 1


def normal_modes(params: VehicleParameters) -> list[NormalMode]:
    """The seven undamped modes of ``params``, ascending, labelled as the damped ones are."""
    masses = np.diag(second_order(params).M)
    f_hz, phi = undamped_modes(params)
    energy = phi ** 2 * masses[:, None]
    return [NormalMode(label_mode(phi[:, j], masses), float(f_hz[j]), phi[:, j],
                       energy[:, j] / energy[:, j].sum()) for j in range(f_hz.size)]
