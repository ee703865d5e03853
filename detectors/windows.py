"""Analysis windows: cut a vehicle's stream into fixed windows, decimate, judge usability.

A window is ``WINDOW_S`` = 30 s of data: long enough that the wheel-hop frequency is known to
under 2 % (Au's law ``sqrt(zeta / (2 pi f T))`` = 1.8 % at zeta 0.44, f 7 Hz, T 30 s; the tyre
stiffness ratio to about 4 %, so that a 35 % under-inflation, -24 % of k_t, stands 7 standard
deviations out in one window) and the body modes near 1 Hz to several percent, short enough
that speed and road stay roughly steady and that a large fault is confirmed within a minute of
its onset (the window that straddles the onset, then one whole window). Each channel is
low-pass filtered and resampled to ``ANALYSIS_RATE_HZ`` = 200 Hz (polyphase FIR,
``scipy.signal.resample_poly``): the fit uses 0.5-20 Hz only.

**Segments.** The identification averages Welch segments of ``SEGMENT_S`` = 8 s (hop 4 s:
six in a window). Stop-and-go driving is the rule in town, so a window is not refused for its
stops or its speed changes: each segment is used or not on its own,

* *moving*: its lowest speed is at least ``MIN_SPEED_KMH`` = 12 km/h (below, the tyre's
  contact patch swallows the short road waves that excite the wheel hop, model.sensors); for
  a car without a speed channel, judged from the data (below);
* *steady*: no channel's kurtosis above ``MAX_KURTOSIS`` (Gaussian road response: 3) nor
  crest factor above ``MAX_CREST`` within it (a single bump or pothole dominates it).

The speed may change within and between the segments used: the identification's road
spectrum follows the speeds of the samples used, weighted as Welch's window weights them.

A window is usable, or not with one reason, checked in this order on the raw samples:

* ``too_short``: less than the full window of every channel;
* ``no_speed``: the car has no speed channel and no corner carries both an accelerometer and
  a DTPS, so that the speed cannot be estimated (below);
* ``dropout``: a non-finite sample (the caller marks lost data with NaN);
* ``flatline``: a channel constant for ``FLATLINE_S`` or longer (a dead node);
* ``clipped``: a channel at its extreme value ``CLIP_SAMPLES`` times or more (a random
  signal reaches its exact maximum once; a saturated one sits on it);
* ``standstill``: less than one segment's time (8 s) above ``MOVING_SPEED_KMH`` = 5 km/h
  (without a speed channel: judged moving by the data, below);
* ``too_slow``: fewer than ``MIN_SEGMENTS`` = 2 moving segments;
* ``transient``: fewer than ``MIN_SEGMENTS`` segments both moving and steady.

**A car without a speed channel.** The road spectrum the fit needs is one of wavenumber, so
the speed sets its frequency axis; without a speed channel the identification estimates one
speed for the window's segments (detectors.identification, "Speed from the data"), and the
window is marked ``speed_estimated``. That estimate rests on the cross-spectrum of the
accelerometer and the DTPS of one corner (the phase between the front wheel's input, which
the DTPS sees, and the body's response to the front and the delayed rear inputs); from one
node alone it is ambiguous (on the project simulator an accelerometer alone put a 60 km/h
window at 51 km/h with a better likelihood than at the truth, a DTPS alone did not converge),
hence ``no_speed`` for a car with no corner that carries both.

*Moving* is then judged from the data, per block of ``SEGMENT_HOP_S`` = 4 s (a segment is
two consecutive blocks; a last block ends at the window's end): a block is moving when, for
every channel of the window, the **median** over the fit's band (0.5-20 Hz) of its Hann
periodogram divided by the node's white-noise floor (model.sensors.SensorNoise, the densities
the identification starts from) is at least ``MOVING_NOISE_RATIO`` = 4. Why this statistic:

* a standing car's channels are the nodes' noise: each bin's ratio is then exponentially
  distributed (one periodogram, 2 degrees of freedom), with median ln 2 = 0.69 and a standard
  error of the median of 0.11 over the band's 78 bins, so 4 stands 30 standard errors above;
* an idling engine adds tones, not a broadband floor: a four-cylinder's firing frequency (the
  second engine order, 25-33 Hz at 750-1000 rpm) lies above the band, and the tones that fall
  inside it (a three-cylinder's 1.5th order, about 19 Hz; first-order unbalance, 12-17 Hz;
  their harmonics) fill a few bins of the 78, which lift a median by a few percent, where
  they would lift a band-limited RMS by orders of magnitude;
* a rolling car excites the whole band through the road: on the project simulator at 12 km/h
  the blocks' median ratios are 10-30 on an ISO class A road (the smoothest class's geometric
  mean, 16e-6 m^3) and 40-130 on class B; they fall below 4 only under about 8 km/h on class
  A, 5 km/h on class B;
* the rule needs every channel: a node about twice as noisy as its specification (median 2.8)
  still reads a standing car as standing through its own channel, and a noisier one is
  outvoted by the window's other channels.

``moving_s`` is then the time the moving blocks cover (the baseline's progress counts it as
it counts the seconds above 5 km/h of a car with a speed channel), so ``standstill`` reads the
same rule. The segments' speed is not known here: the identification refuses a window whose
estimated speed is below 12 km/h (``too_slow``) or not determined (``no_speed``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from fractions import Fraction

import numpy as np
import scipy.signal
import scipy.stats

from model.parameters import CORNERS
from model.sensors import Channel, SensorNoise

WINDOW_S = 30.0
ANALYSIS_RATE_HZ = 200.0
#: Welch segment length, s (bin spacing 1/8 Hz), and the hop between segment starts (50 %).
SEGMENT_S = 8.0
SEGMENT_HOP_S = SEGMENT_S / 2
MIN_SEGMENTS = 2
#: Sample rate of the all-NaN speed that stands in for a car without a speed channel, Hz.
NO_SPEED_RATE_HZ = 1.0
#: The nodes a corner may carry, in the order of the identification's channels.
SENSORS = ("accelerometer", "tyre_pressure")
MOVING_SPEED_KMH = 5.0
#: A block is moving, for a car without a speed channel, when each channel's band periodogram has
#: a median of at least this many times the node's noise floor (module docstring).
MOVING_NOISE_RATIO = 4.0
#: The band of the moving rule, Hz (the identification's, detectors.identification.BAND_HZ).
MOVING_BAND_HZ = (0.5, 20.0)
MIN_SPEED_KMH = 12.0
#: Reasons that say only that data was missing: the detectors judged nothing in the window.
UNJUDGED = frozenset({"dropout", "too_short"})
MAX_KURTOSIS = 6.0
MAX_CREST = 7.0
FLATLINE_S = 0.5
CLIP_SAMPLES = 3


@dataclass(frozen=True, eq=False)
class Window:
    """One analysis window of a vehicle: data times [start_s, end_s), decimated channels.

    ``acceleration_ms2`` / ``pressure_kpa``: position -> (n,) at ``rate_hz``;
    ``speed_kmh``: the speed samples inside the window (as sent, e.g. 10 Hz);
    ``analysis_speed_kmh``: (n,) the speed interpolated to ``rate_hz``; ``segment_starts``:
    first sample (at ``rate_hz``) of each segment the identification uses (module docstring),
    empty when unusable. ``moving_s``: seconds with speed above 5 km/h. ``speed_estimated``: the
    car has no speed channel (``speed_kmh`` is empty and ``analysis_speed_kmh`` zeros); the
    window was judged moving from the data and the identification estimates its speed.
    """

    start_s: float
    end_s: float
    rate_hz: float
    acceleration_ms2: Mapping[str, np.ndarray]
    pressure_kpa: Mapping[str, np.ndarray]
    speed_kmh: np.ndarray
    analysis_speed_kmh: np.ndarray
    segment_starts: tuple[int, ...]
    usable: bool
    reason: str  #: "ok" or the first failed check (module docstring)
    moving_s: float
    speed_estimated: bool = False

    @property
    def positions(self) -> tuple[str, ...]:
        """Corners with an accelerometer or a tyre-pressure channel, in CORNERS order."""
        return tuple(p for p in CORNERS if p in self.acceleration_ms2 or p in self.pressure_kpa)

    def sensors_at(self, position: str) -> tuple[str, ...]:
        """The corner's channels, in SENSORS order."""
        return tuple(sensor for sensor, channels in zip(SENSORS, (self.acceleration_ms2,
                                                                  self.pressure_kpa))
                     if position in channels)

    def channel(self, sensor: str, position: str) -> np.ndarray:
        """(n,) the decimated samples of ``sensor`` (one of SENSORS) at ``position``."""
        return (self.acceleration_ms2, self.pressure_kpa)[SENSORS.index(sensor)][position]

    def to_dict(self) -> dict:
        """The window's summary (no samples), JSON-serialisable."""
        v = self.speed_kmh
        return {"start_s": self.start_s, "end_s": self.end_s, "usable": self.usable,
                "reason": self.reason, "moving_s": self.moving_s,
                "mean_speed_kmh": float(v.mean()) if v.size else None,
                "speed_estimated": self.speed_estimated,
                "segments": len(self.segment_starts), "positions": list(self.positions)}


