"""Fault decisions per corner and parameter against the healthy baseline: CUSUM + Shewhart.

For each corner and parameter (tyre stiffness, damper, spring; log ratios ``x_n`` with stds
``sigma_n`` from the identification) and the baseline level ``mu_b`` (std ``sigma_b``, extra
scatter ``tau``), each usable window gives the standardised deviation

    z_n = (x_n - mu_b) / s_n,    s_n = sqrt(sigma_n^2 + tau^2).

A fault is a *loss* of stiffness or damping, so both rules are one-sided (low):

* **CUSUM** (small, lasting changes) on z clipped to +-``Z_CLIP`` (so that one odd window adds
  at most 4 to it):

      S_n = max(0, S_{n-1} - clip(z_n) - k_n),   k_n = K_REF + 2 sigma_b / s_n,   alarm when S_n > h

  (the reference ``K_REF`` = 0.5 targets shifts of one standard deviation and more; the
  ``2 sigma_b / s_n`` term absorbs an error of the baseline's own centre up to two of its
  standard deviations, which would otherwise bias every later z alike).
* **Shewhart** (large changes, one window): alarm when

      z*_n = (x_n - mu_b) / sqrt(s_n^2 + sigma_b^2) < -h_S

  (unclipped; the baseline's error enters the one window's variance).

**False-alarm budget and thresholds.** ``FALSE_ALARMS_PER_1000_H`` = B = 1 false alarm per
1000 vehicle-hours, shared by the vehicle's C chains, ``CHAINS_PER_CORNER`` = 3 per monitored
corner (C = 3 for the usual front-left pair of nodes, 12 for a car instrumented at all four
corners), at ``W = 3600 / WINDOW_S`` = 120 windows an hour, and split between the rules:
``SHEWHART_SHARE`` = 1/2 to the Shewhart rule, the rest to the CUSUM (a union bound: the
vehicle's false-alarm rate is at most the sum of the two).

* CUSUM: each chain needs an in-control average run length
  ``ARL0 = C W 1000 / (B (1 - share))`` (2 880 000 windows at C = 12). Siegmund's
  approximation for N(0, 1) increments ``ARL0(h) = (exp(2 k b) - 2 k b - 1) / (2 k^2)``,
  ``b = h + 1.166``, solved for h gives the threshold (:func:`thresholds`: 11.6 at C = 3, 13.0
  at C = 12, k = 0.5). Clipping only shortens the increments' tails and ``k_n >= K_REF``, so
  the true ARL0 is longer still.
* Shewhart: a chain-window may exceed with probability ``p = share B / (1000 C W)``
  (3.5e-7 at C = 12), and ``h_S = Phi^-1(1 - p / SHEWHART_TAIL_MARGIN)`` (5.14 at C = 3, 5.39
  at C = 12) with a margin of
  ``SHEWHART_TAIL_MARGIN`` = 10 on the tail probability: the Gaussian tail of z* is checked on
  simulated healthy drives (tests/detectors, ``ridewatch bench scenarios``) only to about
  3.5 sigma; beyond, the budget still holds if the real tail at h_S is up to 10 times the
  Gaussian one (5.0 would be the Gaussian threshold without margin).

With ``WINDOW_S`` = 30 s a 35 % under-inflation (-24 % of k_t, about 7 s_n) passes h_S in the
first whole window after its onset: detected within a minute; smaller faults accumulate in
the CUSUM (at most 4 - k_n a window: four windows or more, two minutes).

A run starts when S leaves 0 (or with a Shewhart alarm): ``evidence_from`` is the start of its
first window and ``detected_at`` the end of the window that raised the alarm. The fault's size
is the inverse-variance mean of the log ratios of the run's windows against the baseline,
**without the run's first window** once there are others (that window usually straddles the
onset, so it holds only part of the change and would bias the size towards zero), and from
the alarm window on after a Shewhart alarm (a step: the windows before it predate it). It is
updated while the fault stays open. It resolves when the windows favour the baseline over the
fault's level by Wald's odds of 1000:1: ``R_n = max(0, R_{n-1} + l_n)``,
``l_n = clip(((z_n - m)^2 - z_n^2) / 2, +-Z_CLIP)`` (z_n unclipped here), ``m`` the fault level in
units of ``s_n``, resolved when ``R_n > log 1000``; the chain then starts afresh.

Payload, speed and road are nuisance parameters of the identification, not chains: they never
raise a fault. No decision is taken while the baseline is learning, nor on a parameter its
corner is relearning after maintenance (:func:`relearn_corner`).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import scipy.optimize
import scipy.stats

from model.parameters import VehicleParameters, pressure_drop_pct

from .baseline import Baseline, peak_values, relearn, update_baseline
from .identification import Z95, CornerIdentification
from .version import DETECTOR_VERSION
from .vocabulary import BY_NAME, FAULT_PARAMETERS, PARAMETER_NAMES, SPRING, TYRE
from .windows import WINDOW_S

FALSE_ALARMS_PER_1000_H = 1.0
#: One chain per fault parameter at each monitored corner.
CHAINS_PER_CORNER = len(FAULT_PARAMETERS)
#: A car instrumented at all four corners: the default of the budget's functions.
FULL_CAR_CHAINS = 4 * CHAINS_PER_CORNER
SHEWHART_SHARE = 0.5
SHEWHART_TAIL_MARGIN = 10.0
K_REF = 0.5
Z_CLIP = 4.0
RESOLVE_LOG_ODDS = float(np.log(1000.0))
TRACE_WINDOWS = 120


def siegmund_arl(h: float, k: float = K_REF) -> float:
    """In-control ARL of a one-sided CUSUM on N(0,1) increments (Siegmund):
    (e^{2kb} - 2kb - 1)/(2k^2), b = h + 1.166."""
    b = h + 1.166
    return (np.exp(2 * k * b) - 2 * k * b - 1) / (2 * k**2)


def cusum_threshold(false_alarms_per_1000_h: float = FALSE_ALARMS_PER_1000_H,
                    chains: int = FULL_CAR_CHAINS, window_s: float = WINDOW_S,
                    k: float = K_REF, share: float = 1.0 - SHEWHART_SHARE) -> float:
    """h such that ``chains`` CUSUMs over windows of ``window_s`` spend ``share`` of the budget:
    ARL0(h) = chains * 1000 / (budget * share) * 3600 / window_s."""
    arl0 = chains * (1000.0 / (false_alarms_per_1000_h * share)) * 3600.0 / window_s
    return float(scipy.optimize.brentq(lambda h: siegmund_arl(h, k) - arl0, 0.0, 100.0))


def shewhart_tail_probability(false_alarms_per_1000_h: float = FALSE_ALARMS_PER_1000_H,
                              chains: int = FULL_CAR_CHAINS, window_s: float = WINDOW_S,
                              share: float = SHEWHART_SHARE) -> float:
    """p: exceedances allowed per chain-window, share * budget / (1000 h * chains * windows/h)."""
    return share * false_alarms_per_1000_h / 1000.0 / (chains * 3600.0 / window_s)


def shewhart_threshold(margin: float = SHEWHART_TAIL_MARGIN, **budget) -> float:
    """h_S = Phi^-1(1 - p / margin) (module docstring); ``budget``: shewhart_tail_probability's."""
    return float(-scipy.stats.norm.ppf(shewhart_tail_probability(**budget) / margin))


