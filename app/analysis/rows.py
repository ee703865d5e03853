"""The rows the analysis writes, typed: a window at a corner, and a fault.

A :class:`WindowRow` holds what the detectors said of a window (their whole
:class:`~detectors.identification.CornerIdentification`, or only why they did not look at it);
:meth:`WindowRow.values` spreads it over the ``analysis_windows`` columns, named by
:mod:`detectors.vocabulary`. A :class:`FaultRow` is one ``faults`` row.
"""

from __future__ import annotations

import dataclasses
import datetime as dt
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from app.analysis.assembly import from_data_s
from app.models import AnalysisWindow
from detectors.decision import Fault as DetectedFault
from detectors.identification import CornerIdentification
from detectors.version import DETECTOR_VERSION
from detectors.vocabulary import (
    FAULT_PARAMETERS,
    PEAK_QUANTITIES,
    PEAKS,
    SPRUNG_MASS_RATIO,
    peak_column,
)
from detectors.windows import UNJUDGED
from model.parameters import VehicleParameters

_FAULT_NAMESPACE = uuid.UUID("6f1d0c3e-6a43-4d5e-9a55-2c8f0e9b1d27")
#: Every column of ``analysis_windows`` a row fills (the id is the database's).
_WINDOW_COLUMNS = tuple(c.name for c in AnalysisWindow.__table__.columns if c.name != "id")


@dataclass(frozen=True)
class WindowRow:
    """One window at one corner, as the analysis judged it.

    ``identification``: the detectors' result (None for a window they did not see: data missing
    at its end, ``dropout``, or too little of it, ``too_short``); ``moving_s``: the window's
    moving time, s.
    """

    vehicle_id: str
    position: str
    started_at: dt.datetime
    ended_at: dt.datetime
    reason: str
    detector_version: str
    analysed_by: str
    analysed_at: dt.datetime
    identification: CornerIdentification | None = None
    moving_s: float | None = None

    @classmethod
    def of(cls, vehicle_id: str, r: CornerIdentification, moving_s: float, analysed_by: str,
           detector_version: str, analysed_at: dt.datetime) -> WindowRow:
        """The row of a window the detectors saw."""
        return cls(vehicle_id, r.position, from_data_s(r.start_s), from_data_s(r.end_s),
                   r.reason, detector_version, analysed_by, analysed_at, r, moving_s)

    @property
    def usable(self) -> bool:
        return self.identification is not None and self.identification.usable

    @property
    def judged(self) -> bool:
        """Whether the data judged the window (usable or not), rather than missing from it."""
        return self.reason not in UNJUDGED

    def covers(self, started_at: dt.datetime, ended_at: dt.datetime) -> bool:
        """Whether the window overlaps the data time [started_at, ended_at)."""
        return self.started_at < ended_at and self.ended_at > started_at

    def values(self) -> dict[str, Any]:
        """The ``analysis_windows`` columns: identified ratios and peaks (with stds) of a usable
        window, null otherwise."""
        out: dict[str, Any] = dict.fromkeys(_WINDOW_COLUMNS)
        out.update(vehicle_id=self.vehicle_id, position=self.position,
                   started_at=self.started_at, ended_at=self.ended_at,
                   detector_version=self.detector_version, usable=self.usable,
                   reason=self.reason, moving_s=self.moving_s, analysed_by=self.analysed_by,
                   analysed_at=self.analysed_at)
        r = self.identification
        if r is None:
            return out
        out.update(mean_speed_kmh=r.mean_speed_kmh, identification=r.to_dict())
        if not r.usable:
            return out
        for p in FAULT_PARAMETERS:
            estimate = getattr(r, p.ratio_column)
            out[p.ratio_column], out[p.ratio_std_column] = estimate.value, estimate.std
        for peak in PEAKS:
            for quantity in PEAK_QUANTITIES:
                estimate = getattr(getattr(r, peak), quantity)
                column = peak_column(peak, quantity)
                out[column], out[f"{column}_std"] = estimate.value, estimate.std
        out[SPRUNG_MASS_RATIO] = r.sprung_mass_ratio.value
        out["road_gd_n0_m3"] = r.road_gd_n0_m3.value
        return out


def unjudged_rows(vehicle_id: str, positions: list[str], started_at: dt.datetime,
                  ended_at: dt.datetime, reason: str, analysed_by: str, detector_version: str,
                  analysed_at: dt.datetime) -> list[WindowRow]:
    """A window the detectors did not see, at each of ``positions``."""
    return [WindowRow(vehicle_id, p, started_at, ended_at, reason, detector_version,
                      analysed_by, analysed_at) for p in positions]


def fault_id(vehicle_id: str, key: str, detector_version: str = DETECTOR_VERSION) -> uuid.UUID:
    """A fault's id, stable for (vehicle, detector key, version)."""
    return uuid.uuid5(_FAULT_NAMESPACE, f"{vehicle_id}/{detector_version}/{key}")


@dataclass(frozen=True)
class FaultRow:
    """One ``faults`` row: a fault as the detectors last saw it, under a detector version."""

    fault_id: uuid.UUID
    vehicle_id: str
    fault_key: str
    kind: str
    position: str
    status: str
    detected_at: dt.datetime
    evidence_from: dt.datetime
    resolved_at: dt.datetime | None
    resolution: str | None
    estimate: Mapping[str, float]
    evidence: Mapping[str, Any]
    detector_version: str
    updated_at: dt.datetime
    #: The parameters the evidence is relative to (models.Fault, :func:`reference_of`).
    reference: Mapping[str, Any] | None = None

    @classmethod
    def of(cls, vehicle_id: str, f: DetectedFault, detector_version: str,
           updated_at: dt.datetime, params: VehicleParameters) -> FaultRow:
        """The row of fault ``f`` found against the reference ``params``."""
        resolved = f.status == "resolved"
        return cls(fault_id(vehicle_id, f.key, detector_version), vehicle_id, f.key, f.kind,
                   f.position, f.status, from_data_s(f.detected_at_s),
                   from_data_s(f.evidence_from_s),
                   from_data_s(f.resolved_at_s) if f.resolved_at_s is not None else None,
                   "returned_to_baseline" if resolved else None, dict(f.estimate),
                   dict(f.evidence), detector_version, updated_at, reference_of(params))

    def values(self) -> dict[str, Any]:
        """The ``faults`` columns."""
        return {field.name: getattr(self, field.name) for field in dataclasses.fields(self)}


def reference_of(params: VehicleParameters) -> dict[str, Any]:
    """The parameters as ``faults.reference`` stores them (every field, JSON's types)."""
    return {name: list(v) if isinstance(v, tuple) else v
            for name, v in dataclasses.asdict(params).items()}


def parameters_of(reference: Mapping[str, Any]) -> VehicleParameters:
    """:func:`reference_of` read back."""
    return VehicleParameters(**{name: tuple(v) if isinstance(v, list) else v
                                for name, v in reference.items()})
