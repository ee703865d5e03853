"""The dashboard's table and the indexes that serve its queries (migration 0003 creates them).

``fault_actions`` records who acknowledged or resolved a fault and when (wall clock), one row per
action. The indexes, declared here on the analysis tables:

* ``faults (detected_at, fault_id)`` and ``faults (status, detected_at, fault_id)``: the fleet-wide
  fault list, newest first, with or without a status filter (keyset pagination on the pair);
* ``batches (vehicle_id, ended_at)``: a vehicle's last data time (``max(ended_at)`` is one index
  probe per vehicle).

A corner's trend is served by the windows' unique key (vehicle, position, started_at,
detector_version); coverage per day by ``batches (vehicle_id, started_at)``; open faults per
vehicle by ``faults (vehicle_id, status, detected_at)``.
"""

from __future__ import annotations

import datetime as dt
import uuid

from sqlalchemy import BigInteger, CheckConstraint, ForeignKey, Index, Integer, String, Text
from sqlalchemy.orm import Mapped, mapped_column

from app.models import Base, Batch, Fault, UTCDateTime, utcnow

FAULT_ACTIONS = ("acknowledge", "resolve")


class FaultAction(Base):
    """An operator's action on a fault: ``actor`` names the API key, ``at`` is wall-clock UTC."""

    __tablename__ = "fault_actions"
    __table_args__ = (
        CheckConstraint("action IN ('acknowledge', 'resolve')", name="action"),
    )

    id: Mapped[int] = mapped_column(BigInteger().with_variant(Integer, "sqlite"),
                                    primary_key=True, autoincrement=True)
    fault_id: Mapped[uuid.UUID] = mapped_column(
        ForeignKey("faults.fault_id", ondelete="CASCADE"), index=True)
    action: Mapped[str] = mapped_column(String(16))
    actor: Mapped[str] = mapped_column(String(200))
    note: Mapped[str | None] = mapped_column(Text)
    at: Mapped[dt.datetime] = mapped_column(UTCDateTime, default=utcnow)


FAULTS_BY_TIME = Index("ix_faults_detected_at_fault_id", Fault.detected_at, Fault.fault_id)
FAULTS_BY_STATUS_TIME = Index("ix_faults_status_detected_at_fault_id", Fault.status,
                              Fault.detected_at, Fault.fault_id)
BATCHES_BY_END = Index("ix_batches_vehicle_id_ended_at", Batch.vehicle_id, Batch.ended_at)
