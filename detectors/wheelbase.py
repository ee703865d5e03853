"""A car's wheelbase from its rear wheels' delay, and a class-profile car learning its own.

**What the data show.** A corner with both nodes sees the rear wheels meet the front wheel's
road ``L / v`` later (the cross-spectrum's phase ``e^{-j 2 pi f L / v}``, which tells a car
without a speed channel its speed). A window fitted again with the speed free, started at the
measured speed v so that it stays in the delay's basin nearest it
(:func:`detectors.identification.delay_speed`), reads the speed ``v_delay`` that the delay
implies against the reference's wheelbase ``L_ref``; the delay is the car's, ``L / v``, so

    log(L / L_ref) = log(v / v_delay)

with the delay speed's std. Windows whose fit took another of the delay's phase wraps (a
speed that a wheelbase outside the plausible range would need: ``l1`` + ``l2`` of the profile
class's range, else :data:`WHEELBASE_DEFAULT_BAND`) are set aside; the rest are pooled as the
baseline pools its levels (:func:`detectors.baseline.robust_level`), and the pooled std is
widened by :data:`WHEELBASE_HELD_STD` for what the fit holds at the reference and
:data:`WHEELBASE_SPEED_STD` for the speed channel's error. The split ``l1 : l2`` (the CG's place
along the wheelbase) is not observed: an estimate keeps the reference's.

**Why a car learns it before its baseline.** A car registered with a class profile
(``generic-compact-mpv`` and the like) holds its wheelbase at the class's nominal value, and
that is most of what such a car misses (``ridewatch bench calibration``, seeds 0-11: the
class's nominal car with the wheelbase its drive shows registered found a 20 % under-inflation
within 3 minutes 12 times of 12, with the class's held 5 of 12). A change of geometry is no
scaling of what a window's fit scales, so a baseline learned against one wheelbase cannot be
moved onto another (:func:`detectors.calibration.rereference`); it must be learned again. So
the wheelbase is learned first (:class:`WheelbaseLearning`): while the baseline learns, each
usable window is also fitted with its speed free, and once :data:`LEARN_WINDOWS` windows have
shown it (a fit within the plausible range each, as many pooled after the trimming) the car's
wheelbase is in force and the baseline drops the samples it learned against the registered one.
Their moving time stays counted: the baseline is still the first 10 minutes', holding at least
``BASELINE_MIN_WINDOWS`` windows against the car's own wheelbase. Three windows (a minute and a
half of usable driving) are enough, and fewer spent on it leave more for the baseline: one
window's estimate scatters by 0.04-1.6 % between windows of a drive, so three pool within 1 %,
inside the 1.5 % allowance for the bias of what the fit holds (2.1 % with the speed channel's),
which more windows do not reduce (three windows read the bench's 12 tyre drives' wheelbases
within -1.9 to +3.0 %, six within -1.9 to +2.2 %, all 13-21 windows before the onset within
-1.6 to +3.1 %); on those drives (``ridewatch bench calibration``, seeds 0-11) the 20 %
under-inflation was found within 3 minutes 11 times with three, 9 with six (the baselines then
held 15-18 windows and 13-15). Where the data have not shown it by the time the baseline is
ready, the registered one stays (``not_shown``) and the baseline is ready as it would be (a
ready baseline is never dropped). A late batch (behind the analysis' cursor) teaches no
wheelbase: the windows after it were analysed already. A car whose wheelbase is registered
(``l1`` or ``l2`` among its overrides) or whose profile states it (the study's table, a data
sheet's car) learns nothing (:func:`learning_band_m`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from model.parameters import VehicleParameters
from model.profiles import DESIGNED_PROFILES, parameter_ranges
from model.sensors import SensorNoise

from .baseline import robust_level
from .identification import Z95, Estimate, delay_speed

#: Windows a wheelbase estimate fits again with the speed free (the latest usable ones).
WHEELBASE_WINDOWS = 40
#: Fewest of them whose fitted speed a wheelbase within the plausible range explains.
WHEELBASE_MIN_WINDOWS = 10
#: Windows a car learning its wheelbase before its baseline pools (module docstring).
LEARN_WINDOWS = 3
#: The plausible wheelbase where the profile states no range: the reference's, +-25 %.
WHEELBASE_DEFAULT_BAND = (0.75, 1.25)
#: Relative std allowed for what the delay fit's other held parameters bias: the pooled std of
#: 15-25 windows is 0.1-0.3 %, but on six cars anywhere within the compact-MPV class, read
#: against its nominal car, the estimates were off by -2.1 to +1.1 % (tests/detectors/
#: test_calibration, tests/app/test_calibrations); iterating on the estimate leaves it so (the
#: bias is the inertias' and masses', not the wheelbase's own).
WHEELBASE_HELD_STD = 0.015
#: Relative std allowed for the speed channel's own error, which enters L one for one (a wheel
#: speed is as true as the rolling radius it assumes: tyre wear alone moves that 2-3 %; the
#: simulators' speeds are exact).
WHEELBASE_SPEED_STD = 0.015
#: The names a registration or calibration gives the wheelbase by.
WHEELBASE_NAMES = ("l1", "l2")


def wheelbase_m(params: VehicleParameters) -> float:
    """L = l1 + l2, m."""
    return params.l1 + params.l2


def with_wheelbase(params: VehicleParameters, value_m: float) -> VehicleParameters:
    """``params`` with wheelbase ``value_m``, split as they split their own (the CG's place
    along it is not observed). Applied once, to the registered parameters: applied again, the
    split may differ in the last bit."""
    scale = value_m / wheelbase_m(params)
    return dataclasses.replace(params, l1=params.l1 * scale, l2=params.l2 * scale)


@dataclass(frozen=True)
class WheelbaseEstimate:
    """The wheelbase L = l1 + l2 (m) the data show (:func:`pooled_wheelbase`): its value and std,
    the reference's, and the windows pooled of those fitted again."""

    value_m: float
    std_m: float
    reference_m: float
    windows: int
    refitted: int

    @property
    def interval_m(self) -> tuple[float, float]:
        """The 95 % interval (log-normal, as pooled)."""
        spread = math.exp(Z95 * self.std_m / self.value_m)
        return self.value_m / spread, self.value_m * spread

    @property
    def reference_outside(self) -> bool:
        """Whether the reference's wheelbase lies outside the 95 % interval."""
        low, high = self.interval_m
        return not low <= self.reference_m <= high

    def overrides(self, reference: VehicleParameters) -> dict[str, float]:
        """``l1`` and ``l2`` for this wheelbase, split as the reference splits its own."""
        found = with_wheelbase(reference, self.value_m)
        return {"l1": found.l1, "l2": found.l2}