def _blocks(samples: np.ndarray, rate_hz: float, n_windows: int, window_s: float) -> np.ndarray:
    """(n_windows, n_per_window) with NaN where the stream ended (too short)."""
    n = int(round(window_s * rate_hz))
    out = np.full(n_windows * n, np.nan)
    m = min(samples.size, out.size)
    out[:m] = samples[:m]
    return out.reshape(n_windows, n)


def _longest_constant_run(x: np.ndarray) -> np.ndarray:
    """Longest run of equal consecutive samples per row, (rows,) samples."""
    same = np.diff(x, axis=1) == 0
    # run lengths by cumulative counts reset at each change
    idx = np.arange(same.shape[1])
    last_change = np.maximum.accumulate(np.where(~same, idx, -1), axis=1)
    return (idx - last_change).max(axis=1, initial=0) + 1


def segment_grid(n_per_window: int, rate_hz: float) -> tuple[np.ndarray, int]:
    """(starts, n_per_segment): the first sample of every segment that fits the window."""
    n_seg = int(round(SEGMENT_S * rate_hz))
    hop = int(round(SEGMENT_HOP_S * rate_hz))
    return np.arange(0, n_per_window - n_seg + 1, hop), n_seg


def _segments(x: np.ndarray, starts: np.ndarray, n_seg: int) -> np.ndarray:
    """(n_windows, n_segments, n_seg) views of x (n_windows, n)."""
    return np.lib.stride_tricks.sliding_window_view(x, n_seg, axis=1)[:, starts]


