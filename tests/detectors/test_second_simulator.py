"""The detectors on drives of the second simulator (tests/support/second_sim.py: its own
equations of motion, RK4 at 2 kHz, roads on a distance grid), which the detectors' model does
not share: left/right tracks of another coherence law, a Hann envelopment kernel, potholes and
joints, a DTPS gain 20 % off, 150 kg of payload behind the CG, mixed speeds with stops. Rates
over many such drives are ``ridewatch bench scenarios --statistical``'s; these fix three."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from model.parameters import ZAFIRA_2001
from tests.support import second_sim as ss
from tests.support.second_sim_drives import analysed_drives, drive_times, driving_min, opened

ONSET_DRIVING_S = 690.0  # the 10-minute baseline, then a minute and a half
AFTER_ONSET_DRIVING_S = 480.0
ROAD = ss.RoadConfig(segments=(ss.RoadSegment(iso_class="C", waviness=2.0),), coherence=0.5,
                     coherence_corner_cpm=1.0, envelopment=ss.Envelopment("hann", 0.2),
                     potholes_per_km=1.0, joints_per_km=0.5)
FAULTS = {"healthy": None, "tyre": ("tyre_pressure", 35.0), "damper": ("damper", 30.0)}


def _vehicle(seed: int, fault):
    speed = ss.random_drive("mixed", 3600.0, np.random.default_rng(seed))
    onset, end = drive_times(speed, ONSET_DRIVING_S, ONSET_DRIVING_S + AFTER_ONSET_DRIVING_S)
    vehicle = ss.VehicleConfig(seed=seed, speed=speed, road=ROAD, payload_kg=150.0,
                               sensors=ss.SensorConfig(dtps_gain_factor=0.8))
    if fault:
        vehicle = dataclasses.replace(vehicle,
                                      fault=ss.Fault(fault[0], "front_left", fault[1], onset))
    return vehicle, onset, end


@pytest.fixture(scope="module")
def drives():
    """Each case's analysis, onset (s) and truth (time, driving seconds), simulated together."""
    return analysed_drives({name: _vehicle(31 + k, fault) for k, (name, fault)
                            in enumerate(FAULTS.items())}, ZAFIRA_2001)


@pytest.mark.slow
def test_a_healthy_car_raises_nothing(drives):
    analysis, _, _ = drives["healthy"]
    assert analysis.state.baseline.ready
    assert opened(analysis) == []


@pytest.mark.slow
def test_a_35_percent_low_tyre_is_found_and_sized(drives):
    analysis, onset, truth = drives["tyre"]
    (fault,) = opened(analysis)
    assert (fault.kind, fault.position) == ("tyre_under_inflation", "front_left")
    assert fault.detected_at_s > onset and driving_min(truth, onset, fault.detected_at_s) <= 3.0
    (latest,) = analysis.state.open_faults
    assert latest.estimate["pressure_drop_pct"] == pytest.approx(35.0, abs=10.0)


@pytest.mark.slow
def test_a_worn_damper_is_found_and_told_from_the_tyre(drives):
    analysis, onset, truth = drives["damper"]
    faults = opened(analysis)
    assert [(f.kind, f.position) for f in faults] == [("damper_wear", "front_left")]
    assert driving_min(truth, onset, faults[0].detected_at_s) <= 5.0