def plausible_band_m(reference: VehicleParameters,
                     ranges: Mapping[str, tuple[float, float]] | None = None
                     ) -> tuple[float, float]:
    """The plausible wheelbase (min, max), m: ``l1`` + ``l2`` of the profile class's ``ranges``,
    else the reference's scaled by :data:`WHEELBASE_DEFAULT_BAND`."""
    ranges = ranges or {}
    if all(name in ranges for name in WHEELBASE_NAMES):
        low, high = zip(*(ranges[name] for name in WHEELBASE_NAMES), strict=True)
        return sum(low), sum(high)
    low_f, high_f = WHEELBASE_DEFAULT_BAND
    return wheelbase_m(reference) * low_f, wheelbase_m(reference) * high_f


def learning_band_m(profile: str, reference: VehicleParameters, registered: Collection[str]
                    ) -> tuple[float, float] | None:
    """The plausible wheelbase of a car that learns its own before its baseline (module
    docstring): that of ``profile``'s class (:func:`plausible_band_m` over its l1, l2 ranges),
    where the profile is a class whose wheelbase is a range (not a data sheet's value, as the
    Opel's, nor the study's table) and neither ``l1`` nor ``l2`` is among the ``registered``
    names (overrides, calibrated values); else None."""
    spec = next((s for s in DESIGNED_PROFILES if s.name == profile), None)
    if spec is None or "wheelbase_m" not in spec.ranges:
        return None
    if any(name in registered for name in WHEELBASE_NAMES):
        return None
    return plausible_band_m(reference, parameter_ranges(spec))


def delay_log_ratio(measured_kmh: float, delay: Estimate, reference_m: float,
                    band_m: tuple[float, float]) -> tuple[float, float] | None:
    """One window's ``log(L / L_ref)`` and its std (module docstring), or None where the
    wheelbase it reads lies outside ``band_m`` (another of the delay's phase wraps)."""
    log_ratio = math.log(measured_kmh / delay.value)
    if not band_m[0] <= reference_m * math.exp(log_ratio) <= band_m[1]:
        return None
    return log_ratio, delay.std / delay.value


def pooled_wheelbase(log_ratios: Sequence[float], log_stds: Sequence[float], reference_m: float,
                     refitted: int, min_windows: int = WHEELBASE_MIN_WINDOWS
                     ) -> WheelbaseEstimate | None:
    """The windows' ``log(L / L_ref)`` pooled (module docstring); None with fewer than
    ``min_windows`` kept after the trimming."""
    if not log_ratios:
        return None
    level = robust_level(np.array(log_ratios), np.array(log_stds))
    if level.n_windows < min_windows:
        return None
    value = reference_m * math.exp(level.log_ratio)
    allowance = math.hypot(WHEELBASE_HELD_STD, WHEELBASE_SPEED_STD)
    return WheelbaseEstimate(value_m=value, std_m=value * math.hypot(level.std, allowance),
                             reference_m=reference_m, windows=level.n_windows, refitted=refitted)


def delay_speeds(stream, reference: VehicleParameters, noise: SensorNoise = SensorNoise(),
                 limit: int = WHEELBASE_WINDOWS) -> list[tuple[float, Estimate]]:
    """(measured mean speed km/h, the speed its rear-wheel delay reads,
    :func:`detectors.identification.delay_speed`) of the last ``limit`` usable windows of
    ``stream`` at each corner with both nodes."""
    from .windows import analysis_windows
    out: list[tuple[float, Estimate]] = []
    for window in reversed(analysis_windows(stream, noise=noise)):
        for position in window.positions if window.usable else ():
            if len(out) == limit:  # each fit costs two: none past the limit
                return out[::-1]
            found = delay_speed(window, reference, position, noise)
            if found is not None:
                out.append(found)
    return out[::-1]


