"""From stored batches to the detectors' stream: runs of contiguous data and spliced channels.

Data time in the detectors is seconds since the Unix epoch (float64 keeps microseconds).

* **Contiguity.** Batches are taken in data order from ``analyzed_through`` (the cursor) on.
  A batch continues the run when it starts no later than ``SPLICE_TOLERANCE_S`` after the
  run's data end (gateway clock jitter); otherwise a **gap** ends the run.
* **Whole windows.** A run is analysed in whole windows of ``WINDOW_S`` from its start; the
  rest waits for more data. So a window is analysed only when the data through its end is
  contiguous, and the same data always gives the same windows.
* **Final gaps.** A gap is final once the stored data reaches ``GAP_FINAL_S`` of data time
  beyond it (a lost batch, or the car was parked): the run's tail, shorter than a window, is
  judged ``too_short`` and the next run starts at the first batch after the gap. Until then the
  worker waits, so a batch arriving late within that margin fills the gap.
* **Late batches.** A batch that arrives after the data time it covers was analysed (or judged)
  is *late*: contiguous late batches, with the batches behind the cursor that no judged window
  used yet, form runs of their own (:func:`plan_late_runs`), closed (nothing later can join
  them), at the corners whose accelerometer or DTPS nodes they carry and only over the data no
  window has judged yet at that corner, analysed when they arrive with the state carried on,
  so the detectors see them after the data analysed before and never see data twice (a late
  speed-only batch is context: it analyses nothing by itself); ``analyzed_through`` does not
  move back.
* **Judged windows.** A window is *judged* when the detectors saw all of its data; ``dropout``
  and ``too_short`` (``detectors.windows.UNJUDGED``) say only that data was missing, so such a
  row never replaces a stored window, and a batch counts as used (the analysis ledger, which
  retention reads) only once a judged window covers some of its data.

Channels are placed on the run's sample grid by their start times (no drift from splicing);
holes up to ``SPLICE_TOLERANCE_S`` are bridged by linear interpolation, longer ones (a node
missing from some batches) stay NaN, which the detectors judge as ``dropout``.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Mapping, Sequence, Set
from dataclasses import dataclass

import numpy as np

from app.ingest.repository import ChannelSegment
from app.ingest.schemas import CLOCK_JITTER_S
from detectors.windows import WINDOW_S
from model.sensors import SPEED_RATE_HZ, Channel, SensorStream

EPOCH = dt.datetime(1970, 1, 1, tzinfo=dt.UTC)
#: Largest step between one batch's data end and the next one's start spliced back to back, s.
SPLICE_TOLERANCE_S = CLOCK_JITTER_S
#: Data time beyond a gap after which the gap is taken as final, s.
GAP_FINAL_S = 300.0


def to_data_s(t: dt.datetime) -> float:
    """Data time as the detectors' seconds since the Unix epoch."""
    return (t - EPOCH) / dt.timedelta(seconds=1)


def from_data_s(s: float) -> dt.datetime:
    """The detectors' seconds since the epoch as an aware UTC time (to the microsecond)."""
    return EPOCH + dt.timedelta(microseconds=round(s * 1e6))


@dataclass(frozen=True)
class BatchSpan:
    """A stored batch's data times [started_at, ended_at)."""

    batch_id: object
    started_at: dt.datetime
    ended_at: dt.datetime


@dataclass(frozen=True)
class WindowSpan:
    """A stored window's corner and data times [started_at, ended_at)."""

    position: str
    started_at: dt.datetime
    ended_at: dt.datetime


@dataclass(frozen=True)
class Run:
    """Contiguous data [start, end) of which the first ``n_windows`` whole windows are analysed.

    ``closed``: a final gap follows, so the tail [analysed_until, end) is judged too short.
    ``positions``: of a late run, the corners it analyses (None: every corner of the vehicle).
    ``counted``: of a late run, the spans of the windows judged before at any corner, whose
    moving seconds the baseline counted then (detectors.baseline).
    """

    start: dt.datetime
    end: dt.datetime
    n_windows: int
    closed: bool
    batches: tuple[BatchSpan, ...]
    positions: tuple[str, ...] | None = None
    counted: tuple[tuple[dt.datetime, dt.datetime], ...] = ()

    @property
    def late(self) -> bool:
        return self.positions is not None

    @property
    def analysed_until(self) -> dt.datetime:
        return self.start + dt.timedelta(seconds=self.n_windows * WINDOW_S)

    @property
    def judged_until(self) -> dt.datetime:
        """How far the run's data is accounted for once analysed."""
        return self.end if self.closed else self.analysed_until


def plan_runs(cursor: dt.datetime | None, spans: Sequence[BatchSpan],
              max_windows: int) -> tuple[list[Run], bool]:
    """The runs to analyse from ``cursor`` over ``spans`` (batches ending after it, by start).

    Returns (runs, more): ``more`` when ``max_windows`` stopped the plan before the data did.
    """
    tolerance = dt.timedelta(seconds=SPLICE_TOLERANCE_S)
    final = dt.timedelta(seconds=GAP_FINAL_S)
    if not spans:
        return [], False
    data_end = max(s.ended_at for s in spans)
    start = cursor if cursor is not None else spans[0].started_at
    runs: list[Run] = []
    i, budget = 0, max_windows
    while i < len(spans):
        if spans[i].started_at > start + tolerance:  # a gap at the run's start
            if data_end - start < final:
                break
            start = spans[i].started_at
        end, j = start, i
        while j < len(spans) and spans[j].started_at <= end + tolerance:
            end = max(end, spans[j].ended_at)
            j += 1
        whole = int((end - start) / dt.timedelta(seconds=WINDOW_S) + 1e-9)
        n_windows = min(whole, budget)
        closed = n_windows == whole and j < len(spans) and data_end - end >= final
        runs.append(Run(start, end, n_windows, closed, tuple(spans[i:j])))
        budget -= n_windows
        if n_windows < whole:
            return runs, True
        if not closed:
            break
        i, start = j, spans[j].started_at
    return [r for r in runs if r.n_windows or r.closed], False


