"""A vehicle's reference, and what follows when a change of its registration moves it.

Every analysis ratio is relative to the vehicle's parameters in force
(:func:`app.vehicles.service.vehicle_parameters`: profile, registered overrides, latest
calibration), and so are the detector state's baseline levels, samples and chains. A ``PATCH``
of the profile or the overrides that moves those parameters must move the state with them, or
every window after it would be compared with a baseline learned against another model (an
override of a tyre's stiffness 25 % up would read at once as that tyre 20 % soft):

* **only the fault parameters move** (a corner's k_t, c or k, what a window's fit scales by
  e^theta): the state is re-referenced by the shift between the two references
  (:func:`detectors.calibration.reference_shifts`, :func:`detectors.calibration.rereference`),
  which is exact for those, so every decision and open fault stays as it was;
* **anything else moves** (the profile, masses, inertias, geometry, unsprung or tyre damping):
  no shift maps a fit against one model onto a fit against the other, so the baseline is
  learned again from the next 10 minutes of moving data
  (:func:`app.analysis.service.reset_baseline`; its open faults resolved as
  ``baseline_reset``).

A change that leaves the parameters in force as they were (an override of a parameter a
calibration in force fitted, a node's sensitivity) touches nothing.
"""

from __future__ import annotations

import dataclasses

from sqlalchemy.orm import Session

from app.analysis import repository as analysis
from app.analysis.service import reset_baseline
from app.core.errors import Conflict
from app.vehicles import service
from app.vehicles.schemas import VehicleOut, VehicleUpdate
from detectors.calibration import reference_shifts, rereference
from detectors.decision import DetectorState
from detectors.vocabulary import FAULT_PARAMETERS
from model.parameters import VehicleParameters


def update(session: Session, vehicle_id: str, changes: VehicleUpdate) -> VehicleOut:
    """:func:`app.vehicles.service.update`, and the detector state moved onto the parameters
    in force after it (module docstring)."""
    record = analysis.get_state(session, vehicle_id, lock=True)
    before = service.vehicle_parameters(session, vehicle_id) if record else None
    out = service.update(session, vehicle_id, changes)
    if record is None or before is None:
        return out
    after = service.vehicle_parameters(session, vehicle_id)
    if after == before:
        return out
    if scales_fault_parameters_only(before, after):
        state = rereference(DetectorState.from_dict(record.state),
                            reference_shifts(before, after))
        if not analysis.save_state(session, vehicle_id, record.revision,
                                   {"state": state.to_dict()}):
            raise Conflict("the vehicle's analysis moved on during the change; try again",
                           field="vehicle_id")
    else:
        reset_baseline(session, vehicle_id)
    return service.describe(session, vehicle_id)


def scales_fault_parameters_only(before: VehicleParameters, after: VehicleParameters) -> bool:
    """Whether ``after`` differs from ``before`` in the fault parameters' symbols (k_t, c, k at
    the corners) alone, which a re-reference maps exactly."""
    return dataclasses.replace(after, **{p.symbol: getattr(before, p.symbol)
                                         for p in FAULT_PARAMETERS}) == before
