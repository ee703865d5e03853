"""Sequential fault decisions per corner and parameter against the healthy baseline (CUSUM).

For each corner and parameter (tyre stiffness, damper, spring; log ratios ``x_n`` with stds
``sigma_n`` from the identification) and the baseline level ``mu_b`` (std ``sigma_b``, extra
scatter ``tau``), each usable window gives the standardised deviation

    z_n = (x_n - mu_b) / s_n,    s_n = sqrt(sigma_n^2 + tau^2),

clipped to +-``Z_CLIP`` (so that no single window, however odd, raises a fault). A fault is a
*loss* of stiffness or damping, so a lower one-sided CUSUM runs on it:

    S_n = max(0, S_{n-1} - z_n - k_n),   k_n = K_REF + 2 sigma_b / s_n,   alarm when S_n > h

(the reference ``K_REF`` = 0.5 targets shifts of one standard deviation and more; the
``2 sigma_b / s_n`` term absorbs an error of the baseline's own centre up to two of its
standard deviations, which would otherwise bias every later z alike).

**False-alarm budget and threshold.** ``FALSE_ALARMS_PER_1000_H`` = 1 false alarm per 1000
vehicle-hours, shared by ``CHAINS_PER_VEHICLE`` = 12 chains (4 corners x 3 parameters) and
spent at ``3600 / WINDOW_S`` = 60 windows an hour, so each chain needs an in-control average run
length ARL0 = 12 * 1000 * 60 = 720 000 windows. Siegmund's approximation for N(0, 1) increments

    ARL0(h) = (exp(2 k b) - 2 k b - 1) / (2 k^2),   b = h + 1.166

solved for h gives ``THRESHOLD_H`` (11.7 at k = 0.5). Clipping only shortens the increments'
tails, so the true ARL0 is longer still. With ``Z_CLIP`` = 4 a fault needs at least four windows
(four minutes of usable driving).

A run starts when S leaves 0: ``evidence_from`` is the start of its first window and
``detected_at`` the end of the window where ``S > h``. The fault's size is the inverse-variance
mean of the log ratios since ``evidence_from`` against the baseline and is updated while the
fault stays open. It resolves when the windows favour the baseline over the fault's level by
Wald's odds of 1000:1: ``R_n = max(0, R_{n-1} + l_n)``,
``l_n = clip(((z_n - m)^2 - z_n^2) / 2, +-Z_CLIP)`` (z_n unclipped here), ``m`` the fault level in
units of ``s_n``,
resolved when ``R_n > log 1000``; the chain then starts afresh.

Payload, speed and road are nuisance parameters of the identification, not chains: they never
raise a fault. No decision is taken while the baseline is learning.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Mapping

import numpy as np
import scipy.optimize

from model.parameters import VehicleParameters, pressure_drop_pct

from .version import DETECTOR_VERSION
from .baseline import PARAMETERS, Baseline, peak_values, update_baseline
from .identification import Z95, CornerIdentification
from .windows import WINDOW_S

FALSE_ALARMS_PER_1000_H = 1.0
CHAINS_PER_VEHICLE = 12
K_REF = 0.5
Z_CLIP = 4.0
RESOLVE_LOG_ODDS = float(np.log(1000.0))
TRACE_WINDOWS = 120
FAULT_KINDS = {"tyre_stiffness": "tyre_under_inflation", "damper": "damper_wear",
               "spring": "spring_weakening"}


def siegmund_arl(h: float, k: float = K_REF) -> float:
    """In-control ARL of a one-sided CUSUM on N(0,1) increments: (e^{2kb} - 2kb - 1)/(2k^2), b = h + 1.166."""
    b = h + 1.166
    return (np.exp(2 * k * b) - 2 * k * b - 1) / (2 * k**2)


def cusum_threshold(false_alarms_per_1000_h: float = FALSE_ALARMS_PER_1000_H,
                    chains: int = CHAINS_PER_VEHICLE, window_s: float = WINDOW_S,
                    k: float = K_REF) -> float:
    """h such that ``chains`` CUSUMs over windows of ``window_s`` spend the vehicle's budget."""
    arl0 = chains * (1000.0 / false_alarms_per_1000_h) * 3600.0 / window_s
    return float(scipy.optimize.brentq(lambda h: siegmund_arl(h, k) - arl0, 0.0, 100.0))


