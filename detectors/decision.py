"""Fault decisions per corner and parameter against the healthy baseline: CUSUM + scan.

For each corner and parameter (tyre stiffness, damper, spring) each usable window's
identification gives the parameter's **single-fault estimate** ``x_n`` with std ``sigma_n``
(detectors.baseline.single_fault: its log ratio conditioned on the corner's other two at their
levels, the likelihood ratio's statistic for that part alone having changed; 1.7 times sharper
for k_t where the fitted coherency is partial, and what tells a soft tyre from a worn damper).
With the level of those
estimates ``mu_b`` (std ``sigma_b``, extra scatter ``tau``), each gives the deviation
``y_n = x_n - mu_b`` with std ``s_n = sqrt(sigma_n^2 + m_n^2 + tau^2)``, where ``m_n^2`` is the
window's misfit variance: how much more the estimate scatters between the window's segments
than ``sigma_n^2`` says (``d^T (V - C) d`` along the estimate's direction d in the monitored
vector, V the segments' sandwich covariance and C the stated one), where significantly more
(at 5 %: detectors.identification.misfit_limit), else 0. A window the model explains keeps
its std but for 1 in 20; one whose segments disagree (a transient, a change the fitted
spectrum cannot follow, an onset inside it) counts for what its segments show. The
baseline's own error ``e_b ~ N(0, sigma_b^2)`` is common to every y. A fault is a *loss* of
stiffness or damping, so every rule is one-sided (low):

* **CUSUM** (small, lasting changes) on ``z_n = y_n / s_n`` clipped to +-``Z_CLIP`` (so that one
  odd window adds at most 4 to it):

      S_n = max(0, S_{n-1} - clip(z_n) - k_n),   k_n = K_REF + 2 sigma_b / s_n,   alarm when S_n > h

  (the reference ``K_REF`` = 0.5 targets shifts of one standard deviation and more; the
  ``2 sigma_b / s_n`` term absorbs an error of the baseline's own centre up to two of its
  standard deviations, which would otherwise bias every later z alike).
* **Scan** (a generalised likelihood ratio over the fault's unknown size and onset): for each
  run length L of ``SCAN_LENGTHS`` the last L windows' weighted mean against the baseline,

      A_L = sum w_i,   B_L = sum w_i y_i   (w_i = 1 / s_i^2, the last L windows),
      zeta_L = (B_L / A_L) / sqrt(1 / A_L + sigma_b^2),

  is exactly N(0, 1) on a healthy corner: ``y ~ N(delta 1, D + sigma_b^2 1 1^T)``, and by
  Sherman-Morrison the likelihood ratio of a shift delta, maximised over delta, is
  ``zeta_L^2 / 2`` (the baseline's error enters once, not as a margin on every window). L = 1
  is the one-window (Shewhart) test: alarm when ``zeta_1 < -h_1``. A single window is the one
  test no clipping protects from its own tail, and the misfit variance is what gives it one
  worth the name: on the second simulator's healthy development cars (tests/support: potholes,
  joints, partial coherency, speed changes) the single-fault z on the stated std alone had 9 of
  5181 windows beyond 4 stds and 3 beyond 5 (a Gaussian's: 0.2 and 0.002); on three of those
  drives the five windows beyond 4.5 had segments that scatter 4.9-13.7 times as much as
  stated, and widened by their misfit they lie within 3.6. Until detector version 9 the
  one-window test took the marginal estimate, whose stated std is larger, for that tail; on
  the single-fault estimate, widened, it found a 35 % under-inflation within a minute in 5 of
  10 development runs against 1 (``ridewatch bench scenarios --statistical``, README) at no
  false alarm more. A window acts alone only where its misfit can be judged: with at least
  ``ONE_WINDOW_MIN_SEGMENTS`` = 4 segments (with two or three the misfit test has one or two
  degrees of freedom, its 95 % point 3.8 or 3.0 times the stated variance, so that only a gross
  misfit shows; the windows of the development drives' false alarms and near misses beyond
  4.5 stated stds whose segments were counted, six, had two or three, the one left after the
  widening two, at 25 km/h about a stop). Such windows, 11 % of the second simulator's, still
  enter the runs. Longer runs alarm when ``min_{L >= 2} zeta_L < -h_L``, with each window's
  y clipped to ``+-Z_CLIP s_i`` as in the CUSUM: a window that alone nearly passes h_1 must not
  carry a run with one ordinary window (the one-window test has a margin for the tail of a
  single window's error, the runs' Gaussian thresholds have none; clipping thins the sums'
  tails, so their bound holds up to terms in ``P(|y_i| > 4 s_i)``). A step of d window-stds
  stands ``d sqrt(L) / sqrt(1 + L sigma_b^2 / s^2)`` out after L windows:
  a 20 % under-inflation (about 3.5 stds a window on clean data) passes in three windows, where
  the CUSUM, whose increment is capped at ``Z_CLIP - k_n`` a window, takes five. From 2 on the
  lengths grow by at most 1.5, so a run of any length m is within a factor 1.5 of a tested one,
  which keeps at least ``sqrt(1 / 1.5)`` = 82 % of its zeta; the longest, 128 windows, is an
  hour of data.
* **Onset tests** (a change inside the previous window): a fault that starts within a window
  leaves that window's estimate part of the way, and the one-window test of the next, the first
  whole one after the onset, then acts on 30 s of the fault where up to 58 s of it are in the
  data. Each window's result carries its last j segments alone (``tails``,
  detectors.identification.tail_fits: j of ``TAIL_SEGMENTS`` = 2-5, the last 12-24 s of a
  window of six), and each of them joins the next window as a run of its own,

      zeta_j = (w_n y_n + w_j y_j) / (w_n + w_j) / sqrt(1 / (w_n + w_j) + sigma_b^2)

  (both y clipped as in the longer runs), with the longer runs' threshold, where the previous
  usable window ends where this one starts. On a healthy corner it is N(0, 1) as far as the
  tail's and the window's stated stds hold (they share no samples; the baseline's error enters
  once): the healthy tails' z of the second simulator's development drives scatter 0.86-0.97
  (1236 tails of 16 drives), and on the project simulator's (tests/detectors) a two-segment
  tail's 1.17 +- 0.13, a refit of its segments' alike. Like a run of two windows it passes only
  where two stretches of data, each clipped to 4 of its stds, both stand about 3.5 or more out,
  so that the heavy tail of one window's error enters it as it enters the two-window run. It
  stands ``d (1 + r_j) / sqrt(1 + r_j)`` out for a step of d window-stds whose onset precedes the
  tail, ``r_j = w_j / w_n`` (about j / 6 of a window's information where the extra scatter tau is
  small): a factor up to ``sqrt(11 / 6)`` = 1.35 on the first whole window's. On 20 development
  drives of the second simulator (tests/support, seeds 800-819) a 35 % under-inflation was found
  within a driving minute 16 times against 13 without them, and the -20 % drives (820-839) kept
  their 13 within 3 minutes at the runs' threshold raised from 5.26 to 5.31.

**A second fault at a corner.** The estimates hold the corner's other parameters at their
levels also while one of them has a fault open, so the open fault leaks into the others'
estimates by the regression coefficient ``-C_fo (C_oo + T_o)^-1``, and a second, wrong fault
can follow it (a spring 11 % weak eight minutes into a 20 % tyre fault). Releasing an open
fault's parameter from the others' estimates (the two-fault estimate) removes that leak under
the model, and was measured (``ridewatch bench calibration``, 12 cars a case): cars
registered with their true parameters went from 2 secondary faults in 24 drives to none, but
under the generic profile's misspecified model from 15 to 25 in 96 drives, where the fit's
shift from the first fault is not the covariance's and holding its parameter cancels part of
it. It was not kept.

**False-alarm budget and thresholds.** ``FALSE_ALARMS_PER_1000_H`` = B = 1 false alarm per
1000 vehicle-hours, shared by the vehicle's C chains, ``CHAINS_PER_CORNER`` = 3 per monitored
corner (C = 3 for the usual front-left pair of nodes, 12 for a car instrumented at all four
corners), at ``W = 3600 / WINDOW_S`` = 120 windows an hour, and split between the three tests,
a third each (``CUSUM_SHARE``, ``ONE_WINDOW_SHARE``, ``SCAN_SHARE``; a union bound: the vehicle's
false-alarm rate is at most the sum):

* CUSUM: each chain needs an in-control average run length
  ``ARL0 = C W 1000 / (B share)`` (4 320 000 windows at C = 12). Siegmund's
  approximation for N(0, 1) increments ``ARL0(h) = (exp(2 k b) - 2 k b - 1) / (2 k^2)``,
  ``b = h + 1.166``, solved for h gives the threshold (:func:`thresholds`: 12.0 at C = 3, 13.4
  at C = 12, k = 0.5). Clipping only shortens the increments' tails and ``k_n >= K_REF``, so
  the true ARL0 is longer still.
* One window: a chain-window may exceed with probability ``p = share B / (1000 C W)``
  (2.3e-7 at C = 12), and ``h_1 = Phi^-1(1 - p / ONE_WINDOW_TAIL_MARGIN)`` (5.21 at C = 3, 5.46
  at C = 12) with a margin of ``ONE_WINDOW_TAIL_MARGIN`` = 10 on the tail probability: the
  Gaussian tail of one window's z is checked on simulated healthy drives (tests/detectors,
  ``ridewatch bench scenarios``) only to about 3.5 sigma; beyond, the budget still holds if the
  real tail at h_1 is up to 10 times the Gaussian one.
* Longer runs and onset tests: the same p, split evenly (Bonferroni) over the 13 lengths
  ``L >= 2`` and the 4 onset tests (``SCAN_TESTS`` = 17): ``h_L = Phi^-1(1 - p / 17)`` (5.31
  at C = 3, 5.56 at C = 12). Every chain-window raises at most one alarm, so bounding each
  window's exceedance bounds the rate however strongly the zeta are correlated (adjacent
  lengths from 2 on by ``sqrt(2/3)`` to ``sqrt(3/4)``, nested tails more, so the bound is
  close: tests/detectors measures it for the runs). No tail margin: a mean over two windows,
  or over a window and a tail, each clipped, has a thinner tail than one window.

With ``WINDOW_S`` = 30 s a 35 % under-inflation (-24 % of k_t, about 6 stds a window on
the project's simulator) passes h_1 in the first whole window after its onset most of the time
and the two-window scan in the next: detected within a minute or two; a 20 % one passes the
scan in three windows; smaller faults accumulate in the CUSUM and the long runs of the scan.

A CUSUM run starts when S leaves 0: ``evidence_from`` is the start of its first window and
``detected_at`` the end of the window that raised the alarm. The fault's size is the
inverse-variance mean of the log ratios of the run's windows against the baseline, **without
the run's first window** once there are others (that window usually straddles the onset, so it
holds only part of the change and would bias the size towards zero). A scan alarm's size is the
L windows' that raised it (the one window after a one-window alarm: a step, the windows before it
predate it; an onset test's tail and window); its evidence starts with them, or with the
CUSUM's run where that started earlier (Page's estimate of the change point). It is
updated while the fault stays open. It resolves when the windows favour the baseline over the
fault's level by Wald's odds of 1000:1: ``R_n = max(0, R_{n-1} + l_n)``,
``l_n = clip(((z_n - m)^2 - z_n^2) / 2, +-RESOLVE_CLIP)`` (z_n unclipped here), ``m`` the fault
level in units of ``s_n``, resolved when ``R_n > log 1000``; the chain then starts afresh. One
window adds at most ``RESOLVE_CLIP`` = 2 to R, so a resolution takes four windows (two minutes)
that favour the baseline: a pair of outlying windows does not resolve a fault that is still there
(on the second simulator's development drives, 3 of 96 faults still present were resolved with
a clip of 4, 1 with 2), and a fault sized large from the few windows that raised it
(the scan alarms when they happen to be extreme) is not resolved by two windows nearer its
true level.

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

from .baseline import (
    Baseline,
    ParameterBaseline,
    peak_values,
    relearn,
    single_fault,
    single_fault_direction,
    update_baseline,
)
from .identification import TAIL_SEGMENTS, Z95, CornerIdentification, SegmentTail
from .version import DETECTOR_VERSION
from .vocabulary import BY_NAME, FAULT_PARAMETERS, PARAMETER_NAMES, SPRING, TYRE
from .wheelbase import LEARNING, NOT_SHOWN, WheelbaseLearning
from .windows import WINDOW_S

FALSE_ALARMS_PER_1000_H = 1.0
#: One chain per fault parameter at each monitored corner.
CHAINS_PER_CORNER = len(FAULT_PARAMETERS)
#: A car instrumented at all four corners: the default of the budget's functions.
FULL_CAR_CHAINS = 4 * CHAINS_PER_CORNER
#: The budget's shares (module docstring): the CUSUM, the one-window test, the scan's longer runs.
CUSUM_SHARE = ONE_WINDOW_SHARE = SCAN_SHARE = 1.0 / 3.0
ONE_WINDOW_TAIL_MARGIN = 10.0
#: The fewest segments of a window the one-window test acts on alone (module docstring).
ONE_WINDOW_MIN_SEGMENTS = 4
#: Run lengths (windows) of the scan, from 2 on each at most 1.5 times the one before.
SCAN_LENGTHS = (1, 2, 3, 4, 6, 8, 12, 16, 24, 32, 48, 64, 96, 128)
K_REF = 0.5
Z_CLIP = 4.0
RESOLVE_CLIP = 2.0
RESOLVE_LOG_ODDS = float(np.log(1000.0))
TRACE_WINDOWS = 120


def siegmund_arl(h: float, k: float = K_REF) -> float:
    """In-control ARL of a one-sided CUSUM on N(0,1) increments (Siegmund):
    (e^{2kb} - 2kb - 1)/(2k^2), b = h + 1.166."""
    b = h + 1.166
    return (np.exp(2 * k * b) - 2 * k * b - 1) / (2 * k**2)


def cusum_threshold(false_alarms_per_1000_h: float = FALSE_ALARMS_PER_1000_H,
                    chains: int = FULL_CAR_CHAINS, window_s: float = WINDOW_S,
                    k: float = K_REF, share: float = CUSUM_SHARE) -> float:
    """h such that ``chains`` CUSUMs over windows of ``window_s`` spend ``share`` of the budget:
    ARL0(h) = chains * 1000 / (budget * share) * 3600 / window_s."""
    arl0 = chains * (1000.0 / (false_alarms_per_1000_h * share)) * 3600.0 / window_s
    return float(scipy.optimize.brentq(lambda h: siegmund_arl(h, k) - arl0, 0.0, 100.0))


def exceedance_probability(false_alarms_per_1000_h: float = FALSE_ALARMS_PER_1000_H,
                           chains: int = FULL_CAR_CHAINS, window_s: float = WINDOW_S,
                           share: float = ONE_WINDOW_SHARE) -> float:
    """p: exceedances allowed per chain-window, share * budget / (1000 h * chains * windows/h)."""
    return share * false_alarms_per_1000_h / 1000.0 / (chains * 3600.0 / window_s)


def one_window_threshold(margin: float = ONE_WINDOW_TAIL_MARGIN, **budget) -> float:
    """h_1 = Phi^-1(1 - p / margin) (module docstring); ``budget``: exceedance_probability's."""
    return float(-scipy.stats.norm.ppf(exceedance_probability(**budget) / margin))


