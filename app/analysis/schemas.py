"""Response models of the read-back API (health, faults, baseline reset)."""

from __future__ import annotations

import datetime as dt
from typing import Literal

from pydantic import BaseModel, Field

from app.analysis.severity import Severity
from app.schemas import Position
from detectors.vocabulary import FAULT_KIND_NAMES, PARAMETER_NAMES, QUANTITY_NAMES

#: The vocabulary's names as the API's enums (``Literal[a, b, c]`` from a tuple).
FaultKind = Literal[FAULT_KIND_NAMES]
FaultQuantity = Literal[QUANTITY_NAMES]
FaultParameterName = Literal[PARAMETER_NAMES]
FaultStatus = Literal["open", "acknowledged", "resolved"]


class EstimateOut(BaseModel):
    """A value with its standard deviation and 95 % confidence interval."""

    value: float
    std: float
    ci_low: float
    ci_high: float


class PeakOut(BaseModel):
    """A transfer-function peak of the corner: frequency (Hz), damping ratio, amplitude (m/m)."""

    frequency_hz: EstimateOut
    damping_ratio: EstimateOut
    amplitude: EstimateOut


class WindowOut(BaseModel):
    """An analysis window: data times, whether the data could tell, and why not."""

    started_at: dt.datetime
    ended_at: dt.datetime
    usable: bool
    reason: str = Field(description="`ok` or why the window is unusable (no_speed, standstill, "
                                    "too_slow, dropout, clipped, transient, too_short, ...).")
    mean_speed_kmh: float | None
    ride: dict[str, float] | None = Field(None, description=(
        "Ride metrics at the corner from the Kalman filter (detectors.ride): comfort_wk_rms_ms2 "
        "(ISO 2631-1), suspension_travel_peak_m, tyre_deflection_peak_m, near_lift_off_s, ..."))


class PrognosisOut(BaseModel):
    """A parameter's trend against the baseline and when it reaches the service's limit."""

    quantity: FaultQuantity
    status: Literal["reached", "trend", "no_trend", "too_short", "not_steady"] = Field(
        description="reached: past the limit; trend: a significant steady trend towards it "
                    "(days_to_limit given); no_trend; too_short: the windows span under a day; "
                    "not_steady: the change is not a straight line (a ramp that stopped).")
    now: float = Field(description="Its value now (% from baseline): on the line, or the last "
                                   "day's mean when not steady.")
    now_std: float
    rate_per_day: float = Field(description="The line's rate, % per day of data time.")
    rate_per_day_std: float
    leak_kpa_per_day: float | None = Field(None, description="Tyres: pressure lost per day, kPa.")
    leak_kpa_per_day_std: float | None = None
    limit: float = Field(description="The value the service calls a fault (UN R141's 20 % "
                                     "for tyres, -30 % damping, -25 % spring stiffness).")
    days_to_limit: float | None = Field(description="Days of data time until the limit at this "
                                                    "rate (status trend), 0 when reached, "
                                                    "else null.")
    days_to_limit_std: float | None
    days_to_limit_ci: tuple[float, float] | None = Field(description="95 % interval, days.")
    windows: int = Field(description="Usable windows the trend is fitted to.")
    span_days: float
    detectable_rate_per_day: float | None = Field(None, description=(
        "Without a prediction (no_trend, too_short, not_steady): the slowest steady change "
        "towards the limit, % per day, that these windows would show as a trend; a span of "
        "driving twice as long shows a change 2.8 times slower."))
    limit_beyond_days: float | None = Field(None, description=(
        "With detectable_rate_per_day: a steady change reaching the limit within this many "
        "days would have shown."))
    more_span_days: float | None = Field(None, description=(
        "too_short: how many more days of data time the windows must span for a rate."))


class CornerHealth(BaseModel):
    status: Literal["ok", "fault"]
    sensors: list[Literal["accelerometer", "tyre_pressure"]] = Field(
        description="The corner's nodes. Either alone still shows all three fault kinds, less "
                    "sharply (see reduced_sensitivity).")
    reduced_sensitivity: bool = Field(
        description="One node only: a window knows the tyre's stiffness several times less "
                    "sharply than from both (std 0.25-0.31 against 0.04 at 60 km/h on a class C "
                    "road), so faults need many more minutes of driving to stand out.")
    open_faults: list[FaultKind] = Field(description="Kinds of the corner's open faults.")
    latest_window: WindowOut | None = Field(description="The latest analysed window.")
    current_window: WindowOut | None = Field(description="The latest usable window, which "
                                                         "`current` and `peaks` come from.")
    current: dict[str, EstimateOut] | None = Field(
        description="Ratios to the profile's nominal values: tyre_stiffness_ratio, "
                    "damper_ratio, spring_ratio, sprung_mass_ratio (95 % CI).")
    peaks: dict[Literal["body", "wheel_hop"], PeakOut] | None = Field(
        description="Body (~1 Hz) and wheel-hop (~8-9 Hz) peaks of the latest usable window.")
    baseline: dict[str, float] | None = Field(
        description="The healthy baseline once ready: ratios to nominal and the peaks' "
                    "frequencies and damping ratios.")
    prognosis: dict[FaultKind, PrognosisOut] | None = Field(None, description=(
        "Once the baseline is ready and enough windows have followed: each fault kind's trend "
        "(detectors.prognosis) over the latest usable windows (at most 14 days, 2000 windows, "
        "since the kind's latest change: the baseline, an open fault's evidence_from, a "
        "fault's resolution)."))