THRESHOLD_H = cusum_threshold()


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
    run_sum_w: float = 0.0
    run_sum_wx: float = 0.0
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
    def from_dict(cls, d: dict) -> "DetectorState":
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


def _estimate(name: str, log_ratio: float, std: float, params: VehicleParameters) -> dict[str, float]:
    """The contract's estimate of a change of size exp(log_ratio) (std of the log ratio)."""
    ratio = float(np.exp(log_ratio))
    out = {"ratio_to_baseline": ratio, "ratio_ci_low": float(np.exp(log_ratio - Z95 * std)),
           "ratio_ci_high": float(np.exp(log_ratio + Z95 * std))}
    if name == "tyre_stiffness":
        alpha = params.tyre_carcass_share
        drop = float(pressure_drop_pct(ratio, alpha))
        out.update(pressure_drop_pct=drop, pressure_drop_pct_std=100.0 * ratio * std / (1 - alpha),
                   stiffness_change_pct=100.0 * (ratio - 1))
    else:
        key = "damping_change_pct" if name == "damper" else "stiffness_change_pct"
        out.update({key: 100.0 * (ratio - 1), f"{key}_std": 100.0 * ratio * std})
    return out


def _evidence(name: str, baseline: Baseline, position: str, result: CornerIdentification,
              mean_log: float) -> dict[str, float]:
    level = baseline.levels[position][name]
    ev = {f"baseline_{name}_ratio": level.ratio, f"current_{name}_ratio": float(np.exp(mean_log))}
    for q, v in peak_values(result).items():
        ev[f"baseline_{q}"] = baseline.peaks[position][q]
        ev[f"current_{q}"] = v
    return ev


def _advance(chain: Chain, name: str, position: str, result: CornerIdentification,
             baseline: Baseline, params: VehicleParameters):
    """One window through one chain -> (chain, event) with event None/"opened"/"updated"/"resolved"."""
    level = baseline.levels[position][name]
    x, sigma = result.log_ratio(name)
    s = np.hypot(sigma, level.tau)
    z_raw = float((x - level.log_ratio) / s)
    z = float(np.clip(z_raw, -Z_CLIP, Z_CLIP))
    w = 1.0 / s**2
    if chain.fault is not None:  # open: update the size, test for a return to baseline
        sum_w, sum_wx = chain.run_sum_w + w, chain.run_sum_wx + w * x
        mean = sum_wx / sum_w
        m = (mean - level.log_ratio) / s
        llr = float(np.clip(((z_raw - m) ** 2 - z_raw**2) / 2, -Z_CLIP, Z_CLIP))
        resolve = max(0.0, chain.resolve + llr)
        d_log, d_std = mean - level.log_ratio, float(np.hypot(1 / np.sqrt(sum_w), level.std))
        fault = dataclasses.replace(chain.fault, estimate=_estimate(name, d_log, d_std, params),
                                    evidence=_evidence(name, baseline, position, result, mean))
        if resolve > RESOLVE_LOG_ODDS:
            return Chain(), dataclasses.replace(fault, status="resolved", resolved_at_s=result.end_s), "resolved"
        return dataclasses.replace(chain, run_sum_w=sum_w, run_sum_wx=sum_wx, resolve=resolve,
                                   fault=fault), fault, "updated"
    k = K_REF + 2 * level.std / s
    s_new = max(0.0, float(chain.s - z - k))
    if s_new == 0.0:
        return Chain(), None, None
    start = chain.run_start_s if chain.run_start_s is not None else result.start_s
    run = dataclasses.replace(chain, s=s_new, run_start_s=start, run_sum_w=chain.run_sum_w + w,
                              run_sum_wx=chain.run_sum_wx + w * x,
                              trace=(chain.trace + (s_new,))[-TRACE_WINDOWS:])
    if s_new <= THRESHOLD_H:
        return run, None, None
    mean = run.run_sum_wx / run.run_sum_w
    d_std = float(np.hypot(1 / np.sqrt(run.run_sum_w), level.std))
    fault = Fault(key=f"{FAULT_KINDS[name]}:{position}:{start:.3f}", kind=FAULT_KINDS[name],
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
        for name in PARAMETERS:
            key = f"{position}/{name}"
            chains[key], fault, event = _advance(chains.get(key, Chain()), name, position,
                                                 result, state.baseline, params)
            if event:
                events[event].append(fault)
    new = dataclasses.replace(state, chains=chains, analyzed_through_s=end)
    return Step(new, **{k: tuple(v) for k, v in events.items()})
