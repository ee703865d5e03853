"""A vehicle's reference, and what follows when a change of its registration moves it.

Every analysis ratio is relative to the vehicle's parameters in force
(:func:`app.vehicles.service.vehicle_parameters`: profile, registered overrides, latest
calibration, a wheelbase learned), and so are the detector state's baseline levels, samples
and chains. A ``PATCH`` of the profile or the overrides that moves those parameters must move
the state with them, or every window after it would be compared with a baseline learned
against another model (an override of a tyre's stiffness 25 % up would read at once as that
tyre 20 % soft):

* **only what a window's fit scales by e^theta moves** (a corner's k_t, c or k, the sprung
  mass): the state is re-referenced by the shift between the two references
  (:func:`detectors.calibration.reference_shifts`, :func:`detectors.calibration.rereference`),
  which is exact for those, so every decision and open fault stays as it was;
* **anything else moves** (inertias, geometry, unsprung masses, tyre damping; a profile whose
  values differ there):
  no shift maps a fit against one model onto a fit against the other, so the baseline is
  learned again from the next 10 minutes of moving data
  (:func:`app.analysis.service.reset_baseline`; its open faults resolved as
  ``baseline_reset``).

A change that leaves the parameters in force as they were (an override of a parameter a
calibration in force fitted, a node's sensitivity) touches nothing, but for the state's
revision where it changes whether the vehicle learns its wheelbase (:mod:`detectors.wheelbase`:
``l1`` registered at the profile's value while none is learned), so that a worker step on the
old rule is redone (refused, 409, while a re-analysis of the vehicle is unfinished). One
that moves them records when (``vehicles.reference_changed_at`` and the data time reached,
``reference_applies_from``): a calibration then pools only windows analysed since, and the
prognosis trends only from there (:func:`app.vehicles.repository.reference_since`), and it
is refused (409) while a re-analysis of the vehicle is unfinished.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping

import numpy as np
from sqlalchemy.orm import Session

from app.analysis import repository as analysis
from app.analysis.service import reset_baseline
from app.core.errors import Conflict
from app.jobs import repository as jobs
from app.models import DetectorStateRecord, utcnow
from app.vehicles import repository, service
from app.vehicles.schemas import VehicleOut, VehicleUpdate
from detectors.calibration import reference_shifts, rereference
from detectors.decision import DetectorState
from detectors.vocabulary import FAULT_PARAMETERS
from model.parameters import VehicleParameters


def update(session: Session, vehicle_id: str, changes: VehicleUpdate) -> VehicleOut:
    """:func:`app.vehicles.service.update`, and the detector state moved onto the parameters
    in force after it (module docstring). 409 while a re-analysis of the vehicle is unfinished
    and the change moves them (its chunks would straddle two references)."""
    record = analysis.get_state(session, vehicle_id, lock=True)
    service.existing(session, vehicle_id)
    before, band_before = service.parameters_in_force(session, vehicle_id)
    out = service.update(session, vehicle_id, changes)
    after, band_after = service.parameters_in_force(session, vehicle_id)
    if after == before:
        if record is not None and band_after != band_before:
            # whether it learns its wheelbase: a step on the old rule is stale
            no_unfinished_job(session, vehicle_id, "change its parameters")
            move_state(session, vehicle_id, record, {}, "during the change")
        return out
    no_unfinished_job(session, vehicle_id, "change its parameters")
    repository.update_vehicle(
        session, vehicle_id, reference_changed_at=utcnow(),
        reference_applies_from=record.analyzed_through if record else None)
    if record is None:
        return service.describe(session, vehicle_id)
    if moves_only_what_the_fit_scales(before, after):
        move_state(session, vehicle_id, record, reference_shifts(before, after),
                   "during the change")
    else:
        reset_baseline(session, vehicle_id)
    return service.describe(session, vehicle_id)


#: What a window's fit scales by e^theta (the fault parameters' symbols and the sprung mass):
#: a change of these alone is re-referenced exactly (the sprung mass's shift moves nothing the
#: state keeps, as for a calibration).
SCALED = (*(p.symbol for p in FAULT_PARAMETERS), "m_s")


def moves_only_what_the_fit_scales(before: VehicleParameters, after: VehicleParameters
                                   ) -> bool:
    """Whether ``after`` differs from ``before`` only in what a window's fit scales
    (:data:`SCALED`), with every corner's value positive in both (a zero has no ratio)."""
    positive = all(min(np.atleast_1d(getattr(params, symbol))) > 0
                   for params in (before, after) for symbol in SCALED)
    return positive and dataclasses.replace(
        after, **{symbol: getattr(before, symbol) for symbol in SCALED}) == before


def move_state(session: Session, vehicle_id: str, record: DetectorStateRecord,
               shifts: Mapping[str, Mapping[str, float]], during: str) -> None:
    """Store the vehicle's detector state (``record``, its row locked) re-referenced by
    ``shifts`` (:func:`detectors.calibration.rereference`), its revision raised so that a worker
    step computed on the old reference is dropped and redone; 409 naming the vehicle where a
    step stored it first (``during``: what was under way)."""
    state = rereference(DetectorState.from_dict(record.state), shifts)
    if not analysis.save_state(session, vehicle_id, record.revision, {"state": state.to_dict()}):
        raise Conflict(f"the vehicle's analysis moved on {during}; try again",
                       field="vehicle_id")


def no_unfinished_job(session: Session, vehicle_id: str, action: str) -> None:
    """409 while a re-analysis job covering the vehicle is unfinished: its chunks would
    straddle two references. ``action``: what to do once it is done. Called after the state
    row's lock, which a job's creation takes too (app.jobs.service.create_job)."""
    for job in jobs.unfinished_jobs(session):
        if job.vehicles is None or vehicle_id in job.vehicles:
            raise Conflict(f"re-analysis job {job.job_id} of this vehicle is {job.status}; "
                           f"{action} once it is done", field="vehicle_id")
