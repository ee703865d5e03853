"""Rules of vehicle registration.

The profile and overrides are validated by the physics package
(:func:`model.parameters.load_profile`); errors name ``profile`` or
``parameters.<name>``. Nodes: ids unique within the vehicle, one node per
sensor and corner, a corner for accelerometer and tyre-pressure nodes and
none for the speed node.

A vehicle is never deleted through the service: :func:`decommission` marks it out
of service, after which its device tokens are refused with 403 (see
:mod:`app.auth.service`) and its data stays readable. Changes that alter what a
device may upload (decommissioning, recalibrated nodes) raise the auth generation
in their transaction, so every worker's cache of device tokens drops them within
``RIDEWATCH_CREDENTIAL_CHECK_INTERVAL_S``.
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.analysis import repository as analysis
from app.auth import service as auth
from app.auth.schemas import CredentialIssued
from app.core.errors import Conflict, InvalidInput, NotFound
from app.models import Vehicle, utcnow
from app.vehicles import repository
from app.vehicles.schemas import (
    BatchStats,
    NodeOut,
    VehicleCreated,
    VehicleIn,
    VehicleList,
    VehicleOut,
    VehicleSummary,
    VehicleUpdate,
)
from detectors.decision import DetectorState
from detectors.wheelbase import WheelbaseLearning, in_force, learning_band_m
from model.parameters import ParameterError, VehicleParameters, load_profile

#: The label of a vehicle's device tokens.
_DEVICE_LABEL = "device token of {}"


def register(session: Session, vehicle: VehicleIn) -> VehicleCreated:
    """Store a vehicle with its nodes and issue its device token; 409 if the id exists."""
    _check_parameters(vehicle.profile, vehicle.parameters)
    _check_nodes(vehicle)
    if not repository.insert_vehicle(session, vehicle.vehicle_id, vehicle.profile,
                                     vehicle.parameters):
        raise Conflict(f"vehicle {vehicle.vehicle_id!r} is already registered",
                       field="vehicle_id")
    repository.insert_nodes(session, vehicle.vehicle_id,
                            [n.model_dump() for n in vehicle.nodes])
    token = auth.issue_token(session, "device", vehicle_id=vehicle.vehicle_id,
                             label=_DEVICE_LABEL.format(vehicle.vehicle_id))
    return VehicleCreated(vehicle_id=vehicle.vehicle_id, device_token=token)


def vehicle_parameters(session: Session, vehicle_id: str) -> VehicleParameters:
    """The vehicle's model parameters: its :func:`registered_parameters` with the wheelbase it
    learned where it learns its own (:mod:`detectors.wheelbase`); the reference every analysis
    ratio of the vehicle is relative to."""
    return parameters_in_force(session, vehicle_id)[0]


def parameters_in_force(session: Session, vehicle_id: str
                        ) -> tuple[VehicleParameters, tuple[float, float] | None]:
    """:func:`vehicle_parameters` and the band of the wheelbase the vehicle learns
    (:func:`registered_parameters`), read once."""
    registered, band_m = registered_parameters(session, vehicle_id)
    record = analysis.get_state(session, vehicle_id)
    learning = DetectorState.wheelbase_of(record.state) if record else WheelbaseLearning()
    return in_force(registered, learning, band_m), band_m


def registered_parameters(session: Session, vehicle_id: str
                          ) -> tuple[VehicleParameters, tuple[float, float] | None]:
    """The vehicle's profile with its registered overrides and, over them, its latest
    calibration's values (:mod:`app.vehicles.calibrations`), and the plausible band (m) of the
    wheelbase it learns before its baseline, None for one that does not
    (:func:`detectors.wheelbase.learning_band_m`). What an analysis with the vehicle's detector
    state in hand starts from (:func:`detectors.wheelbase.in_force` applies that state's)."""
    vehicle = repository.get_vehicle(session, vehicle_id)
    calibration = repository.latest_calibration(session, vehicle_id)
    names = {**vehicle.parameters, **(calibration.parameters if calibration else {})}
    registered = load_profile(vehicle.profile, names)
    return registered, learning_band_m(vehicle.profile, registered, names)


def describe(session: Session, vehicle_id: str) -> VehicleOut:
    """A vehicle's registration and a summary of its stored batches."""
    found = existing(session, vehicle_id)
    count, samples, data_from, data_until = repository.batch_stats(session, vehicle_id)
    return VehicleOut(
        **_summary(found).model_dump(), parameters=found.parameters,
        nodes=[NodeOut(node_id=n.node_id, sensor=n.sensor, position=n.position,
                       sensitivity=n.sensitivity)
               for n in repository.list_nodes(session, vehicle_id)],
        batches=BatchStats(count=count, samples=samples, data_from=data_from,
                           data_until=data_until))


def list_vehicles(session: Session) -> VehicleList:
    """Every registered vehicle, decommissioned ones included, by id."""
    return VehicleList(items=[_summary(v) for v in repository.list_vehicles(session)])


def update(session: Session, vehicle_id: str, changes: VehicleUpdate) -> VehicleOut:
    """Change the profile, the overrides (all of them) or nodes' calibration; checked as at
    registration. 409 for a decommissioned vehicle (it no longer changes)."""
    found = in_service(session, vehicle_id)
    profile = found.profile if changes.profile is None else changes.profile
    parameters = found.parameters if changes.parameters is None else changes.parameters
    _check_parameters(profile, parameters)
    nodes = {n.node_id: n for n in repository.list_nodes(session, vehicle_id)}
    for i, node in enumerate(changes.nodes or ()):
        where = f"nodes[{i}]"
        if node.node_id not in nodes:
            raise InvalidInput(f"vehicle {vehicle_id!r} has no node {node.node_id!r} (nodes are "
                               "not added after registration)", field=f"{where}.node_id")
        if nodes[node.node_id].sensor == "speed":
            raise InvalidInput("speed nodes have no sensitivity", field=f"{where}.sensitivity")
    repository.update_vehicle(session, vehicle_id, profile=profile, parameters=parameters)
    for node in changes.nodes or ():
        repository.set_sensitivity(session, vehicle_id, node.node_id, node.sensitivity)
    auth.withdraw_cached_rights(session)
    session.expire_all()
    return describe(session, vehicle_id)


def decommission(session: Session, vehicle_id: str) -> VehicleOut:
    """Take a vehicle out of service: its uploads are refused (403), its data kept. Idempotent:
    a second call keeps the first time."""
    existing(session, vehicle_id)
    repository.decommission(session, vehicle_id, utcnow())
    auth.withdraw_cached_rights(session)
    session.expire_all()
    return describe(session, vehicle_id)


def issue_device_token(session: Session, vehicle_id: str) -> CredentialIssued:
    """A further device token for an in-service vehicle (its other tokens keep working)."""
    in_service(session, vehicle_id)
    return auth.issue(session, "device", vehicle_id=vehicle_id,
                      label=_DEVICE_LABEL.format(vehicle_id))


def existing(session: Session, vehicle_id: str) -> Vehicle:
    found = repository.get_vehicle(session, vehicle_id)
    if found is None:
        raise NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")
    return found


def in_service(session: Session, vehicle_id: str) -> Vehicle:
    found = existing(session, vehicle_id)
    if found.decommissioned_at is not None:
        raise Conflict(f"vehicle {vehicle_id!r} was decommissioned at "
                       f"{found.decommissioned_at.isoformat()}", field="vehicle_id")
    return found


def _summary(vehicle: Vehicle) -> VehicleSummary:
    return VehicleSummary(vehicle_id=vehicle.vehicle_id, profile=vehicle.profile,
                          registered_at=vehicle.registered_at,
                          decommissioned_at=vehicle.decommissioned_at)


def _check_parameters(profile: str, overrides: dict[str, float]) -> None:
    """Each override alone first (to name it), then all together."""
    try:
        load_profile(profile)
    except ParameterError as exc:
        raise InvalidInput(str(exc), field="profile") from exc
    for name, value in overrides.items():
        try:
            load_profile(profile, {name: value})
        except ParameterError as exc:
            raise InvalidInput(str(exc), field=f"parameters.{name}") from exc
    try:
        load_profile(profile, overrides)
    except ParameterError as exc:
        raise InvalidInput(f"the overrides together are invalid: {exc}",
                           field="parameters") from exc


def _check_nodes(vehicle: VehicleIn) -> None:
    seen_ids: set[str] = set()
    seen_places: set[tuple[str, str | None]] = set()
    for i, node in enumerate(vehicle.nodes):
        where = f"nodes[{i}]"
        if node.node_id in seen_ids:
            raise InvalidInput(f"node_id {node.node_id!r} appears twice",
                               field=f"{where}.node_id")
        if (node.sensor == "speed") != (node.position is None):
            raise InvalidInput("speed nodes have no position; accelerometer and tyre_pressure "
                               "nodes need one", field=f"{where}.position")
        if node.sensor == "speed" and node.sensitivity is not None:
            raise InvalidInput("speed nodes have no sensitivity", field=f"{where}.sensitivity")
        if (node.sensor, node.position) in seen_places:
            raise InvalidInput(f"a second {node.sensor} node at {node.position or 'the vehicle'}",
                               field=f"{where}.position" if node.position else f"{where}.sensor")
        seen_ids.add(node.node_id)
        seen_places.add((node.sensor, node.position))