def _block_starts(n_per_window: int, rate_hz: float) -> tuple[np.ndarray, int]:
    """(starts, n_per_block) of the moving rule's blocks: every ``SEGMENT_HOP_S`` from the
    window's start (segment k is blocks k and k + 1), then one that ends at the window's end."""
    n_block = int(round(SEGMENT_HOP_S * rate_hz))
    starts = np.arange(0, n_per_window - n_block + 1, n_block)
    if starts[-1] + n_block < n_per_window:
        starts = np.append(starts, n_per_window - n_block)
    return starts, n_block


def moving_from_data(decimated: Mapping[tuple[str, str], np.ndarray], rate_hz: float,
                     noise: SensorNoise = SensorNoise()) -> tuple[np.ndarray, np.ndarray]:
    """The moving rule of a car without a speed channel (module docstring) on the decimated
    channels ``(sensor, position) -> (n_windows, n)`` at ``rate_hz``: (segments moving
    (n_windows, n_segments) bool, moving_s (n_windows,) the time the moving blocks cover)."""
    floor = {"accelerometer": noise.accelerometer_ms2_rthz, "tyre_pressure": noise.dtps_kpa_rthz}
    n = next(iter(decimated.values())).shape[1]
    starts, n_block = _block_starts(n, rate_hz)
    above_floor = []
    for (sensor, _), y in decimated.items():
        # one-sided periodogram of white noise of density d: d^2 in expectation
        f, P = scipy.signal.periodogram(_segments(y, starts, n_block), fs=rate_hz, window="hann",
                                        detrend="constant", axis=-1)
        band = (f >= MOVING_BAND_HZ[0]) & (f <= MOVING_BAND_HZ[1])
        median = np.median(P[..., band], axis=-1)
        above_floor.append(median >= MOVING_NOISE_RATIO * floor[sensor] ** 2)
    moving = np.logical_and.reduce(above_floor)
    covered = np.zeros((moving.shape[0], n), bool)
    for b, i in enumerate(starts):
        covered[:, i:i + n_block] |= moving[:, b:b + 1]
    seg_starts, _ = segment_grid(n, rate_hz)
    n_seg = seg_starts.size
    return moving[:, :n_seg] & moving[:, 1:n_seg + 1], covered.sum(axis=1) / rate_hz


