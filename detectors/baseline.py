"""A vehicle's healthy baseline, learned from its first 10 minutes of moving data.

After registration or a reset the baseline is ``learning``: every window adds its seconds of
moving data (speed above 5 km/h) to ``progress_s``, and each usable one (the vehicle moving,
above 12 km/h for the identification) adds per corner its monitored quantities ``v_i`` (log
ratios of k_t, c and k, and the DTPS gain relative to the tyre, u:
detectors.identification.MONITORED) with their covariance ``C_i``. Once ``progress_s`` reaches
``BASELINE_MOVING_S`` = 600 s, the contract's "first 10 minutes of data with the vehicle
moving", the baseline is ``ready`` and frozen, provided it holds at least
``BASELINE_MIN_WINDOWS`` = 10 usable windows (else it learns on until it does). Why every
window's moving time counts, not only the usable windows': in stop-and-go driving a third of
the windows are refused (standstill, too slow, transient), and counting only the usable ones
stretched the second simulator's urban baselines (tests/support) to 11-13.5 minutes of
driving, past a fault's onset at 11 in 14 of 16 development drives, so that the baseline
learned part of the fault (the trimming drops some of its windows, not all) and the decisions
started after it. The floor of 10 windows (half of 10 minutes') keeps the centre's std within
sqrt(2) of a full baseline's where the car crawled through its first 10 minutes (at the
vehicle's best corner: a corner whose own windows were refused more often has fewer). Each
stretch of data counts once: a window whose data is missing (``dropout``, detectors.windows
``UNJUDGED``) counts nothing, and when a late batch completes it, its seconds count then,
unless the detectors judged that window at another corner before (:func:`analyse_stream`'s
``counted_s``).

First u's level (below) gives the corner's :class:`GainPrior`, ``u ~ N(m_u, std^2 + tau^2 +
GAIN_DRIFT^2)``; every window, the baseline's own and every later one, is conditioned on it
(identification.conditioned), which sharpens k_t two to four times. Then per corner and
parameter, on the conditioned ``x_i, sigma_i``:

* outliers dropped: ``|x_i - median| > 4 * 1.4826 * MAD`` (a window the model could not fit);
* between-window scatter beyond the stated stds (DerSimonian-Laird):
  ``tau^2 = max(0, (Q - (n - 1)) / (sum w - sum w^2 / sum w))``, ``w = 1 / sigma_i^2``,
  ``Q = sum w (x_i - x_w)^2``;
* centre the weighted mean with ``w* = 1 / (sigma_i^2 + tau^2)``, its std ``1 / sqrt(sum w*)``.

**Single-fault estimates** (:func:`single_fault`, what every decision tests). Within a window the
three fault parameters' estimates are correlated (k_t with c by 0.8 in the median window on the
second simulator's drives, tests/support, where the fitted left/right coherency is partial: both
shape the wheel-hop peak), so k_t's marginal std holds the damper's uncertainty too. A fault is
one part worn (a tyre losing air leaves its damper as it was), and the likelihood ratio of a
change of parameter f alone, the others at their levels, is the test on f's estimate conditioned
on the others' pseudo-measurements ``x_o = mu_o +- tau_o`` (a Kalman update, exact in the
quadratic approximation; ``tau_o``: their windows' extra scatter):

    q_f = x_f - C_fo (C_oo + T_o)^-1 (x_o - mu_o),   var q_f = C_ff - C_fo (C_oo + T_o)^-1 C_of

which sharpens k_t 1.7 times in the median window there (1.4-2.1 between the quartiles; 1.01
on the project simulator, whose fitted coherency is rarely partial). Its levels
(``single_fault_levels``) are learned as above on the baseline's own q's, whose scatter
beyond their stated stds (tau) is thereby measured on the quantity tested (on the stated stds:
a window the decisions widen by its misfit, detectors.decision, counts in tau too where the
trimming keeps it, so that its excess is counted twice there, towards fewer alarms). A change
of another parameter moves q_f by ``-C_fo (C_oo + T_o)^-1 delta_o``: with k_t and c positively
correlated a worn damper raises q of the tyre and a soft tyre raises q of the damper, away from the
one-sided tests' alarms, so each fault is still told apart (tests/detectors). The decisions
take q_f as the combination ``d^T v`` of the window's monitored vector
(:func:`single_fault_direction`) to weigh it by its segments' scatter (detectors.decision).

The body and wheel-hop peaks (frequency, damping ratio) are kept as medians, for evidence.

**Relearning a corner** (:func:`relearn`, after maintenance: a tyre inflated or replaced, a
damper or spring replaced) while the rest stays monitored: the corner's samples start afresh
from data time ``from_s`` on, its u prior is withdrawn (its windows are identified
unconditioned, as while learning), and once it has ``BASELINE_MOVING_S`` of moving data of its
own holding ``BASELINE_MIN_WINDOWS`` usable windows at the corner, the relearned parameters'
levels, u and the peaks are computed from the new samples as above; the parameters not
relearned keep their levels (a worn damper is not learned as healthy because its tyre was
pumped up).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .identification import GAIN_DRIFT, MONITORED, CornerIdentification, GainPrior, conditioned
from .vocabulary import PARAMETER_NAMES, PEAK_QUANTITIES, PEAKS, peak_column
from .windows import UNJUDGED

#: Moving data that makes a baseline, s (gateway protocol: 10 minutes).
BASELINE_MOVING_S = 600.0
#: Fewest usable windows a baseline (or a corner relearning) is made from (module docstring).
BASELINE_MIN_WINDOWS = 10
#: Index of u in the monitored vector.
_GAIN = MONITORED.index("dtps_gain_to_tyre")


@dataclass(frozen=True)
class ParameterBaseline:
    """Healthy level of one log ratio: centre, std of the centre, extra scatter tau and the
    windows used."""

    log_ratio: float
    std: float
    tau: float
    n_windows: int

    @property
    def ratio(self) -> float:
        return float(np.exp(self.log_ratio))


def peak_values(result: CornerIdentification) -> dict[str, float]:
    """The evidence quantities (the vocabulary's ``PEAK_COLUMNS``) of one identification."""
    return {peak_column(peak, q): getattr(getattr(result, peak), q).value
            for peak in PEAKS for q in PEAK_QUANTITIES}


@dataclass(frozen=True)
class Relearning:
    """A corner learning ``parameters`` again from data time ``from_s``: moving seconds so far."""

    parameters: tuple[str, ...]
    from_s: float
    progress_s: float = 0.0
    started_s: float | None = None


#: One window's monitored vector v (4,) and its covariance C (4, 4), unconditioned, as stored.
MonitoredSample = tuple[tuple[float, ...], tuple[tuple[float, ...], ...]]


@dataclass(frozen=True)
class Baseline:
    """Learning samples, then the frozen per-corner levels (see module docstring).

    ``samples[position]``: ((v, C), ...) per window, the monitored vector and its covariance
    (unconditioned); ``peak_samples[position][quantity]``: the peaks. ``levels``,
    ``gain_levels`` (u per position) and ``peaks`` are filled when ``status`` is ready.
    """

    status: str = "learning"  #: "learning" | "ready"
    progress_s: float = 0.0
    started_s: float | None = None  #: data time of the first window used
    ready_s: float | None = None  #: data time at which it became ready
    samples: Mapping[str, tuple[MonitoredSample, ...]] = field(default_factory=dict)
    peak_samples: Mapping[str, Mapping[str, tuple[float, ...]]] = field(default_factory=dict)
    levels: Mapping[str, Mapping[str, ParameterBaseline]] = field(default_factory=dict)
    #: Position -> parameter -> the level of its single-fault estimate (:func:`single_fault`).
    single_fault_levels: Mapping[str, Mapping[str, ParameterBaseline]] = field(default_factory=dict)
    gain_levels: Mapping[str, ParameterBaseline] = field(default_factory=dict)
    peaks: Mapping[str, Mapping[str, float]] = field(default_factory=dict)
    #: Corners of a ready baseline learning some levels again (:func:`relearn`).
    relearning: Mapping[str, Relearning] = field(default_factory=dict)

    @property
    def ready(self) -> bool:
        return self.status == "ready"

    @property
    def windows(self) -> int:
        """Usable windows learned from, at the corner with the most."""
        return max(map(len, self.samples.values()), default=0)

    def gain_prior(self, position: str) -> GainPrior | None:
        """The corner's prior on u once ready (module docstring), else None."""
        return self.gain_priors().get(position)

    def gain_priors(self) -> dict[str, GainPrior]:
        """Position -> the corner's prior on u, for the corners a ready baseline monitors and
        is not relearning."""
        return {p: GainPrior(level.log_ratio,
                             float(np.sqrt(level.std**2 + level.tau**2 + GAIN_DRIFT**2)))
                for p, level in self.gain_levels.items() if p not in self.relearning}

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["samples"] = {p: [[list(v), [list(r) for r in c]] for v, c in ps]
                        for p, ps in self.samples.items()}
        return d

    @classmethod
    def from_dict(cls, d: dict) -> Baseline:
        d = dict(d)
        d["samples"] = {p: tuple((tuple(v), tuple(tuple(r) for r in c)) for v, c in ps)
                        for p, ps in d["samples"].items()}
        d["peak_samples"] = {p: {k: tuple(v) for k, v in ps.items()}
                             for p, ps in d["peak_samples"].items()}
        for key in ("levels", "single_fault_levels"):
            d[key] = {p: {k: ParameterBaseline(**v) for k, v in ps.items()}
                      for p, ps in d.get(key, {}).items()}
        d["gain_levels"] = {p: ParameterBaseline(**v) for p, v in d.get("gain_levels", {}).items()}
        d["relearning"] = {p: Relearning(**dict(v, parameters=tuple(v["parameters"])))
                           for p, v in d.get("relearning", {}).items()}
        for p in set(d["levels"]) - set(d["single_fault_levels"]):  # stored before version 8
            d["single_fault_levels"][p] = (
                dict(d["levels"][p]) if p in d["relearning"]
                else _stored_single_fault_levels(d["samples"].get(p, ()), d["levels"][p]))
        return cls(**d)


def robust_level(x: np.ndarray, sigma: np.ndarray) -> ParameterBaseline:
    """Outlier-trimmed random-effects weighted mean of x (n,) with stds sigma (n,) (module doc)."""
    med = np.median(x)
    mad = 1.4826 * np.median(np.abs(x - med))
    keep = np.abs(x - med) <= 4 * max(mad, 1e-12) if x.size >= 3 else np.ones(x.size, bool)
    x, sigma = x[keep], sigma[keep]
    w = 1.0 / sigma**2
    xw = np.sum(w * x) / np.sum(w)
    q = np.sum(w * (x - xw) ** 2)
    tau2 = (max(0.0, (q - (x.size - 1)) / (np.sum(w) - np.sum(w**2) / np.sum(w)))
            if x.size > 1 else 0.0)
    ws = 1.0 / (sigma**2 + tau2)
    return ParameterBaseline(log_ratio=float(np.sum(ws * x) / np.sum(ws)),
                             std=float(1.0 / np.sqrt(np.sum(ws))), tau=float(np.sqrt(tau2)),
                             n_windows=int(x.size))


def _held(levels: Mapping[str, ParameterBaseline], name: str, given: tuple[str, ...]
          ) -> tuple[np.ndarray, np.ndarray]:
    """(mu, T) over MONITORED: the levels and tau^2 of the parameters of ``given`` other than
    ``name``, held as pseudo-measurements in :func:`single_fault`; 0 elsewhere."""
    held = [n for n in given if n != name]
    mu = np.array([levels[n].log_ratio if n in held else 0.0 for n in MONITORED])
    tau2 = np.array([levels[n].tau ** 2 if n in held else 0.0 for n in MONITORED])
    return mu, np.diag(tau2)


def single_fault_direction(C: np.ndarray, levels: Mapping[str, ParameterBaseline], name: str,
                           given: tuple[str, ...] = PARAMETER_NAMES) -> np.ndarray:
    """d (len(MONITORED),): the single-fault estimate as a combination of the monitored vector,
    ``q_f = d^T (v - mu)`` (:func:`single_fault`, module docstring): ``d_f = 1``,
    ``d_o = -(C_oo + T_o)^-1 C_of`` over the others of ``given``, 0 elsewhere."""
    f = MONITORED.index(name)
    others = [MONITORED.index(o) for o in given if o != name]
    _, T = _held(levels, name, given)
    d = np.zeros(len(MONITORED))
    d[f] = 1.0
    if others:
        d[others] = -np.linalg.solve((C + T)[np.ix_(others, others)], C[others, f])
    return d


def single_fault(v: np.ndarray, C: np.ndarray, levels: Mapping[str, ParameterBaseline],
                 name: str, given: tuple[str, ...] = PARAMETER_NAMES) -> tuple[float, float]:
    """(q_f, its std): the log ratio of parameter ``name`` if it alone has changed (module
    docstring), from a window's monitored vector v and covariance C (conditioned on u's prior),
    the other parameters of ``given`` held at their ``levels``:
    ``q_f = d^T (v - mu)``, ``var q_f = d^T (C + T) d`` (:func:`single_fault_direction`; mu and
    T the held levels and their tau^2, 0 at f, so that ``q_f = x_f - C_fo (C_oo + T_o)^-1
    (x_o - mu_o)`` and ``var q_f = C_ff - C_fo (C_oo + T_o)^-1 C_of``)."""
    mu, T = _held(levels, name, given)
    d = single_fault_direction(C, levels, name, given)
    return float(d @ (v - mu)), float(np.sqrt(d @ (C + T) @ d))


def _corner_levels(samples, kept: Mapping[str, ParameterBaseline] | None = None
                   ) -> tuple[ParameterBaseline, dict[str, ParameterBaseline],
                              dict[str, ParameterBaseline]]:
    """u's level, then the fault parameters' levels on the windows conditioned on u's prior
    (those of ``kept`` instead where given: a relearning corner's parameters not relearned),
    then the levels of their single-fault estimates, conditioned on those levels."""
    v = np.array([x for x, _ in samples])  # (n, 4)
    C = np.array([c for _, c in samples])  # (n, 4, 4)
    gain = robust_level(v[:, _GAIN], np.sqrt(C[:, _GAIN, _GAIN]))
    prior_var = gain.std**2 + gain.tau**2 + GAIN_DRIFT**2
    a = np.eye(len(MONITORED))[_GAIN]
    cond = [conditioned(x, c, a, gain.log_ratio, prior_var) for x, c in zip(v, C)]
    x = np.array([xc for xc, _ in cond])
    sd = np.sqrt(np.array([np.diag(cc) for _, cc in cond]))
    levels = {name: robust_level(x[:, k], sd[:, k]) for k, name in enumerate(PARAMETER_NAMES)}
    levels.update(kept or {})
    single = {}
    for name in PARAMETER_NAMES:
        q = np.array([single_fault(xc, cc, levels, name) for xc, cc in cond])
        single[name] = robust_level(q[:, 0], q[:, 1])
    return gain, levels, single


def _stored_single_fault_levels(samples, levels: Mapping[str, ParameterBaseline]
                                ) -> dict[str, ParameterBaseline]:
    """A corner's single-fault levels for a state stored before detector version 8, from its
    samples where those are what its levels were learned from (the levels computed again
    agree), else its marginal levels: a corner that has relearned some parameters after
    maintenance holds only the samples since, which its other parameters' levels predate."""
    if not samples:
        return dict(levels)
    single = _corner_levels(samples, kept=levels)[2]
    recomputed = _corner_levels(samples)[1]
    return {n: single[n] if np.isclose(recomputed[n].log_ratio, levels[n].log_ratio, rtol=0.0,
                                       atol=1e-9) else levels[n]
            for n in PARAMETER_NAMES}


def relearn(baseline: Baseline, position: str, parameters: tuple[str, ...],
            from_s: float) -> Baseline:
    """The corner learns ``parameters`` again from data time ``from_s`` (module docstring); a
    corner already relearning adds them and starts again. A baseline still learning starts
    afresh; one not monitoring the corner is returned unchanged."""
    if not baseline.ready:
        return Baseline()
    if position not in baseline.levels:
        return baseline
    before = baseline.relearning.get(position)
    names = tuple(n for n in PARAMETER_NAMES
                  if n in parameters or (before and n in before.parameters))
    return dataclasses.replace(
        baseline, relearning={**baseline.relearning, position: Relearning(names, from_s)},
        samples={**baseline.samples, position: ()},
        peak_samples={**baseline.peak_samples, position: {}})


def _add_samples(baseline: Baseline, usable: Mapping[str, CornerIdentification]):
    """(samples, peak_samples) with each usable corner's window added."""
    samples = dict(baseline.samples)
    peak_samples = {p: dict(v) for p, v in baseline.peak_samples.items()}
    for p, r in usable.items():
        v, c = r.monitored()
        sample = (tuple(map(float, v)), tuple(tuple(map(float, row)) for row in c))
        samples[p] = samples.get(p, ()) + (sample,)
        peak_samples.setdefault(p, {})
        for name, value in peak_values(r).items():
            peak_samples[p][name] = peak_samples[p].get(name, ()) + (value,)
    return samples, peak_samples


def _medians(peak_samples: Mapping[str, tuple[float, ...]]) -> dict[str, float]:
    return {name: float(np.median(v)) for name, v in peak_samples.items()}


def _update_relearning(baseline: Baseline, results: Mapping[str, CornerIdentification],
                       moving_s: float) -> Baseline:
    """One window through the corners relearning: its moving seconds and, where usable, its
    samples from ``from_s`` on, and the new levels once a corner has learned enough."""
    taken = {p: r for p, r in results.items()
             if p in baseline.relearning and r.start_s >= baseline.relearning[p].from_s}
    if not taken:
        return baseline
    samples, peak_samples = _add_samples(baseline, {p: r for p, r in taken.items() if r.usable})
    relearning, levels = dict(baseline.relearning), dict(baseline.levels)
    single_fault_levels = dict(baseline.single_fault_levels)
    gain_levels, peaks = dict(baseline.gain_levels), dict(baseline.peaks)
    for p, r in taken.items():
        old = relearning[p]
        started_s = old.started_s if old.started_s is not None or not r.usable else r.start_s
        now = dataclasses.replace(old, progress_s=old.progress_s + moving_s, started_s=started_s)
        if not _learned(now.progress_s, len(samples.get(p, ()))):
            relearning[p] = now
            continue
        gain_levels[p], levels[p], single = _corner_levels(
            samples[p], kept={n: lv for n, lv in levels[p].items() if n not in now.parameters})
        single_fault_levels[p] = {n: single[n] if n in now.parameters else level
                                  for n, level in single_fault_levels[p].items()}
        peaks[p] = _medians(peak_samples[p])
        del relearning[p]
    return dataclasses.replace(baseline, samples=samples, peak_samples=peak_samples, levels=levels,
                               single_fault_levels=single_fault_levels, gain_levels=gain_levels,
                               peaks=peaks, relearning=relearning)


def _learned(progress_s: float, windows: int) -> bool:
    """Whether ``progress_s`` of moving data holding ``windows`` usable windows make a baseline."""
    return progress_s >= BASELINE_MOVING_S and windows >= BASELINE_MIN_WINDOWS


def update_baseline(baseline: Baseline, results: Mapping[str, CornerIdentification],
                    moving_s: float) -> Baseline:
    """Add one window's identifications (position -> result, unconditioned) and its seconds
    above 5 km/h while learning; freeze when done (module docstring). A ready baseline takes
    them only at corners relearning (:func:`relearn`)."""
    if not any(r.reason not in UNJUDGED for r in results.values()):
        moving_s = 0.0  # data missing: its seconds count when a late batch completes it
    if baseline.ready:
        return _update_relearning(baseline, results, moving_s)
    if not results:
        return baseline
    usable = {p: r for p, r in results.items() if r.usable}
    samples, peak_samples = _add_samples(baseline, usable)
    start = (baseline.started_s if baseline.started_s is not None or not usable
             else min(r.start_s for r in usable.values()))
    learning = dataclasses.replace(baseline, progress_s=baseline.progress_s + moving_s,
                                   started_s=start, samples=samples, peak_samples=peak_samples)
    if not _learned(learning.progress_s, learning.windows):
        return learning
    corners = {p: _corner_levels(s) for p, s in samples.items()}
    peaks = {p: _medians(s) for p, s in peak_samples.items()}
    return Baseline(status="ready", progress_s=learning.progress_s, started_s=start,
                    ready_s=max(r.end_s for r in results.values()), samples=samples,
                    peak_samples=peak_samples, levels={p: lv for p, (_, lv, _) in corners.items()},
                    single_fault_levels={p: sf for p, (_, _, sf) in corners.items()},
                    gain_levels={p: g for p, (g, _, _) in corners.items()}, peaks=peaks)