@functools.cache
def thresholds(monitored_corners: int) -> tuple[float, float]:
    """(CUSUM h, Shewhart h_S) of a vehicle whose baseline monitors this many corners."""
    chains = CHAINS_PER_CORNER * monitored_corners
    return cusum_threshold(chains=chains), shewhart_threshold(chains=chains)


@dataclass(frozen=True)
class Fault:
    """A fault as the contract reports it; times are data times, s. ``key`` is stable per fault."""

    key: str
    kind: str
    position: str
    status: str  #: "open" | "resolved"
    evidence_from_s: float
    detected_at_s: float
    resolved_at_s: float | None
    estimate: Mapping[str, float]
    evidence: Mapping[str, float]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class Chain:
    """CUSUM state of one corner and parameter; ``run_*`` accumulate since the run started."""

    s: float = 0.0
    run_start_s: float | None = None
    run_sum_w: float = 0.0  #: sum of w = 1/s^2 and of w x over the size's windows
    run_sum_wx: float = 0.0
    first_w: float = 0.0  #: the run's first window (w, w x), held back from the size
    first_wx: float = 0.0
    run_windows: int = 0
    resolve: float = 0.0
    fault: Fault | None = None
    trace: tuple[float, ...] = ()  #: S of the run's last TRACE_WINDOWS windows (for figures)