class BaselineWarningOut(BaseModel):
    position: Position
    parameter: FaultParameterName
    reference: str = Field(description="`profile` (the registered profile or its calibration), "
                                       "or the other corner of the axle.")
    quantity: str = Field(description="pressure_drop_pct, damping_change_pct or "
                                      "stiffness_change_pct.")
    size: float
    ci_low: float
    ci_high: float


class WheelbaseLearningOut(BaseModel):
    """The wheelbase a car registered with a class profile learns before its baseline, from its
    rear wheels' delay (detectors.wheelbase)."""

    status: Literal["learning", "learned", "not_shown", "registered"] = Field(description=(
        "`learning`: windows being fitted with the speed free; `learned`: in force (the "
        "baseline learned against it); `not_shown`: too few windows showed it by the time the "
        "baseline was ready, the profile's stays; `registered`: the registration, a "
        "calibration or a profile without a plausible range gives it, nothing is learned."))
    value_m: float | None = Field(description="The wheelbase in force once learned, m.")
    ci_low_m: float | None
    ci_high_m: float | None
    profile_m: float | None = Field(description="The registration's wheelbase (l1 + l2), m.")
    learned_at: dt.datetime | None = Field(description=(
        "Data time from which the analysis used the learned wheelbase (the baseline learned "
        "then was learned from there on; a calibration pools windows from there)."))
    windows: int = Field(description="Windows whose delay fit showed a plausible wheelbase.")
    required_windows: int = Field(description=(
        "Windows (and as many fits kept after the trimming) the learning needs before it "
        "applies."))


class BaselineOut(BaseModel):
    status: Literal["learning", "ready"]
    progress_s: float = Field(description="Moving data (speed > 5 km/h) seen while learning, "
                                       "s, the windows refused included.")
    required_s: float = Field(description="Moving data a baseline needs, s (10 minutes).")
    windows: int = Field(description=(
        "Usable windows learned from (at the vehicle's corner with the most): a baseline whose "
        "progress_s has reached required_s learns on until it holds required_windows."))
    required_windows: int = Field(description="Fewest usable windows a baseline is made from.")
    started_at: dt.datetime | None = Field(description="Data time of the first window learned.")
    ready_at: dt.datetime | None = Field(description="Data time at which it became ready.")
    wheelbase: WheelbaseLearningOut
    warnings: list[BaselineWarningOut] = Field(default_factory=list, description=(
        "Once ready: corners whose learned healthy level is already past a fault's limit (a "
        "tyre 20 % low, a damper -30 %, a spring -25 %) with its whole 95 % interval, from the "
        "profile or from the other corner of the axle. Later windows are judged against the "
        "baseline, so such a fault would never be reported: check the car."))


class VehicleHealth(BaseModel):
    vehicle_id: str
    analyzed_through: dt.datetime | None = Field(
        description="Data time up to which every stored batch has been analysed "
                    "(null before any analysis).")
    detector_version: str
    baseline: BaselineOut
    corners: dict[Position, CornerHealth]
    open_faults: int
    late_batches: int = Field(description="Batches that arrived after their data time had been "
                                          "analysed; left for re-analysis.")


class FaultOut(BaseModel):
    fault_id: str
    kind: FaultKind
    position: Position
    status: FaultStatus
    detected_at: dt.datetime = Field(description="Data time: end of the window on which the "
                                                 "fault was first confirmed.")
    evidence_from: dt.datetime = Field(description="Data time: start of the first window of "
                                                   "the evidence.")
    resolved_at: dt.datetime | None = Field(description="Data time of the resolution.")
    resolution: Literal["returned_to_baseline", "baseline_reset", "operator",
                        "maintenance"] | None
    severity: Severity = Field(description=(
        "critical once the size reaches the kind's limit (a pressure drop of 20 % or more, UN "
        "R141's warning level; damping -30 %; spring stiffness -25 %), else warning."))
    estimate: dict[str, float] = Field(
        description="pressure_drop_pct (tyre), damping_change_pct (damper) or "
                    "stiffness_change_pct (spring), with _std, and the ratio to baseline with "
                    "its 95 % CI.")
    evidence: dict[str, float] = Field(
        description="Baseline against current parameter ratio and peaks.")
    detector_version: str
    acknowledged_by: str | None
    acknowledged_at: dt.datetime | None


class FaultPage(BaseModel):
    items: list[FaultOut] = Field(description="Newest first (by detected_at).")
    next_cursor: str | None = Field(description="Pass as `cursor` for the next page; null at "
                                                "the end.")