def wheelbase_from_speeds(speeds: Sequence[tuple[float, Estimate]],
                          reference: VehicleParameters,
                          ranges: Mapping[str, tuple[float, float]] | None = None,
                          min_windows: int = WHEELBASE_MIN_WINDOWS) -> WheelbaseEstimate | None:
    """The car's wheelbase from its windows' measured speeds and the speeds their rear-wheel
    delay reads (:func:`delay_speeds`), pooled over those within the plausible range
    (:func:`plausible_band_m`; module docstring). None with fewer than ``min_windows``."""
    reference_m, band_m = wheelbase_m(reference), plausible_band_m(reference, ranges)
    kept = [found for measured_kmh, delay in speeds
            if (found := delay_log_ratio(measured_kmh, delay, reference_m, band_m)) is not None]
    return pooled_wheelbase([x for x, _ in kept], [s for _, s in kept], reference_m,
                            len(speeds), min_windows)


#: A :class:`WheelbaseLearning`'s status: fitting windows, learned, or not shown in time.
LEARNING, LEARNED, NOT_SHOWN = "learning", "learned", "not_shown"


@dataclass(frozen=True)
class WheelbaseLearning:
    """A car learning its wheelbase before its baseline (module docstring): the fits'
    ``log(L / L_ref)`` and stds kept so far against the registered wheelbase, the fits made,
    the windows with a fit kept, and once ``learned`` the ``estimate`` in force and the data
    time from which the windows were analysed against it (``learned_s``: the end of the window
    that completed it)."""

    status: str = LEARNING
    log_ratios: tuple[float, ...] = ()
    log_stds: tuple[float, ...] = ()
    refitted: int = 0
    windows: int = 0
    estimate: WheelbaseEstimate | None = None
    learned_s: float | None = None

    @property
    def learned(self) -> bool:
        return self.status == LEARNED

    def apply(self, params: VehicleParameters) -> VehicleParameters:
        """``params`` (the registered ones) with the learned wheelbase, or as they are."""
        if not self.learned or self.estimate is None:
            return params
        return with_wheelbase(params, self.estimate.value_m)

    def kept(self, band_m: tuple[float, float] | None) -> WheelbaseLearning:
        """What a baseline learned afresh (a reset, a re-analysis) keeps of this: a learned
        wheelbase, the car's own, while it lies within the plausible ``band_m`` (or the car
        learns none: the registration's applies, and this again once that is dropped); else
        a learning from the start."""
        if self.learned and self.estimate is not None and (
                band_m is None or band_m[0] <= self.estimate.value_m <= band_m[1]):
            return self
        return WheelbaseLearning()

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> WheelbaseLearning:
        estimate = d["estimate"]
        return cls(**dict(d, log_ratios=tuple(d["log_ratios"]), log_stds=tuple(d["log_stds"]),
                          estimate=WheelbaseEstimate(**estimate) if estimate else None))


def in_force(params: VehicleParameters, learning: WheelbaseLearning,
             band_m: tuple[float, float] | None) -> VehicleParameters:
    """The parameters a car is analysed against: its registered ``params`` with its learned
    wheelbase where it learns its own (``band_m``: :func:`learning_band_m`), else as they are
    (a wheelbase registered since it was learned is the registration's)."""
    return learning.apply(params) if band_m is not None else params


def learn_wheelbase(learning: WheelbaseLearning, window, params: VehicleParameters,
                    band_m: tuple[float, float], noise: SensorNoise = SensorNoise()
                    ) -> WheelbaseLearning:
    """One usable window's delay fits at each corner with both nodes added (against ``params``'
    wheelbase, the registered one while learning), and the wheelbase ``learned`` once
    :data:`LEARN_WINDOWS` windows have a fit kept and as many fits are pooled (module
    docstring)."""
    reference_m = wheelbase_m(params)
    x, s, refitted = list(learning.log_ratios), list(learning.log_stds), learning.refitted
    for position in window.positions if window.usable else ():
        found = delay_speed(window, params, position, noise)
        if found is None:
            continue
        refitted += 1
        kept = delay_log_ratio(*found, reference_m, band_m)
        if kept is not None:
            x.append(kept[0])
            s.append(kept[1])
    windows = learning.windows + (len(x) > len(learning.log_ratios))
    now = dataclasses.replace(learning, log_ratios=tuple(x), log_stds=tuple(s), refitted=refitted,
                              windows=windows)
    estimate = pooled_wheelbase(x, s, reference_m, refitted, LEARN_WINDOWS)
    if estimate is None or windows < LEARN_WINDOWS:
        return now
    return dataclasses.replace(now, status=LEARNED, estimate=estimate, learned_s=window.end_s)
