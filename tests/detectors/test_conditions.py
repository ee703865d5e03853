"""Each condition of issue 12's list that the detectors' model does not assume, changed alone on
the second simulator (tests/support/second_sim.py), at the edge of its range: a healthy car
raises nothing and a car whose front-left tyre loses 35 % of its pressure after the baseline
has it found and sized, and nothing else raised.

The reference every condition departs from is the second simulator's ordinary car: class C
road of waviness 2, a squared left/right coherence of 0.5 for long waves that halves at 1
cycle/m, a Hann contact kernel of 0.2 m, no potholes or joints, the specification's sensors
at 500 Hz with the CAN speed at 10 Hz, 150 kg of payload, a mixed drive with stops. Rates over
many random cars are ``ridewatch bench scenarios --statistical``'s (README); these fix one car
per condition and bound what each condition may cost:

* found within ``WITHIN_MIN`` = 3 driving minutes of the onset, the target for stop-and-go
  driving (the 1-minute target for mixed driving is met in 11-15 of 20 runs, README). Three
  minutes are six windows, at least four where a third are refused; a window knows the
  tyre's single-fault log ratio to 0.02-0.05 (README, "What one window knows"; up to 0.08 on
  the bench's noisiest cars), so the fault, -0.28, stands 3.5 or more stds out in each whole
  window, and four such windows together 7 or more, past the scan's 5.3;
* sized within ``SIZE_TOLERANCE_PTS`` = 8 points at the drive's end. At 35 % the size moves
  108 points per unit of log k_t (``100 * 0.755 / 0.7``, the carcass keeping 0.3 of k_t), so a
  window sizes it to 2-5 points (one std) at 0.02-0.05, and the size is the mean of the
  fault's windows after its first: four minutes, at least five of them, std 2.3 points or
  less, of which 8 points are 3.5. The bench's worst over its 40 second-simulator runs of
  this fault was 4.8 points (seeds 80 000).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from model.parameters import ZAFIRA_2001
from tests.support import second_sim as ss
from tests.support.second_sim_drives import analysed_drives, drive_times, driving_min, opened

#: The timeout is a hang guard: the healthy cars' drives (7.5 vehicle-hours at 2 kHz, then
#: analysed) took 5 minutes on a loaded 2-core machine, more than the suite's 300 s.
pytestmark = [pytest.mark.slow, pytest.mark.timeout(1200)]

ONSET_DRIVING_S = 690.0  #: the 10-minute baseline, then a minute and a half
AFTER_ONSET_DRIVING_S = 240.0
#: A healthy car drives half an hour: about 20 minutes monitored after its baseline.
HEALTHY_DRIVING_S = 1800.0
#: The next seed tried for a car that must stop after its onset (the payload condition).
SEED_STEP = 1000
WITHIN_MIN = 3.0
SIZE_TOLERANCE_PTS = 8.0
TYRE_LOSS_PCT = 35.0

REFERENCE_ROAD = ss.RoadConfig(segments=(ss.RoadSegment(iso_class="C", waviness=2.0),),
                               coherence=0.5, coherence_corner_cpm=1.0,
                               envelopment=ss.Envelopment("hann", 0.2))
REFERENCE_SENSORS = ss.SensorConfig()
REFERENCE_PAYLOAD_KG = 150.0


def _road(**changes) -> ss.RoadConfig:
    return dataclasses.replace(REFERENCE_ROAD, **changes)


def _sensors(**changes) -> ss.SensorConfig:
    return dataclasses.replace(REFERENCE_SENSORS, **changes)


#: Condition -> (mix, road, sensors, payloads: None for 150 kg throughout, else the payload at
#: the start and at each stop of the drive in turn, kg).
CONDITIONS = {
    "independent tracks": ("mixed", _road(coherence=0.0), REFERENCE_SENSORS, None),
    "tracks of coherence 0.98 at every wavelength": (
        "mixed", _road(coherence=0.98, coherence_corner_cpm=np.inf), REFERENCE_SENSORS, None),
    "rectangular contact kernel 0.3 m": (
        "mixed", _road(envelopment=ss.Envelopment("rectangular", 0.3)), REFERENCE_SENSORS, None),
    "triangular contact kernel 0.1 m": (
        "mixed", _road(envelopment=ss.Envelopment("triangular", 0.1)), REFERENCE_SENSORS, None),
    "potholes 4 and joints 2 per km, 15-40 mm": (
        "mixed", _road(potholes_per_km=4.0, joints_per_km=2.0), REFERENCE_SENSORS, None),
    "ISO class A, waviness 1.5": (
        "mixed", _road(segments=(ss.RoadSegment(iso_class="A", waviness=1.5),)),
        REFERENCE_SENSORS, None),
    "ISO class D, waviness 3": (
        "mixed", _road(segments=(ss.RoadSegment(iso_class="D", waviness=3.0),)),
        REFERENCE_SENSORS, None),
    "sensor noise 3x": ("mixed", REFERENCE_ROAD, _sensors(noise_factor=3.0), None),
    "charge amplifiers, high-pass 0.5 Hz": (
        "mixed", REFERENCE_ROAD, _sensors(highpass_hz=0.5), None),
    "DTPS gain 0.7x": ("mixed", REFERENCE_ROAD, _sensors(dtps_gain_factor=0.7), None),
    "DTPS gain 1.4x": ("mixed", REFERENCE_ROAD, _sensors(dtps_gain_factor=1.4), None),
    "CAN speed in whole km/h at 1 Hz": (
        "mixed", REFERENCE_ROAD, _sensors(speed_rate_hz=1.0, speed_quantum_kmh=1.0), None),
    "payload 0 to 400 kg and back at every stop": (
        "mixed", REFERENCE_ROAD, REFERENCE_SENSORS, (0.0, 400.0)),
    "urban stop-and-go": ("urban", REFERENCE_ROAD, REFERENCE_SENSORS, None),
    "motorway": ("motorway", REFERENCE_ROAD, REFERENCE_SENSORS, None),
}


def _vehicle(seed: int, condition: str, faulty: bool):
    """(vehicle, onset s or None, end s): the condition's car on its drive. Where the payload
    changes, the drive must stop after the onset (after the baseline, for a healthy car), so
    that the fault is found and sized, and a healthy car watched, across a change: the first
    seed from ``seed`` on, in steps of :data:`SEED_STEP`, whose drive does."""
    mix, road, sensors, payloads = CONDITIONS[condition]
    while True:
        speed = ss.random_drive(mix, 3600.0, np.random.default_rng(seed))
        onset, end = drive_times(speed, ONSET_DRIVING_S, ONSET_DRIVING_S + AFTER_ONSET_DRIVING_S
                                 if faulty else HEALTHY_DRIVING_S)
        stops = [0.5 * (t0 + t1) for t0, t1 in ss.stop_intervals(speed) if t1 < end]
        if not payloads or any(t > onset for t in stops):
            break
        seed += SEED_STEP
    changes = tuple((t, payloads[(k + 1) % len(payloads)]) for k, t in enumerate(stops)
                    ) if payloads else ()
    vehicle = ss.VehicleConfig(seed=seed, speed=speed, road=road, sensors=sensors,
                               payload_kg=payloads[0] if payloads else REFERENCE_PAYLOAD_KG,
                               payload_changes=changes)
    if not faulty:
        return vehicle, None, end
    fault = ss.Fault("tyre_pressure", "front_left", TYRE_LOSS_PCT, onset)
    return dataclasses.replace(vehicle, fault=fault), onset, end


@pytest.fixture(scope="module")
def healthy_drives():
    """condition -> (analysis, None, truth) of its healthy car, every car in one batch."""
    return analysed_drives({name: _vehicle(500 + 2 * k, name, faulty=False)
                            for k, name in enumerate(CONDITIONS)}, ZAFIRA_2001)


@pytest.fixture(scope="module")
def faulty_drives():
    """condition -> (analysis, onset s, truth) of its car with the low tyre, in one batch."""
    return analysed_drives({name: _vehicle(501 + 2 * k, name, faulty=True)
                            for k, name in enumerate(CONDITIONS)}, ZAFIRA_2001)


@pytest.mark.parametrize("condition", CONDITIONS)
def test_a_healthy_car_raises_nothing(healthy_drives, condition):
    analysis, _, _ = healthy_drives[condition]
    assert analysis.state.baseline.ready
    assert opened(analysis) == []


@pytest.mark.parametrize("condition", CONDITIONS)
def test_a_35_percent_low_tyre_is_found_and_sized(faulty_drives, condition):
    analysis, onset, truth = faulty_drives[condition]
    assert analysis.state.baseline.ready and analysis.state.baseline.ready_s <= onset
    (fault,) = opened(analysis)
    assert (fault.kind, fault.position) == ("tyre_under_inflation", "front_left")
    assert onset < fault.detected_at_s
    assert driving_min(truth, onset, fault.detected_at_s) <= WITHIN_MIN
    (latest,) = analysis.state.open_faults
    assert latest.estimate["pressure_drop_pct"] == pytest.approx(TYRE_LOSS_PCT,
                                                                 abs=SIZE_TOLERANCE_PTS)
