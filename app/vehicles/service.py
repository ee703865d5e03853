"""Rules of vehicle registration.

The profile and overrides are validated by the physics package
(:func:`model.parameters.load_profile`); errors name ``profile`` or
``parameters.<name>``. Nodes: ids unique within the vehicle, one node per
sensor and corner, a corner for accelerometer and tyre-pressure nodes and
none for the speed node.
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.auth import service as auth
from app.core.errors import Conflict, InvalidInput, NotFound
from app.vehicles import repository
from app.vehicles.schemas import BatchStats, NodeOut, VehicleCreated, VehicleIn, VehicleOut
from model.parameters import ParameterError, load_profile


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
                             label=f"device token of {vehicle.vehicle_id}")
    return VehicleCreated(vehicle_id=vehicle.vehicle_id, device_token=token)


def describe(session: Session, vehicle_id: str) -> VehicleOut:
    """A vehicle's registration and a summary of its stored batches."""
    found = repository.get_vehicle(session, vehicle_id)
    if found is None:
        raise NotFound(f"no vehicle {vehicle_id!r}", field="vehicle_id")
    count, samples, data_from, data_until = repository.batch_stats(session, vehicle_id)
    return VehicleOut(
        vehicle_id=found.vehicle_id, profile=found.profile, parameters=found.parameters,
        registered_at=found.registered_at,
        nodes=[NodeOut(node_id=n.node_id, sensor=n.sensor, position=n.position,
                       sensitivity=n.sensitivity)
               for n in repository.list_nodes(session, vehicle_id)],
        batches=BatchStats(count=count, samples=samples, data_from=data_from,
                           data_until=data_until))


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
