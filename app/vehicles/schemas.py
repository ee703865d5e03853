"""Request and response models of the vehicle API."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Literal

from pydantic import BaseModel, Field, ValidationInfo, field_validator

from app.schemas import Identifier, Position, Sensor, StrictModel, UtcDatetime, VehicleId
from model.parameters import DEFAULT_PROFILE

#: A finite positive calibration constant.
Sensitivity = Annotated[float, Field(strict=True, gt=0, allow_inf_nan=False)]


class NodeIn(StrictModel):
    node_id: Identifier
    sensor: Sensor
    position: Position | None = Field(
        None, description="Corner of the node; required for accelerometer and tyre_pressure, "
                          "absent for speed.")
    sensitivity: Sensitivity | None = Field(
        None, description="pC/(m/s^2) for accelerometers, pC per 0.1 MPa for tyre-pressure "
                          "sensors; needed when the node sends samples in pC.")


class VehicleIn(StrictModel):
    vehicle_id: VehicleId
    profile: str = Field(DEFAULT_PROFILE, description="Built-in model parameter set.")
    parameters: dict[str, Annotated[float, Field(strict=True)]] = Field(
        default_factory=dict,
        description="Overrides of model parameters by the spec's names (SI units), "
                    "e.g. {\"k_f\": 36000, \"m_s\": 1350}.")
    nodes: list[NodeIn] = Field(min_length=1, max_length=16)


class NodeCalibration(StrictModel):
    node_id: Identifier
    sensitivity: Sensitivity = Field(
        description="The node's new calibration, in the unit of registration.")


class VehicleUpdate(StrictModel):
    """A change to a registered vehicle; absent fields are kept. Nodes cannot be added or
    removed (stored samples reference them), only recalibrated."""

    profile: str | None = Field(None, description="Built-in model parameter set.")
    parameters: dict[str, Annotated[float, Field(strict=True)]] | None = Field(
        None, description="All overrides (replacing the stored ones).")
    nodes: list[NodeCalibration] | None = Field(None, min_length=1, max_length=16)


class VehicleCreated(BaseModel):
    vehicle_id: str
    device_token: str = Field(description="The vehicle's upload token; shown only this once.")


class NodeOut(BaseModel):
    node_id: str
    sensor: Sensor
    position: Position | None
    sensitivity: float | None


class BatchStats(BaseModel):
    count: int
    samples: int
    data_from: dt.datetime | None = Field(description="Data time of the earliest stored sample.")
    data_until: dt.datetime | None = Field(description="Data time just after the latest one.")


class VehicleSummary(BaseModel):
    vehicle_id: str
    profile: str
    registered_at: dt.datetime
    decommissioned_at: dt.datetime | None = Field(
        description="When the vehicle went out of service (its uploads are refused since).")


class VehicleList(BaseModel):
    items: list[VehicleSummary]


class VehicleOut(VehicleSummary):
    parameters: dict[str, float]
    nodes: list[NodeOut]
    batches: BatchStats


class CalibrationIn(StrictModel):
    """The data span to calibrate from (data times, with a time zone); default all the windows
    analysed against the vehicle's current parameters."""

    since: UtcDatetime | None = Field(None, description="Windows starting at or after.")
    until: UtcDatetime | None = Field(None, description="Windows ending at or before.")

    @field_validator("until")
    @classmethod
    def _after_since(cls, until: dt.datetime | None, info: ValidationInfo) -> dt.datetime | None:
        since = info.data.get("since")
        if until is not None and since is not None and until <= since:
            raise ValueError("until must be after since")
        return until


class CalibratedParameterOut(BaseModel):
    """One model parameter in this calibration (SI units)."""

    source: Literal["fitted", "prior"] = Field(description=(
        "`fitted` from the windows, or `prior`: no node observes it, the reference's value."))
    value: float
    std: float | None = Field(description=(
        "Stated std: for a fitted value the pooled std and the allowance for what is held at "
        "the prior, in quadrature; for a prior the std of the class's plausible range (null: "
        "the profile states none)."))
    ci_low: float | None
    ci_high: float | None
    reference: float = Field(description="The value before this calibration.")
    prior_range: tuple[float, float] | None = Field(description="The class's plausible range.")
    statistical_std: float | None = Field(description="Pooled std of the log (fitted only).")
    held_allowance: float | None = Field(description=(
        "Std of the log the held parameters' ranges allow (fitted only)."))
    tau: float | None = Field(description="Between-window scatter of the log (fitted only).")
    windows: int


class WheelbaseOut(BaseModel):
    """The wheelbase l1 + l2 that the rear wheels' delay shows (detectors.wheelbase)."""

    value_m: float
    std_m: float = Field(description="Pooled std and the allowance for what the fit holds.")
    ci_low_m: float
    ci_high_m: float
    reference_m: float = Field(description="The parameters' in force.")
    windows: int = Field(description="Windows pooled (of those whose delay was fitted).")
    overrides: dict[str, float] = Field(description=(
        "l1 and l2 for this wheelbase, split as the reference splits its own: what to register "
        "(`PATCH /api/v1/vehicles/{id}`; a change of geometry learns the baseline again)."))


class CalibrationWarning(BaseModel):
    parameter: str
    message: str


class CalibrationOut(BaseModel):
    """A calibrated profile version: the vehicle's analysis uses the latest."""

    vehicle_id: str
    version: int
    created_at: dt.datetime
    created_by: str | None
    retires: int | None = Field(description=(
        "Set on a version that retires the version before it instead of fitting: its values "
        "are those in force before the retired version (null: a fit)."))
    data_from: dt.datetime | None = Field(description=(
        "Start of the earliest window pooled (null for a retirement)."))
    data_until: dt.datetime | None = Field(description=(
        "End of the latest window pooled (null for a retirement)."))
    windows: int = Field(description="Usable windows pooled, over the corners fitted.")
    positions: list[str] = Field(description=(
        "The corners whose parameters were fitted (a retirement: those of the retired "
        "version)."))
    applies_from: dt.datetime | None = Field(description=(
        "Data time the analysis had reached: its windows from there on are relative to this "
        "version."))
    parameters: dict[str, float] = Field(description=(
        "The calibrated values in force with this version (this one's and the earlier "
        "versions' still in force), as overrides by the spec's names; applied over the "
        "registered overrides."))
    stds: dict[str, float | None]
    result: dict[str, CalibratedParameterOut] = Field(description=(
        "This version's result for every parameter, fitted or prior."))
    wheelbase: WheelbaseOut | None = Field(None, description=(
        "The wheelbase the data show, reported and not applied (null: too few windows of "
        "corners with both nodes whose raw samples are still stored read a plausible delay)."))
    warnings: list[CalibrationWarning] = Field(description=(
        "Fitted values whose 95 % interval lies outside the profile class's plausible range: "
        "a car unlike its class, or a fault present during the span (it is calibrated in); "
        "and `wheelbase` where the parameters' lies outside the data's 95 % interval."))


class CalibrationList(BaseModel):
    items: list[CalibrationOut] = Field(description="Latest version first.")