def plan_late_runs(spans: Sequence[BatchSpan], carried: Mapping[object, Set[str]],
                   judged: Sequence[WindowSpan], max_windows: int
                   ) -> tuple[list[Run], list[BatchSpan]]:
    """Late batches (by start) as closed runs: per stretch of contiguous data, the corners its
    batches carry (``carried``: batch_id -> corners of its accelerometer and DTPS chunks), each
    over the stretch less its ``judged`` windows, corners with the same free spans sharing a
    run. Whole stretches while ``max_windows`` lasts (the first always); returns (runs, the
    spans left for later)."""
    tolerance = dt.timedelta(seconds=SPLICE_TOLERANCE_S)
    runs: list[Run] = []
    i, budget = 0, max_windows
    while i < len(spans) and (budget > 0 or not runs):
        start, end, j = spans[i].started_at, spans[i].ended_at, i + 1
        while j < len(spans) and spans[j].started_at <= end + tolerance:
            end, j = max(end, spans[j].ended_at), j + 1
        stretch = spans[i:j]
        corners: dict[tuple, list[str]] = {}
        for p in sorted(set().union(*(carried.get(s.batch_id, ()) for s in stretch))):
            taken = [(w.started_at, w.ended_at) for w in judged if w.position == p]
            corners.setdefault(tuple(_free_spans(start, end, taken)), []).append(p)
        for free, positions in corners.items():
            for a, b in free:
                n_windows = int((b - a) / dt.timedelta(seconds=WINDOW_S) + 1e-9)
                runs.append(Run(a, b, n_windows, True, tuple(
                    s for s in stretch if s.started_at < b and s.ended_at > a), tuple(positions),
                    tuple(sorted({(w.started_at, w.ended_at) for w in judged
                                  if w.started_at < b and w.ended_at > a}))))
                budget -= n_windows
        i = j
    return runs, list(spans[i:])


def _free_spans(start: dt.datetime, end: dt.datetime,
                taken: Sequence[tuple[dt.datetime, dt.datetime]]
                ) -> list[tuple[dt.datetime, dt.datetime]]:
    """[start, end) less the ``taken`` spans: the pieces longer than SPLICE_TOLERANCE_S (a
    sliver between windows is the clocks' jitter, not data), in order."""
    tolerance = dt.timedelta(seconds=SPLICE_TOLERANCE_S)
    free, at = [], start
    for a, b in sorted(taken):
        if a - at > tolerance:
            free.append((at, min(a, end)))
        at = max(at, b)
    if end - at > tolerance:
        free.append((at, end))
    return [(a, b) for a, b in free if b - a > tolerance]


def channel_on_grid(segments: Sequence[ChannelSegment], start: dt.datetime, duration_s: float,
                    rate_hz: float) -> np.ndarray:
    """The segments' samples on the grid ``start + k / rate_hz``, k < duration_s * rate_hz.

    Samples at another rate are left out; holes up to SPLICE_TOLERANCE_S are interpolated,
    longer ones stay NaN.
    """
    n = int(round(duration_s * rate_hz))
    out = np.full(n, np.nan)
    for seg in segments:
        if seg.sample_rate_hz != rate_hz:
            continue
        k0 = int(round((seg.started_at - start).total_seconds() * rate_hz))
        lo, hi = max(k0, 0), min(k0 + seg.samples.size, n)
        if hi > lo:
            out[lo:hi] = seg.samples[lo - k0:hi - k0]
    return _bridge_short_holes(out, max(1, math.floor(SPLICE_TOLERANCE_S * rate_hz)))


def _bridge_short_holes(x: np.ndarray, max_len: int) -> np.ndarray:
    """Linear interpolation over NaN runs of at most ``max_len`` samples (ends: nearest value)."""
    hole = np.isnan(x)
    if not hole.any() or hole.all():
        return x
    edges = np.diff(np.concatenate([[0], hole.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    short = np.zeros_like(hole)
    for a, b in zip(starts[stops - starts <= max_len], stops[stops - starts <= max_len]):
        short[a:b] = True
    good = ~hole
    x = x.copy()
    x[short] = np.interp(np.flatnonzero(short), np.flatnonzero(good), x[good])
    return x


def run_stream(run: Run, channels: dict[tuple[str, str | None], list[ChannelSegment]]
               ) -> SensorStream:
    """The detectors' stream of a run's whole windows from each channel's stored segments.

    ``channels``: (sensor, position) -> segments over [run.start, run.analysed_until). A channel
    without a segment is left out (its corner is not analysed), except speed, which the windows
    need: a missing speed channel becomes NaN (the windows are judged ``dropout``).
    """
    duration_s = run.n_windows * WINDOW_S
    out = []
    for (sensor, position), segments in channels.items():
        if segments:
            rate_hz = segments[0].sample_rate_hz
            out.append(Channel(sensor, position, rate_hz, segments[0].unit,
                               channel_on_grid(segments, run.start, duration_s, rate_hz)))
        elif sensor == "speed":
            out.append(Channel("speed", None, SPEED_RATE_HZ, "km/h",
                               np.full(int(round(duration_s * SPEED_RATE_HZ)), np.nan)))
    return SensorStream(start_s=to_data_s(run.start), channels=tuple(out))