#: The tests the scan's share is split between: its run lengths L >= 2 and the onset tests, one
#: per tail of the previous window (module docstring).
SCAN_TESTS = len(SCAN_LENGTHS) - 1 + len(TAIL_SEGMENTS)


def scan_threshold(**budget) -> float:
    """h_L = Phi^-1(1 - p / n) for each of the n = :data:`SCAN_TESTS` scan runs L >= 2 and
    onset tests (module docstring)."""
    budget.setdefault("share", SCAN_SHARE)
    return float(-scipy.stats.norm.ppf(exceedance_probability(**budget) / SCAN_TESTS))


@dataclass(frozen=True)
class Thresholds:
    """A vehicle's alarm thresholds: CUSUM h, one window h_1, longer scan runs h_L."""

    cusum: float
    one_window: float
    scan: float

    def scan_limit(self, length: int) -> float:
        """The threshold of the scan's run of ``length`` windows."""
        return self.one_window if length == 1 else self.scan


@functools.cache
def thresholds(monitored_corners: int) -> Thresholds:
    """The thresholds of a vehicle whose baseline monitors this many corners."""
    chains = CHAINS_PER_CORNER * monitored_corners
    return Thresholds(cusum_threshold(chains=chains), one_window_threshold(chains=chains),
                      scan_threshold(chains=chains))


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


