"""Response models of the dashboard queries (fleet, faults, fault detail, trends, coverage)."""

from __future__ import annotations

import datetime as dt
from typing import Literal

from pydantic import BaseModel, Field

from app.analysis.schemas import FaultKind, FaultOut, FaultParameterName
from app.schemas import Position
from detectors.vocabulary import PEAK_COLUMN_UNITS, RATIO_COLUMNS

VehicleStatus = Literal["ok", "fault", "learning", "no_recent_data"]
FleetSort = Literal["vehicle_id", "status", "open_faults", "last_data_at"]
#: Trend resolutions and their bucket lengths, s (weeks start on Monday 00:00 UTC).
RESOLUTIONS_S: dict[str, int] = {"1min": 60, "10min": 600, "hour": 3600, "day": 86400,
                                  "week": 604800}
Resolution = Literal["1min", "10min", "hour", "day", "week"]
#: Identified quantities a trend carries (columns of the windows table), with units.
TREND_QUANTITIES: dict[str, str] = {**PEAK_COLUMN_UNITS, **{c: "1" for c in RATIO_COLUMNS}}


class FleetVehicle(BaseModel):
    vehicle_id: str
    profile: str
    status: VehicleStatus = Field(description="`fault`: an open or acknowledged fault; "
                                              "`no_recent_data`: no data within `stale_after_h`; "
                                              "`learning`: baseline not ready; else `ok` "
                                              "(in that order of precedence).")
    open_faults: int = Field(description="Open and acknowledged faults.")
    open_faults_by_kind: dict[FaultKind, int]
    last_data_at: dt.datetime | None = Field(description="Data time of the end of the latest "
                                                         "stored batch.")
    last_received_at: dt.datetime | None = Field(None, description=(
        "Wall-clock time at which the batch holding the latest data arrived."))
    analyzed_through: dt.datetime | None
    baseline_status: Literal["learning", "ready"]


class FleetPage(BaseModel):
    items: list[FleetVehicle]
    counts: dict[VehicleStatus, int] = Field(description="Vehicles per status over the whole "
                                                         "fleet (before the status filter).")
    next_cursor: str | None = Field(description="Pass as `cursor` for the next page; null at "
                                                "the end.")


class FleetFault(FaultOut):
    vehicle_id: str


class FleetFaultPage(BaseModel):
    items: list[FleetFault] = Field(description="Newest first (by detected_at, then fault_id).")
    next_cursor: str | None


class FaultActionOut(BaseModel):
    action: Literal["acknowledge", "resolve"]
    actor: str = Field(description="The API key that acted (role, id and label).")
    at: dt.datetime = Field(description="Wall-clock UTC time of the action.")
    note: str | None


class EvidenceRow(BaseModel):
    """One quantity, healthy baseline against the fault's current level."""

    quantity: str
    unit: str
    baseline: float
    current: float
    change_pct: float


class TransferCurve(BaseModel):
    """|H| of one output per metre of road under the fault's wheel, baseline and current."""

    output: str
    unit: str
    baseline: list[float]
    current: list[float]


class TransferFunctions(BaseModel):
    f_hz: list[float]
    input: str = Field(description="Road displacement under the fault's wheel (z_r1..z_r4).")
    ratios_baseline: dict[str, float] = Field(
        description="Corner parameter ratios to nominal the baseline curves use "
                    "(tyre_stiffness, damper, spring).")
    ratios_current: dict[str, float]
    curves: list[TransferCurve]


class FaultDetail(FleetFault):
    parameter: FaultParameterName
    comparison: list[EvidenceRow] = Field(description="Baseline against current parameter ratio, "
                                                      "peak frequencies and damping ratios.")
    transfer_functions: TransferFunctions
    actions: list[FaultActionOut]


class FaultActionIn(BaseModel):
    note: str | None = Field(None, max_length=2000)


class TrendPoint(BaseModel):
    bucket_start: dt.datetime
    windows: int
    usable_windows: int
    mean: dict[str, float | None] = Field(description="Mean of each quantity over the bucket's "
                                                      "usable windows.")
    mean_std: dict[str, float | None] = Field(description="Mean of the windows' own standard "
                                                          "deviations (typical window "
                                                          "uncertainty).")


class Trend(BaseModel):
    vehicle_id: str
    position: Position
    resolution: Resolution
    detector_version: str
    units: dict[str, str]
    points: list[TrendPoint]


class CoverageDay(BaseModel):
    day: dt.date
    batches: int
    samples: int
    sequence_gaps: int = Field(description="Sequence numbers skipped before the day's batches "
                                           "(lost batches, as seen at arrival).")
    gap_events: int = Field(description="Batches that arrived after a gap.")
    late_batches: int = Field(description="Batches that arrived after a higher sequence number.")
    first_data_at: dt.datetime
    last_data_at: dt.datetime


class Coverage(BaseModel):
    vehicle_id: str
    days: list[CoverageDay]


class WindowSummary(BaseModel):
    """An analysis window at a corner: data times, usable or why not, the tyre ratio found."""

    started_at: dt.datetime
    ended_at: dt.datetime
    usable: bool
    reason: str
    mean_speed_kmh: float | None
    tyre_stiffness_ratio: float | None


class SpectrumChannel(BaseModel):
    """One channel's power spectral density over the fit's frequencies."""

    channel: Literal["acceleration", "pressure"]
    title: str
    unit: str
    measured: list[float] = Field(description="Welch's estimate over the window's segments.")
    fitted: list[float] = Field(description="The model's S(f; theta) at the window's fit.")
    baseline: list[float] | None = Field(description="S(f; theta) with the corner's tyre, "
                                                     "damper and spring at the baseline's "
                                                     "ratios and the window's road, payload "
                                                     "and sensors (null before a baseline).")


class WindowSpectrum(BaseModel):
    """One window's measured spectra against the identification's fitted model."""

    vehicle_id: str
    position: Position
    started_at: dt.datetime
    ended_at: dt.datetime
    detector_version: str
    segments: int = Field(description="8 s Welch segments the measured spectrum averages.")
    f_hz: list[float]
    channels: list[SpectrumChannel]
    ratios: dict[str, float] = Field(description="The window's fitted ratios to nominal.")
