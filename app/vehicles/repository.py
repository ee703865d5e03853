"""SQL of vehicles and nodes."""

from __future__ import annotations

import datetime as dt

from sqlalchemy import func, insert, select, update
from sqlalchemy.orm import Session

from app.core.db import dialect_insert
from app.models import AnalysisWindow, Batch, Node, Vehicle, VehicleCalibration


def insert_vehicle(session: Session, vehicle_id: str, profile: str, parameters: dict) -> bool:
    """Insert a vehicle unless the id exists (decided by the primary key); True if inserted."""
    stmt = (dialect_insert(session, Vehicle)
            .values(vehicle_id=vehicle_id, profile=profile, parameters=parameters)
            .on_conflict_do_nothing(index_elements=[Vehicle.__table__.c.vehicle_id])
            .returning(Vehicle.__table__.c.vehicle_id))
    return session.execute(stmt).first() is not None


def insert_nodes(session: Session, vehicle_id: str, nodes: list[dict]) -> None:
    session.execute(insert(Node), [{"vehicle_id": vehicle_id, **n} for n in nodes])


def get_vehicle(session: Session, vehicle_id: str) -> Vehicle | None:
    return session.get(Vehicle, vehicle_id)


def list_vehicles(session: Session) -> list[Vehicle]:
    return list(session.scalars(select(Vehicle).order_by(Vehicle.vehicle_id)))


def update_vehicle(session: Session, vehicle_id: str, **values) -> None:
    session.execute(update(Vehicle).where(Vehicle.vehicle_id == vehicle_id).values(**values))


def set_sensitivity(session: Session, vehicle_id: str, node_id: str,
                    sensitivity: float | None) -> None:
    session.execute(update(Node).where(Node.vehicle_id == vehicle_id, Node.node_id == node_id)
                    .values(sensitivity=sensitivity))


def decommission(session: Session, vehicle_id: str, at: dt.datetime) -> None:
    """Mark the vehicle out of service at ``at`` unless it already is (the first time stays)."""
    session.execute(update(Vehicle).where(Vehicle.vehicle_id == vehicle_id,
                                          Vehicle.decommissioned_at.is_(None))
                    .values(decommissioned_at=at))


def vehicle_exists(session: Session, vehicle_id: str) -> bool:
    return session.execute(select(Vehicle.vehicle_id)
                           .where(Vehicle.vehicle_id == vehicle_id)).first() is not None


def list_nodes(session: Session, vehicle_id: str) -> list[Node]:
    return list(session.scalars(select(Node).where(Node.vehicle_id == vehicle_id)
                                .order_by(Node.node_id)))


def batch_stats(session: Session, vehicle_id: str) -> tuple[int, int, object, object]:
    """(count, samples, first data time, last data end) of the vehicle's stored batches."""
    row = session.execute(
        select(func.count(), func.coalesce(func.sum(Batch.n_samples), 0),
               func.min(Batch.started_at), func.max(Batch.ended_at))
        .where(Batch.vehicle_id == vehicle_id)).one()
    return row[0], row[1], row[2], row[3]


def latest_calibration(session: Session, vehicle_id: str) -> VehicleCalibration | None:
    return session.scalars(select(VehicleCalibration)
                           .where(VehicleCalibration.vehicle_id == vehicle_id)
                           .order_by(VehicleCalibration.version.desc()).limit(1)).first()


def reference_since(session: Session, vehicle_id: str
                    ) -> tuple[dt.datetime | None, dt.datetime | None]:
    """(wall time, data time) from which the vehicle's windows are relative to its parameters
    in force: the later of its latest calibration's ``created_at``/``applies_from`` and its
    registration's last change of them (``reference_changed_at``/``reference_applies_from``);
    (None, None) when neither ever moved them."""
    vehicle = session.get(Vehicle, vehicle_id)
    calibration = latest_calibration(session, vehicle_id)
    marks = []
    if calibration is not None:
        marks.append((calibration.created_at, calibration.applies_from))
    if vehicle is not None and vehicle.reference_changed_at is not None:
        marks.append((vehicle.reference_changed_at, vehicle.reference_applies_from))
    return max(marks, key=lambda mark: mark[0]) if marks else (None, None)


def list_calibrations(session: Session, vehicle_id: str) -> list[VehicleCalibration]:
    """The vehicle's calibrations, latest first."""
    return list(session.scalars(select(VehicleCalibration)
                                .where(VehicleCalibration.vehicle_id == vehicle_id)
                                .order_by(VehicleCalibration.version.desc())))


def get_calibration(session: Session, vehicle_id: str, version: int) -> VehicleCalibration | None:
    return session.get(VehicleCalibration, (vehicle_id, version))


def insert_calibration(session: Session, values: dict) -> bool:
    """Insert a calibration unless its (vehicle, version) exists (a concurrent calibration took
    the number: the primary key decides); True if inserted."""
    table = VehicleCalibration.__table__
    stmt = (dialect_insert(session, VehicleCalibration).values(**values)
            .on_conflict_do_nothing(index_elements=[table.c.vehicle_id, table.c.version])
            .returning(table.c.vehicle_id))
    return session.execute(stmt).first() is not None


def calibration_windows(session: Session, vehicle_id: str, version: str,
                        since: dt.datetime | None, until: dt.datetime | None,
                        analysed_after: dt.datetime | None, limit: int) -> list[AnalysisWindow]:
    """The vehicle's latest ``limit`` usable windows of ``version`` within [since, until],
    analysed after ``analysed_after`` (None: any), by start."""
    w = AnalysisWindow
    stmt = select(w).where(w.vehicle_id == vehicle_id, w.detector_version == version, w.usable)
    if since is not None:
        stmt = stmt.where(w.started_at >= since)
    if until is not None:
        stmt = stmt.where(w.ended_at <= until)
    if analysed_after is not None:
        stmt = stmt.where(w.analysed_at > analysed_after)
    latest = session.scalars(stmt.order_by(w.started_at.desc(), w.position).limit(limit))
    return list(reversed(list(latest)))