@dataclass(frozen=True)
class DetectorState:
    """Everything the decision needs to resume: baseline, chains, data time analysed through."""

    baseline: Baseline = field(default_factory=Baseline)
    chains: Mapping[str, Chain] = field(default_factory=dict)  #: "<position>/<parameter>"
    analyzed_through_s: float | None = None
    version: str = DETECTOR_VERSION

    @property
    def open_faults(self) -> tuple[Fault, ...]:
        return tuple(c.fault for c in self.chains.values() if c.fault is not None)

    def to_dict(self) -> dict:
        return {"baseline": self.baseline.to_dict(), "version": self.version,
                "analyzed_through_s": self.analyzed_through_s,
                "chains": {k: dataclasses.asdict(c) for k, c in self.chains.items()}}

    @classmethod
    def from_dict(cls, d: dict) -> DetectorState:
        chains = {}
        for k, c in d["chains"].items():
            c = dict(c, trace=tuple(c["trace"]))
            c["fault"] = Fault(**c["fault"]) if c["fault"] is not None else None
            chains[k] = Chain(**c)
        return cls(baseline=Baseline.from_dict(d["baseline"]), chains=chains,
                   analyzed_through_s=d["analyzed_through_s"], version=d["version"])


@dataclass(frozen=True)
class Step:
    """The state after a window and what changed: faults opened, updated and resolved."""

    state: DetectorState
    opened: tuple[Fault, ...] = ()
    updated: tuple[Fault, ...] = ()
    resolved: tuple[Fault, ...] = ()


def contract_quantity(name: str, log_ratio, params: VehicleParameters):
    """The contract's size (the vocabulary's ``quantity``) of log ratios to the baseline, and
    its derivative dq/dy: pressure drop through k_t(p), or the change of c or k, in %."""
    ratio = np.exp(log_ratio)
    if name == TYRE.name:
        alpha = params.tyre_carcass_share
        return pressure_drop_pct(ratio, alpha), -100.0 * ratio / (1.0 - alpha)
    return 100.0 * (ratio - 1.0), 100.0 * ratio


def _estimate(name: str, log_ratio: float, std: float,
              params: VehicleParameters) -> dict[str, float]:
    """The contract's estimate of a change of size exp(log_ratio) (std of the log ratio)."""
    ratio = float(np.exp(log_ratio))
    size, d_size = contract_quantity(name, log_ratio, params)
    parameter = BY_NAME[name]
    out = {"ratio_to_baseline": ratio, "ratio_ci_low": float(np.exp(log_ratio - Z95 * std)),
           "ratio_ci_high": float(np.exp(log_ratio + Z95 * std)),
           parameter.quantity: float(size), parameter.quantity_std: float(abs(d_size) * std)}
    if parameter is TYRE:  # and the tyre's stiffness change, keyed as a stiffness change is
        out[SPRING.quantity] = 100.0 * (ratio - 1)
    return out


def _evidence(name: str, baseline: Baseline, position: str, result: CornerIdentification,
              mean_log: float) -> dict[str, float]:
    level = baseline.levels[position][name]
    column = BY_NAME[name].ratio_column
    ev = {f"baseline_{column}": level.ratio, f"current_{column}": float(np.exp(mean_log))}
    for q, v in peak_values(result).items():
        ev[f"baseline_{q}"] = baseline.peaks[position][q]
        ev[f"current_{q}"] = v
    return ev


def _with_window(chain: Chain, w: float, x: float, restart_size: bool = False) -> Chain:
    """The run with one more window (weight w, log ratio x): a run's first window is held back
    (``first_*``), later ones enter the size's sums; ``restart_size``: this window alone."""
    if restart_size:
        return dataclasses.replace(chain, run_sum_w=w, run_sum_wx=w * x,
                                   run_windows=chain.run_windows + 1)
    if chain.run_windows == 0:
        return dataclasses.replace(chain, first_w=w, first_wx=w * x, run_windows=1)
    return dataclasses.replace(chain, run_sum_w=chain.run_sum_w + w,
                               run_sum_wx=chain.run_sum_wx + w * x,
                               run_windows=chain.run_windows + 1)


def _size(chain: Chain) -> tuple[float, float]:
    """(mean log ratio, its weight) of the size's windows (the first one alone if no others)."""
    if chain.run_sum_w == 0.0:
        return chain.first_wx / chain.first_w, chain.first_w
    return chain.run_sum_wx / chain.run_sum_w, chain.run_sum_w


