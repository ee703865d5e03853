"""Ride comfort after ISO 2631-1:1997: the W_k weighting, weighted RMS, MTVV, comfort bands.

The vertical weighting W_k (Annex A) is a product of four analogue sections in
p = j 2 pi f, with w_i = 2 pi f_i:

    band limiting   H_h = 1 / (1 + sqrt(2) w1 / p + (w1 / p)^2)          f1 = 0.4 Hz
                    H_l = 1 / (1 + sqrt(2) p / w2 + (p / w2)^2)          f2 = 100 Hz
    a-v transition  H_t = (1 + p / w3) / (1 + p / (Q4 w4) + (p / w4)^2)  f3 = f4 = 12.5 Hz,
                                                                         Q4 = 0.63
    upward step     H_s = (w5 / w6)^2 (1 + p / (Q5 w5) + (p / w5)^2)
                                     / (1 + p / (Q6 w6) + (p / w6)^2)    f5 = 2.37 Hz,
                                                                         f6 = 3.35 Hz,
                                                                         Q5 = Q6 = 0.91

(The step must go from f5 = 2.37 to f6 = 3.35 Hz: with f5 = f6 it would be 1
and the weighting would miss the standard's Table 3 by a factor 2 below 2 Hz.)

A sampled record is weighted in the frequency domain by default: the record,
zero-padded so the filter's memory (the 0.4 Hz high-pass decays as
exp(-1.78 t/s)) dies out, is multiplied by W_k(f) at the FFT bins. That is the
analogue filter started at rest at the first sample, band-limited to the
Nyquist frequency, exact at any sampling rate: 2e-8 of the impulse response is
lost to the finite padding; steady sines come out within 1e-6 of A |W_k| / sqrt(2)
up to 20 Hz at 100 Hz sampling (1e-4 at 45 Hz), within 1e-9 at 1 kHz sampling.
:func:`wk_sos` gives a causal filter by the bilinear transform for streams; it is
good only well above 100 Hz sampling.

The weighted RMS a_w is the comfort measure; ISO 2631-1 Annex C.2.3 names the
reactions to it in overlapping bands (m/s^2).

The basic method (a_w) is not enough for shocks, and a bump is one. Section 6.2.1
asks for more where the crest factor exceeds 9; section 6.3.3 where either ratio
of the additional measures to it exceeds its limit::

    MTVV / a_w > 1.5                  MTVV = max of the 1 s running RMS (6.3.1)
    VDV / (a_w T^(1/4)) > 1.75        VDV = (integral a_w(t)^4 dt)^(1/4), m/s^1.75 (6.3.2)

with T the duration of the measurement. :class:`ComfortReport` carries all of
them and the verdict ``additional_methods_required`` with its reasons.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import fft, signal

from model.parameters import ParameterError

# --- the W_k weighting ------------------------------------------------------------------

F1_HZ, F2_HZ = 0.4, 100.0
F3_HZ, F4_HZ, Q4 = 12.5, 12.5, 0.63
F5_HZ, Q5, F6_HZ, Q6 = 2.37, 0.91, 3.35, 0.91
_Q1 = 1.0 / np.sqrt(2.0)
#: Zero padding for frequency-domain weighting, s: exp(-1.78 * 10) ~ 2e-8 of the slowest mode left.
_PAD_S = 10.0


def wk_sections() -> list[tuple[np.ndarray, np.ndarray]]:
    """The four analogue sections of W_k as (b, a) polynomials in s (rad/s), highest power first.

    Order: high-pass, low-pass, acceleration-velocity transition, upward step.
    """
    w1, w2, w3, w4, w5, w6 = 2 * np.pi * np.array([F1_HZ, F2_HZ, F3_HZ, F4_HZ, F5_HZ, F6_HZ])
    return [
        (np.array([1.0, 0.0, 0.0]), np.array([1.0, w1 / _Q1, w1**2])),
        (np.array([0.0, 0.0, w2**2]), np.array([1.0, w2 / _Q1, w2**2])),
        (np.array([0.0, w4**2 / w3, w4**2]), np.array([1.0, w4 / Q4, w4**2])),
        (np.array([1.0, w5 / Q5, w5**2]), np.array([1.0, w6 / Q6, w6**2])),
    ]


def wk_response(f_hz) -> np.ndarray:
    """W_k(j 2 pi f) = H_h H_l H_t H_s, complex, dimensionless; shape of ``f_hz``."""
    s = 2j * np.pi * np.asarray(f_hz, dtype=float)
    return np.prod([np.polyval(b, s) / np.polyval(a, s) for b, a in wk_sections()], axis=0)


def wk_sos(fs_hz: float) -> np.ndarray:
    """Causal digital W_k, (4, 6) second-order sections, by the bilinear transform.

    Each section is prewarped at its own corner (w1, w2, w4, sqrt(w5 w6)); a corner
    at or above Nyquist is transformed without prewarping. Against the analogue
    W_k up to min(80 Hz, 0.45 fs): 0.12 dB / 1.2 deg at 1 kHz, 0.8 dB at 400 Hz,
    but 0.75 dB at 20 Hz and 25 dB at 45 Hz for 100 Hz sampling: for records
    use :func:`wk_weight` (exact at any rate).
    """
    corners = 2 * np.pi * np.array([F1_HZ, F2_HZ, F4_HZ, np.sqrt(F5_HZ * F6_HZ)])
    sos = []
    for (b, a), w0 in zip(wk_sections(), corners):
        # H(s) -> H(s / k) with k = w_d / w0, w_d = 2 fs tan(w0 / 2 fs): exact at w0 after warping
        k = 2 * fs_hz * np.tan(w0 / (2 * fs_hz)) / w0 if w0 < 0.9 * np.pi * fs_hz else 1.0
        bz, az = signal.bilinear(b * k ** np.arange(3), a * k ** np.arange(3), fs=fs_hz)
        sos.append(np.concatenate([bz, az]))
    return np.array(sos)


def wk_weight(acc_ms2, fs_hz: float, method: str = "fft") -> np.ndarray:
    """W_k-weighted acceleration a_w(t), m/s^2, same shape as ``acc_ms2`` (time on the last axis).

    ``method="fft"``: a_w = IFFT(W_k(f_k) FFT(a)) on the record zero-padded by 10 s
    (exact up to Nyquist; the record is taken as zero before its start).
    ``method="sos"``: the causal bilinear filter of :func:`wk_sos`.
    """
    acc = np.asarray(acc_ms2, dtype=float)
    if method == "sos":
        return signal.sosfilt(wk_sos(fs_hz), acc, axis=-1)
    if method != "fft":
        raise ParameterError("method", f"unknown weighting method {method!r}; known: fft, sos")
    n = acc.shape[-1]
    n_fft = fft.next_fast_len(n + int(np.ceil(_PAD_S * fs_hz)), real=True)
    f_hz = fft.rfftfreq(n_fft, d=1.0 / fs_hz)
    return fft.irfft(fft.rfft(acc, n=n_fft, axis=-1) * wk_response(f_hz), n=n_fft, axis=-1)[..., :n]


# --- RMS, running RMS, MTVV, crest factor ------------------------------------------------

def rms(x, axis: int = -1) -> np.ndarray:
    """Root mean square sqrt(mean(x^2)) along ``axis`` (units of x)."""
    x = np.asarray(x, dtype=float)
    return np.sqrt(np.mean(x * x, axis=axis))


def wk_rms(acc_ms2, fs_hz: float) -> np.ndarray:
    """Full-record weighted RMS a_w = sqrt(mean(a_w(t)^2)), m/s^2 (ISO 2631-1 eq. 1); leading
    axes kept."""
    return rms(wk_weight(acc_ms2, fs_hz))


def running_rms(x, fs_hz: float, integration_s: float = 1.0) -> np.ndarray:
    """Running RMS with linear integration (ISO 2631-1 6.3.1, eq. 2), units of x.

        a(t0) = sqrt(1/tau integral_{t0 - tau}^{t0} x(t)^2 dt),  tau = ``integration_s``

    over N = round(tau fs) samples; element m covers samples m .. m + N - 1, so the
    output has n - N + 1 values along the last axis (full windows only).
    """
    x = np.asarray(x, dtype=float)
    n_win = int(round(integration_s * fs_hz))
    if not 1 <= n_win <= x.shape[-1]:
        raise ParameterError("integration_s",
                             f"{integration_s} s is {n_win} samples; the record has {x.shape[-1]}")
    c = np.cumsum(x * x, axis=-1)
    c = np.concatenate([np.zeros(c.shape[:-1] + (1,)), c], axis=-1)
    return np.sqrt(np.maximum(c[..., n_win:] - c[..., :-n_win], 0.0) / n_win)


def mtvv(x, fs_hz: float, integration_s: float = 1.0) -> np.ndarray:
    """Maximum transient vibration value, max over t0 of the running RMS (ISO 2631-1 eq. 3),
    units of x."""
    return running_rms(x, fs_hz, integration_s).max(axis=-1)


def vdv(x, fs_hz: float) -> np.ndarray:
    """Vibration dose value (ISO 2631-1 6.3.2, eq. 4): (integral x^4 dt)^(1/4), m/s^1.75 for x
    in m/s^2, the integral over the record as a sum of samples / fs."""
    x = np.asarray(x, dtype=float)
    return (np.sum(x ** 4, axis=-1) / fs_hz) ** 0.25


def crest_factor(x) -> np.ndarray:
    """Crest factor max|x| / rms(x) along the last axis (ISO 2631-1 6.2.1: of the weighted
    signal)."""
    x = np.asarray(x, dtype=float)
    return np.abs(x).max(axis=-1) / rms(x)


# --- comfort bands ----------------------------------------------------------------------

#: ISO 2631-1 C.2.3 reactions and their published ranges of a_w, m/s^2, each [low, high).
COMFORT_BANDS: tuple[tuple[str, float, float], ...] = (
    ("not uncomfortable", 0.0, 0.315),
    ("a little uncomfortable", 0.315, 0.63),
    ("fairly uncomfortable", 0.5, 1.0),
    ("uncomfortable", 0.8, 1.6),
    ("very uncomfortable", 1.25, 2.5),
    ("extremely uncomfortable", 2.0, np.inf),
)


@dataclass(frozen=True)
class ComfortBand:
    """The C.2.3 bands an RMS value falls in (one, or two where the published bands overlap).

    ``label``: the band's name, or "<lower> to <upper>" in an overlap, e.g.
    "a little uncomfortable to fairly uncomfortable" for 0.5 <= a_w < 0.63 m/s^2.
    """

    label: str
    bands: tuple[str, ...]


def comfort_band(rms_ms2: float) -> ComfortBand:
    """ISO 2631-1 C.2.3 reaction to a weighted RMS ``rms_ms2`` (m/s^2, >= 0); bands are
    [low, high)."""
    if not (np.isfinite(rms_ms2) and rms_ms2 >= 0):
        raise ParameterError("rms_ms2", f"must be a finite number >= 0, got {rms_ms2!r}")
    bands = tuple(name for name, low, high in COMFORT_BANDS if low <= rms_ms2 < high)
    label = " to ".join((bands[0], bands[-1])) if len(bands) > 1 else bands[0]
    return ComfortBand(label=label, bands=bands)


# --- one report -------------------------------------------------------------------------

#: ISO 2631-1 limits of the basic method: crest factor (6.2.1) and the 6.3.3 ratios.
CREST_FACTOR_LIMIT = 9.0
MTVV_RATIO_LIMIT = 1.5
VDV_RATIO_LIMIT = 1.75

@dataclass(frozen=True)
class ComfortReport:
    """Comfort figures of one vertical acceleration record over one window.

    ``rms_ms2``: unweighted RMS; ``wk_rms_ms2``: W_k-weighted RMS a_w; ``band``: the
    C.2.3 reaction to a_w; ``window_s``: (start, end) in s from the first sample, the
    samples [start, end) the figures are taken over; ``mtvv_ms2``: maximum 1 s running
    RMS of a_w in the window (nan if the window is shorter than 1 s); ``crest_factor``:
    max|a_w| / a_w in the window; ``vdv_ms175``: VDV of a_w over the window;
    ``mtvv_ratio`` MTVV / a_w and ``vdv_ratio`` VDV / (a_w T^(1/4)), T the window's
    length; ``additional_methods_required``: whether ISO 2631-1 (6.2.1, 6.3.3) says the
    basic method a_w is not enough, with ``reasons`` naming each limit exceeded.
    """

    rms_ms2: float
    wk_rms_ms2: float
    band: ComfortBand
    window_s: tuple[float, float]
    mtvv_ms2: float
    crest_factor: float
    vdv_ms175: float
    mtvv_ratio: float
    vdv_ratio: float
    reasons: tuple[str, ...]

    @property
    def additional_methods_required(self) -> bool:
        """ISO 2631-1's verdict on the basic method: True if any limit is exceeded."""
        return bool(self.reasons)

    def as_dict(self) -> dict:
        """A JSON-ready dict with unit-suffixed keys."""
        return {"rms_ms2": self.rms_ms2, "wk_rms_ms2": self.wk_rms_ms2,
                "comfort": self.band.label, "wk_mtvv_ms2": self.mtvv_ms2,
                "crest_factor": self.crest_factor, "wk_vdv_ms175": self.vdv_ms175,
                "mtvv_ratio": self.mtvv_ratio, "vdv_ratio": self.vdv_ratio,
                "additional_methods_required": self.additional_methods_required,
                "reasons": list(self.reasons)}