Entry = tuple[float, float, float]  #: (start_s, w = 1 / s^2, x) of a window or a tail


@dataclass(frozen=True)
class Chain:
    """CUSUM and scan state of one corner and parameter: ``run_*`` accumulate the size's windows
    (a CUSUM run's since it started, a scan alarm's L windows, then every window while the fault
    is open); ``recent`` holds the scan's windows (start, w = 1/s^2, x) while no fault is open."""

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
    recent: tuple[Entry, ...] = ()
    #: The last window's tails (start, w, x) while no fault is open: the onset test's.
    tails: tuple[Entry, ...] = ()


@dataclass(frozen=True)
class DetectorState:
    """Everything the decision needs to resume: baseline, chains, data time analysed through,
    and the wheelbase a car registered with a class profile learns before its baseline
    (detectors.wheelbase)."""

    baseline: Baseline = field(default_factory=Baseline)
    chains: Mapping[str, Chain] = field(default_factory=dict)  #: "<position>/<parameter>"
    analyzed_through_s: float | None = None
    version: str = DETECTOR_VERSION
    wheelbase: WheelbaseLearning = field(default_factory=WheelbaseLearning)

    @property
    def open_faults(self) -> tuple[Fault, ...]:
        return tuple(c.fault for c in self.chains.values() if c.fault is not None)

    def to_dict(self) -> dict:
        return {"baseline": self.baseline.to_dict(), "version": self.version,
                "analyzed_through_s": self.analyzed_through_s,
                "chains": {k: dataclasses.asdict(c) for k, c in self.chains.items()},
                "wheelbase": self.wheelbase.to_dict()}

    @classmethod
    def from_dict(cls, d: dict) -> DetectorState:
        chains = {}
        for k, c in d["chains"].items():
            c = dict(c, trace=tuple(c["trace"]),
                     **{k: tuple(tuple(r) for r in c.get(k, ())) for k in ("recent", "tails")})
            c["fault"] = Fault(**c["fault"]) if c["fault"] is not None else None
            chains[k] = Chain(**c)
        return cls(baseline=Baseline.from_dict(d["baseline"]), chains=chains,
                   analyzed_through_s=d["analyzed_through_s"], version=d["version"],
                   wheelbase=cls.wheelbase_of(d))

    @staticmethod
    def wheelbase_of(d: dict) -> WheelbaseLearning:
        """The wheelbase learning of a stored state (:meth:`to_dict`), read alone. A state
        stored before version 12 has a ready baseline learned against the wheelbase in force
        (``not_shown``), or is learning."""
        if "wheelbase" in d:
            return WheelbaseLearning.from_dict(d["wheelbase"])
        return WheelbaseLearning(status=NOT_SHOWN if d["baseline"]["status"] == "ready"
                                 else LEARNING)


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
              deviation: float) -> dict[str, float]:
    """The fault's evidence: the baseline's (marginal) ratio and the current one, that ratio
    times ``exp(deviation)`` (the size's log ratio to the baseline), and the peaks."""
    level = baseline.levels[position][name]
    column = BY_NAME[name].ratio_column
    ev = {f"baseline_{column}": level.ratio,
          f"current_{column}": float(np.exp(level.log_ratio + deviation))}
    for q, v in peak_values(result).items():
        ev[f"baseline_{q}"] = baseline.peaks[position][q]
        ev[f"current_{q}"] = v
    return ev


