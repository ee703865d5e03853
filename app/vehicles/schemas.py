"""Request and response models of the vehicle API."""

from __future__ import annotations

import datetime as dt
from typing import Annotated

from pydantic import BaseModel, Field

from app.schemas import Identifier, Position, Sensor, StrictModel, VehicleId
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