def basic_method_limits(crest: float, mtvv_ratio: float, vdv_ratio: float) -> tuple[str, ...]:
    """The ISO 2631-1 limits of the basic method that are exceeded, as sentences (nan: not)."""
    checks = ((crest, CREST_FACTOR_LIMIT, "crest factor", "6.2.1"),
              (mtvv_ratio, MTVV_RATIO_LIMIT, "MTVV/a_w", "6.3.3"),
              (vdv_ratio, VDV_RATIO_LIMIT, "VDV/(a_w T^1/4)", "6.3.3"))
    return tuple(f"{name} {value:.2f} > {limit:g} (ISO 2631-1 {section})"
                 for value, limit, name, section in checks if value > limit)


def comfort_report(acc_ms2, fs_hz: float, window: tuple[float, float] | None = None
                   ) -> ComfortReport:
    """Comfort report of ``acc_ms2`` ((n,) m/s^2 sampled at ``fs_hz``) over ``window``.

    The weighting runs over the whole record (so its start-up lies outside a later
    window); all figures are then taken over the samples with t0 <= t < t1, t = k / fs.
    ``window=None`` is the whole record.
    """
    acc = np.asarray(acc_ms2, dtype=float)
    if acc.ndim != 1 or acc.size == 0:
        raise ParameterError("acc_ms2", f"must be a non-empty 1-D record, got shape {acc.shape}")
    if window is None:
        i0, i1 = 0, acc.size
    else:
        t0, t1 = window
        i0, i1 = int(np.ceil(t0 * fs_hz - 1e-9)), int(np.ceil(t1 * fs_hz - 1e-9))
        if not 0 <= i0 < i1 <= acc.size:
            raise ParameterError("window", f"{window!r} s is not inside the record of "
                                           f"{acc.size / fs_hz} s")
    a_w = wk_weight(acc, fs_hz)[i0:i1]
    a_w_rms = float(rms(a_w))
    one_second = int(round(fs_hz))
    peak_1s = float(mtvv(a_w, fs_hz)) if a_w.size >= one_second else float("nan")
    dose = float(vdv(a_w, fs_hz))
    crest = float(crest_factor(a_w))
    with np.errstate(divide="ignore", invalid="ignore"):
        mtvv_ratio = float(np.divide(peak_1s, a_w_rms))
        vdv_ratio = float(np.divide(dose, a_w_rms * (a_w.size / fs_hz) ** 0.25))
    return ComfortReport(
        rms_ms2=float(rms(acc[i0:i1])),
        wk_rms_ms2=a_w_rms,
        band=comfort_band(a_w_rms),
        window_s=(i0 / fs_hz, i1 / fs_hz),
        mtvv_ms2=peak_1s,
        crest_factor=crest,
        vdv_ms175=dose,
        mtvv_ratio=mtvv_ratio,
        vdv_ratio=vdv_ratio,
        reasons=basic_method_limits(crest, mtvv_ratio, vdv_ratio),
    )