def _reasons(raw: list[tuple[np.ndarray, float]], decimated: list[np.ndarray],
             speed: np.ndarray, speed_known: bool, speed_estimable: bool, moving_s: np.ndarray,
             moving: np.ndarray, starts: np.ndarray, n_seg: int) -> tuple[np.ndarray, np.ndarray]:
    """The reason string per window (module docstring), (n_windows,), and which segments the
    identification uses, (n_windows, n_segments) bool; ``speed_known``: the stream has a speed
    channel; ``speed_estimable``: without one, a corner carries both nodes; ``moving``
    (n_windows, n_segments): the segments judged moving, of ``n_seg`` samples from ``starts``."""
    n_w = speed.shape[0]
    reason = np.full(n_w, "ok", dtype=object)

    def mark(condition, why):
        reason[(reason == "ok") & condition] = why

    incomplete = np.zeros(n_w, bool)
    nonfinite = np.zeros(n_w, bool)
    for x, _ in raw + ([(speed, 0.0)] if speed_known else []):
        incomplete |= np.isnan(x[:, -1])
        nonfinite |= ~np.isfinite(x).all(axis=1)
    mark(incomplete, "too_short")
    mark(np.full(n_w, not (speed_known or speed_estimable)), "no_speed")
    mark(nonfinite, "dropout")
    for x, rate in raw:
        mark(_longest_constant_run(x) >= FLATLINE_S * rate, "flatline")
    for x, _ in raw:
        peak = np.nanmax(np.abs(x), axis=1, keepdims=True)
        mark((np.abs(x) >= peak * (1 - 1e-9)).sum(axis=1) >= CLIP_SAMPLES, "clipped")
    mark(moving_s < SEGMENT_S, "standstill")
    steady = np.ones_like(moving)
    for y in decimated:
        y = _segments(np.nan_to_num(y), starts, n_seg)
        y = y - y.mean(axis=-1, keepdims=True)
        rms = np.sqrt((y**2).mean(axis=-1)) + 1e-300
        kurt = scipy.stats.kurtosis(y, axis=-1, fisher=False)
        steady &= (kurt <= MAX_KURTOSIS) & (np.abs(y).max(axis=-1) / rms <= MAX_CREST)
    mark(moving.sum(axis=1) < MIN_SEGMENTS, "too_slow")
    used = moving & steady
    mark(used.sum(axis=1) < MIN_SEGMENTS, "transient")
    return reason, used & (reason == "ok")[:, None]