def _advance(chain: Chain, name: str, position: str, result: CornerIdentification,
             baseline: Baseline, params: VehicleParameters):
    """One window through one chain -> (chain, fault, event): event "opened", "updated" or
    "resolved" with the fault it concerns, or None with None."""
    h, h_shewhart = thresholds(len(baseline.levels))
    level = baseline.levels[position][name]
    x, sigma = result.log_ratio(name)
    s = np.hypot(sigma, level.tau)
    z_raw = float((x - level.log_ratio) / s)
    z = float(np.clip(z_raw, -Z_CLIP, Z_CLIP))
    w = 1.0 / s**2
    if chain.fault is not None:  # open: update the size, test for a return to baseline
        run = _with_window(chain, w, x)
        mean, sum_w = _size(run)
        m = (mean - level.log_ratio) / s
        llr = float(np.clip(((z_raw - m) ** 2 - z_raw**2) / 2, -Z_CLIP, Z_CLIP))
        resolve = max(0.0, chain.resolve + llr)
        d_log, d_std = mean - level.log_ratio, float(np.hypot(1 / np.sqrt(sum_w), level.std))
        fault = dataclasses.replace(chain.fault, estimate=_estimate(name, d_log, d_std, params),
                                    evidence=_evidence(name, baseline, position, result, mean))
        if resolve > RESOLVE_LOG_ODDS:
            resolved = dataclasses.replace(fault, status="resolved", resolved_at_s=result.end_s)
            return Chain(), resolved, "resolved"
        return dataclasses.replace(run, resolve=resolve, fault=fault), fault, "updated"
    k = K_REF + 2 * level.std / s
    s_new = max(0.0, float(chain.s - z - k))
    shewhart = (x - level.log_ratio) / np.hypot(s, level.std) < -h_shewhart
    if s_new == 0.0 and not shewhart:
        return Chain(), None, None
    start = chain.run_start_s if chain.run_start_s is not None else result.start_s
    run = dataclasses.replace(_with_window(chain, w, x, restart_size=shewhart), s=s_new,
                              run_start_s=start, trace=(chain.trace + (s_new,))[-TRACE_WINDOWS:])
    if s_new <= h and not shewhart:
        return run, None, None
    mean, sum_w = _size(run)
    d_std = float(np.hypot(1 / np.sqrt(sum_w), level.std))
    kind = BY_NAME[name].kind
    fault = Fault(key=f"{kind}:{position}:{start:.3f}", kind=kind,
                  position=position, status="open", evidence_from_s=start,
                  detected_at_s=result.end_s, resolved_at_s=None,
                  estimate=_estimate(name, mean - level.log_ratio, d_std, params),
                  evidence=_evidence(name, baseline, position, result, mean))
    return dataclasses.replace(run, fault=fault), fault, "opened"


def step(state: DetectorState, results: Mapping[str, CornerIdentification], moving_s: float,
         params: VehicleParameters) -> Step:
    """Advance the vehicle's state by one window (identifications keyed by position, in data order).

    While the baseline learns, the window feeds it; afterwards each usable corner result
    advances its three chains. ``moving_s``: the window's seconds above 5 km/h. Pure: returns
    the new state and the faults opened, updated and resolved by this window.
    """
    end = max((r.end_s for r in results.values()), default=state.analyzed_through_s)
    if not state.baseline.ready:
        baseline = update_baseline(state.baseline, results, moving_s)
        return Step(dataclasses.replace(state, baseline=baseline, analyzed_through_s=end))
    chains = dict(state.chains)
    events: dict[str, list[Fault]] = {"opened": [], "updated": [], "resolved": []}
    for position, result in results.items():
        if not result.usable or position not in state.baseline.levels:
            continue
        relearning = state.baseline.relearning.get(position)
        for name in PARAMETER_NAMES:
            if relearning is not None and name in relearning.parameters:
                continue
            key = f"{position}/{name}"
            chains[key], fault, event = _advance(chains.get(key, Chain()), name, position,
                                                 result, state.baseline, params)
            if event:
                events[event].append(fault)
    new = dataclasses.replace(state, chains=chains, analyzed_through_s=end,
                              baseline=update_baseline(state.baseline, results, moving_s))
    return Step(new, **{k: tuple(v) for k, v in events.items()})


def relearn_corner(state: DetectorState, position: str, parameters: tuple[str, ...],
                   from_s: float) -> DetectorState:
    """The state after maintenance at a corner: its ``parameters`` learned again from data time
    ``from_s`` (:func:`detectors.baseline.relearn`) and their chains started afresh, so their
    open faults leave the state (the caller records how they were resolved). A baseline still
    learning starts afresh, with every chain."""
    baseline = relearn(state.baseline, position, parameters, from_s)
    if not baseline.ready:
        return dataclasses.replace(state, baseline=baseline, chains={})
    chains = {k: c for k, c in state.chains.items()
              if k not in {f"{position}/{name}" for name in parameters}}
    return dataclasses.replace(state, baseline=baseline, chains=chains)
