"""Request and response models of batch upload (gateway protocol v1).

The envelope is validated by pydantic. Sample arrays come as float64 numpy
arrays from the batch parser's fast path (:mod:`app.ingest.parsing`), or as
parsed JSON lists, which go to a float64 array by NumPy's C-level type
inference (no per-sample model or Python check); either way anything but
finite numbers is refused, naming the first bad index.
"""

from __future__ import annotations

import sys
import uuid
from typing import Annotated, Literal

import numpy as np
from pydantic import (
    AwareDatetime,
    BaseModel,
    BeforeValidator,
    Field,
    PlainValidator,
    WithJsonSchema,
)
from pydantic_core import PydanticCustomError

from app.ingest.units import ACCEPTED_UNITS
from app.schemas import Identifier, Position, Sensor, StrictModel

#: Contract limits (gateway protocol v1).
MAX_CHANNELS = 8
MAX_SAMPLES = 600_000
DURATION_RANGE_S = (0.5, 60.0)
#: Sample-rate ranges by sensor, Hz.
RATE_RANGE_HZ = {"accelerometer": (100.0, 10_000.0), "tyre_pressure": (100.0, 10_000.0),
                 "speed": (1.0, 100.0)}
#: Jitter of the gateways' clocks between consecutive batches, s: a batch may start this much
#: after the previous one's end (spliced back to back) or before it (not an overlap).
CLOCK_JITTER_S = 0.1
_NUMBER_TYPES = frozenset((float, int))
_FLOAT_MAX = sys.float_info.max


def _samples_array(value: object) -> np.ndarray:
    """A JSON array of finite numbers as float64; errors carry the index in ``ctx``."""
    if type(value) is np.ndarray:  # from app.ingest.parsing: float64, 1-D
        samples = value
    elif type(value) is not list:
        raise PydanticCustomError("samples_type", "must be an array of numbers")
    else:
        samples = _numbers(value)
    if samples is None:
        if not _NUMBER_TYPES.issuperset(map(type, value)):
            index = next(i for i, v in enumerate(value) if type(v) not in _NUMBER_TYPES)
            raise PydanticCustomError("sample_type", "must be a number, not {got}",
                                      {"index": index, "got": _json_type(value[index])})
        # integers beyond NumPy's: an int64 or float64 overflow
        samples = np.array([v if abs(v) <= _FLOAT_MAX else np.inf for v in value],
                           dtype=np.float64)
    finite = np.isfinite(samples)
    if not finite.all():
        index = int(np.argmin(finite))
        raise PydanticCustomError("sample_not_finite", "must be a finite number, not {got}",
                                  {"index": index, "got": repr(float(samples[index]))})
    return samples


def _numbers(value: list) -> np.ndarray | None:
    """The list as float64 if NumPy takes it for a 1-D array of numbers, else None.

    One C-level pass infers the array's type: strings, nulls, objects, nested
    arrays and huge integers give another type or shape. Booleans alone pass as
    0 and 1, so the few samples equal to 0 or 1 are looked at one by one.
    """
    try:
        samples = np.array(value)
    except (ValueError, OverflowError):
        return None
    if samples.ndim != 1 or samples.dtype.kind not in "iuf":
        return None
    if any(type(value[i]) is bool for i in np.flatnonzero((samples == 0) | (samples == 1))):
        return None
    return samples.astype(np.float64, copy=False)


def _json_type(value: object) -> str:
    return {bool: "a boolean", str: "a string", type(None): "null", dict: "an object",
            list: "an array"}.get(type(value), type(value).__name__)


def _rfc3339_string(value: object) -> object:
    if not isinstance(value, str):
        raise PydanticCustomError("datetime_type", "must be an RFC 3339 date-time string")
    return value


Samples = Annotated[
    np.ndarray, PlainValidator(_samples_array),
    WithJsonSchema({"type": "array", "items": {"type": "number"},
                    "description": "Samples in `unit`, finite numbers, at `sample_rate_hz` "
                                   "from the batch's `started_at`."}),
]
Rfc3339 = Annotated[AwareDatetime, BeforeValidator(_rfc3339_string)]
Unit = Literal[tuple(sorted({u for units in ACCEPTED_UNITS.values() for u in units}))]


class ChannelIn(StrictModel):
    node_id: Identifier
    sensor: Sensor
    position: Position | None = Field(None, description="Omitted for speed.")
    sample_rate_hz: Annotated[float, Field(strict=True, allow_inf_nan=False, gt=0)] = Field(
        description="100-10000 Hz for accelerometer and tyre_pressure, 1-100 Hz for speed.")
    unit: Unit = Field(description="accelerometer m/s2, g or pC; tyre_pressure kPa, bar or pC; "
                                   "speed km/h or m/s.")
    samples: Samples


class BatchIn(StrictModel):
    """One upload: 0.5-60 s of data, at most 8 channels and 600000 samples in all."""

    batch_id: uuid.UUID = Field(description="Chosen by the gateway; a retry reuses it.")
    vehicle_id: Identifier
    gateway_id: Identifier
    sequence: Annotated[int, Field(strict=True, ge=0, lt=2**63)] = Field(
        description="Per-gateway counter, +1 per batch.")
    started_at: Rfc3339 = Field(description="UTC time of the first sample of every channel.")
    channels: list[ChannelIn] = Field(min_length=1, max_length=MAX_CHANNELS)


class BatchStored(BaseModel):
    batch_id: uuid.UUID
    status: Literal["stored"] = "stored"
    samples: int = Field(description="Samples stored, all channels.")


class BatchDuplicate(BaseModel):
    batch_id: uuid.UUID
    status: Literal["duplicate"] = "duplicate"