def _analysis_speed(speed: np.ndarray, speed_rate_hz: float, n: int, rate_hz: float) -> np.ndarray:
    """(n_windows, n) the speed blocks (n_windows, m) interpolated linearly to ``rate_hz``."""
    t_speed = np.arange(speed.shape[1]) / speed_rate_hz
    t = np.arange(n) / rate_hz
    return np.stack([np.interp(t, t_speed, np.nan_to_num(v)) for v in speed])


def analysis_windows(stream, window_s: float = WINDOW_S,
                     analysis_rate_hz: float = ANALYSIS_RATE_HZ,
                     noise: SensorNoise = SensorNoise()) -> list[Window]:
    """Cut ``stream`` (a :class:`model.sensors.SensorStream`: channels in m/s2, kPa, km/h) into
    consecutive windows of ``window_s`` from its start, decimated to ``analysis_rate_hz``.

    The last window is kept even when incomplete (marked ``too_short``), so that the caller
    knows how far the data was judged. Corners analysed: those with an accelerometer, a
    tyre-pressure channel or both. ``noise``: the nodes' specification, whose noise floor the
    moving rule of a car without a speed channel reads against. Vectorised over windows.
    """
    durations = [ch.duration_s for ch in stream.channels]
    n_windows = max(1, int(np.ceil(max(durations) / window_s - 1e-9)))
    speed_known = any(ch.sensor == "speed" for ch in stream.channels)
    speed_ch = (stream.channel("speed") if speed_known
                else Channel("speed", None, NO_SPEED_RATE_HZ, "km/h", np.array([np.nan])))
    speed = _blocks(np.asarray(speed_ch.samples, float), speed_ch.sample_rate_hz, n_windows,
                    window_s)
    have = {(ch.sensor, ch.position) for ch in stream.channels}
    raw, decimated = [], {}
    for p in stream.positions:
        for sensor in SENSORS:
            if (sensor, p) not in have:
                continue
            ch = stream.channel(sensor, p)
            x = _blocks(np.asarray(ch.samples, float), ch.sample_rate_hz, n_windows, window_s)
            raw.append((x, ch.sample_rate_hz))
            ratio = Fraction(analysis_rate_hz / ch.sample_rate_hz).limit_denominator(1000)
            decimated[sensor, p] = scipy.signal.resample_poly(np.nan_to_num(x), ratio.numerator,
                                                              ratio.denominator, axis=1)
    n_analysis = int(round(window_s * analysis_rate_hz))
    analysis_speed = _analysis_speed(speed, speed_ch.sample_rate_hz, n_analysis, analysis_rate_hz)
    starts, n_seg = segment_grid(n_analysis, analysis_rate_hz)
    if speed_known:
        moving_s = (np.nan_to_num(speed) > MOVING_SPEED_KMH).sum(axis=1) / speed_ch.sample_rate_hz
        moving = _segments(analysis_speed, starts, n_seg).min(axis=-1) >= MIN_SPEED_KMH
    else:
        moving, moving_s = moving_from_data(decimated, analysis_rate_hz, noise)
    speed_estimable = any(set(SENSORS) <= {s for s, q in have if q == p} for p in stream.positions)
    reason, used = _reasons(raw, list(decimated.values()), speed, speed_known, speed_estimable,
                            moving_s, moving, starts, n_seg)
    out = []
    for w in range(n_windows):
        start = stream.start_s + w * window_s
        out.append(Window(
            start_s=start, end_s=start + window_s, rate_hz=analysis_rate_hz,
            acceleration_ms2={p: y[w] for (sensor, p), y in decimated.items()
                              if sensor == "accelerometer"},
            pressure_kpa={p: y[w] for (sensor, p), y in decimated.items()
                          if sensor == "tyre_pressure"},
            speed_kmh=speed[w][np.isfinite(speed[w])], analysis_speed_kmh=analysis_speed[w],
            segment_starts=tuple(int(i) for i in starts[used[w]]), usable=reason[w] == "ok",
            reason=str(reason[w]), moving_s=float(moving_s[w]), speed_estimated=not speed_known))
    return out