def _with_window(chain: Chain, w: float, x: float) -> Chain:
    """The run with one more window (weight w, log ratio x): a CUSUM run's first window is held
    back (``first_*``), later ones enter the size's sums."""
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


def _scan_alarm(recent: tuple[Entry, ...], tails: tuple[Entry, ...], level: ParameterBaseline,
                limits: Thresholds, one_window: bool) -> tuple[Entry, ...] | None:
    """The windows of the scan's run (the last L of ``recent``, L of ``SCAN_LENGTHS``) or of the
    onset test (a tail of the previous window, of ``tails``, and the last window) whose zeta
    (module docstring: the last window's own y for L = 1 where ``one_window``, every entry's
    clipped y in the others) is furthest past its threshold, or None when none is past."""
    def weighed(entries) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(w, y, y clipped to +-Z_CLIP of its std) of ``entries`` against the baseline."""
        w = np.array([e[1] for e in entries], float)
        y = np.array([e[2] for e in entries], float) - level.log_ratio
        return w, y, np.clip(y, -Z_CLIP / np.sqrt(w), Z_CLIP / np.sqrt(w))

    w, y, y_clipped = weighed(recent[::-1])
    w_tail, _, y_tail = weighed(tails)
    lengths = np.array([n for n in SCAN_LENGTHS if n <= w.size])
    a = np.concatenate([np.cumsum(w)[lengths - 1], w[0] + w_tail])
    b = np.concatenate([np.cumsum(w * y_clipped)[lengths - 1],
                        w[0] * y_clipped[0] + w_tail * y_tail])
    if one_window:  # its own y, unclipped (clipped, one window cannot pass h_1)
        b[0] = w[0] * y[0]
    runs = [recent[-n:] for n in lengths] + [(tail, recent[-1]) for tail in tails]
    limit = [limits.scan_limit(int(n)) for n in lengths] + [limits.scan] * len(tails)
    margin = (b / a) / np.sqrt(1.0 / a + level.std**2) + np.array(limit)
    worst = int(np.argmin(margin))
    return runs[worst] if margin[worst] < 0.0 else None


def single_fault_estimate(result: CornerIdentification | SegmentTail, name: str, baseline: Baseline,
                          position: str) -> tuple[float, float]:
    """(x, s): the single-fault log ratio of ``name`` that the tests take at ``position``, from
    a window's monitored vector and covariance (CornerIdentification.monitored), the corner's
    other parameters held at their levels but those it is relearning, and its std with the
    window's misfit variance and the level's extra scatter, ``s = sqrt(sigma^2 + m^2 + tau^2)``
    (module docstring)."""
    relearning = baseline.relearning.get(position)
    given = tuple(n for n in PARAMETER_NAMES
                  if relearning is None or n not in relearning.parameters)
    levels = baseline.levels[position]
    v, C = result.monitored()
    x, sigma = single_fault(v, C, levels, name, given)
    misfit = result.misfit_variance(single_fault_direction(C, levels, name, given))
    tau = baseline.single_fault_levels[position][name].tau
    return x, float(np.sqrt(sigma**2 + misfit + tau**2))


def _advance(chain: Chain, name: str, position: str, result: CornerIdentification,
             baseline: Baseline, params: VehicleParameters):
    """One window through one chain -> (chain, fault, event): event "opened", "updated" or
    "resolved" with the fault it concerns, or None with None."""
    limits = thresholds(len(baseline.levels))
    level = baseline.single_fault_levels[position][name]
    x, s = single_fault_estimate(result, name, baseline, position)
    z_raw = float((x - level.log_ratio) / s)
    z = float(np.clip(z_raw, -Z_CLIP, Z_CLIP))
    w = 1.0 / s**2
    if chain.fault is not None:  # open: update the size, test for a return to baseline
        run = _with_window(chain, w, x)
        mean, sum_w = _size(run)
        m = (mean - level.log_ratio) / s
        llr = float(np.clip(((z_raw - m) ** 2 - z_raw**2) / 2, -RESOLVE_CLIP, RESOLVE_CLIP))
        resolve = max(0.0, chain.resolve + llr)
        d_log, d_std = mean - level.log_ratio, float(np.hypot(1 / np.sqrt(sum_w), level.std))
        fault = dataclasses.replace(chain.fault, estimate=_estimate(name, d_log, d_std, params),
                                    evidence=_evidence(name, baseline, position, result, d_log))
        if resolve > RESOLVE_LOG_ODDS:
            resolved = dataclasses.replace(fault, status="resolved", resolved_at_s=result.end_s)
            return Chain(), resolved, "resolved"
        return dataclasses.replace(run, resolve=resolve, fault=fault), fault, "updated"
    recent = (chain.recent + ((result.start_s, w, x),))[-SCAN_LENGTHS[-1]:]
    tails = tuple((tail.start_s, 1.0 / tail_s**2, tail_x) for tail in result.tails or ()
                  for tail_x, tail_s in [single_fault_estimate(tail, name, baseline, position)])
    k = K_REF + 2 * level.std / s
    s_new = max(0.0, float(chain.s - z - k))
    trace = (chain.trace + (s_new,))[-TRACE_WINDOWS:]
    cusum_start = chain.run_start_s if chain.run_start_s is not None else result.start_s
    # the onset tests join the previous window's tails only where that window ends at this one
    adjacent = bool(chain.recent) and abs(chain.recent[-1][0] + WINDOW_S - result.start_s) < 1e-6
    raised = _scan_alarm(recent, chain.tails if adjacent else (), level, limits,
                         result.segments is None or result.segments >= ONE_WINDOW_MIN_SEGMENTS)
    if raised is not None:  # the size is the windows' that raised it; the evidence starts at
        # Page's change point (the CUSUM's run) if that is earlier: the window straddling an
        # onset holds part of the change, too little to be one of the L
        start = min(raised[0][0], cusum_start if s_new > 0.0 else np.inf)
        sums = (sum(r[1] for r in raised), sum(r[1] * r[2] for r in raised))
        run = Chain(s=s_new, run_start_s=start, run_sum_w=sums[0], run_sum_wx=sums[1],
                    run_windows=len(raised), trace=trace, recent=recent)
    elif s_new == 0.0:
        return Chain(recent=recent, tails=tails), None, None
    else:
        start = cusum_start
        run = dataclasses.replace(_with_window(chain, w, x), s=s_new, run_start_s=start,
                                  trace=trace, recent=recent, tails=tails)
        if s_new <= limits.cusum:
            return run, None, None
    mean, sum_w = _size(run)
    d_log, d_std = mean - level.log_ratio, float(np.hypot(1 / np.sqrt(sum_w), level.std))
    kind = BY_NAME[name].kind
    fault = Fault(key=f"{kind}:{position}:{start:.3f}", kind=kind,
                  position=position, status="open", evidence_from_s=start,
                  detected_at_s=result.end_s, resolved_at_s=None,
                  estimate=_estimate(name, d_log, d_std, params),
                  evidence=_evidence(name, baseline, position, result, d_log))
    return dataclasses.replace(run, fault=fault, recent=(), tails=()), fault, "opened"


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
