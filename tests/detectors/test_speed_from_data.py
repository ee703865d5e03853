"""A car without a speed channel: each window's speed estimated from its data (the wheelbase
delay in the accelerometer-DTPS cross-spectrum, detectors.identification) and recovered within
its stated uncertainty on the project simulator and on the independent second simulator
(tests/support/second_sim.py); a 35 % low tyre found within 5 minutes of driving and a healthy
drive raising nothing (detectors.pipeline)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from detectors.identification import CornerIdentification, identify_corner
from detectors.pipeline import analyse_stream
from detectors.windows import analysis_windows
from model.parameters import ZAFIRA_2001, Faults
from model.sensors import Phase, RoadSegment, SensorStream, simulate_drive
from tests.support import second_sim as ss
from tests.support.second_sim_stream import to_sensor_stream

SPEEDS_KMH = (20.0, 35.0, 60.0, 95.0)


def _without_speed(stream: SensorStream) -> SensorStream:
    return SensorStream(stream.start_s, tuple(c for c in stream.channels if c.sensor != "speed"))


def _identified(stream: SensorStream) -> list[CornerIdentification]:
    """The front-left corner's windows in data order, each warm-started by the last usable."""
    out, warm = [], None
    for window in analysis_windows(_without_speed(stream)):
        result = identify_corner(window, ZAFIRA_2001, "front_left", warm)
        warm = result if result.usable else warm
        out.append(result)
    return out


def _speed_z(cases) -> tuple[np.ndarray, int]:
    """(z of log speed against the truth for the usable windows, windows in all) over
    ``cases``: (true speed km/h, identifications)."""
    z, n = [], 0
    for speed_kmh, results in cases:
        n += len(results)
        z += [np.log(r.speed_kmh.value / speed_kmh) / (r.speed_kmh.std / r.speed_kmh.value)
              for r in results if r.usable]
    return np.array(z), n


def _assert_covered(z: np.ndarray, n_windows: int) -> None:
    """Most windows usable (the rest ``no_speed``: ambiguous), the truth within the stated 95 %
    interval in at least 85 % of them and within 3 stds in at least 90 % (the wrong basins of
    the jagged likelihood that the ambiguity check lets through are the rest)."""
    assert z.size >= 0.6 * n_windows
    assert np.mean(np.abs(z) <= 1.96) >= 0.85
    assert np.mean(np.abs(z) <= 3.0) >= 0.9


@pytest.mark.slow
@pytest.mark.parametrize("road_class", ["B", "D"])
def test_speed_is_recovered_within_its_stated_uncertainty(road_class):
    """Project simulator, 60 s at each of 20-95 km/h on an ISO class B or D road of waviness
    1.5 or 2.5; the window's speed is recorded nowhere in the stream."""
    cases = []
    for k, speed_kmh in enumerate(SPEEDS_KMH):
        stream = simulate_drive(ZAFIRA_2001, 60.0, speed_kmh, rate_hz=200.0, seed=11 + k,
                                roads=[RoadSegment(0.0, road_class, 1.5 + k % 2, 50 + k)])
        cases.append((speed_kmh, _identified(stream)))
    z, n = _speed_z(cases)
    _assert_covered(z, n)
    results = [r for _, rs in cases for r in rs]
    assert {r.reason for r in results} <= {"ok", "no_speed"}
    assert all(r.mean_speed_kmh == r.speed_kmh.value for r in results if r.usable)


@pytest.mark.slow
def test_speed_is_recovered_on_the_second_simulator():
    """The second simulator's own roads (another coherence law, a Hann envelopment of 0.2 m),
    equations of motion and node filters, classes B and C at 25-100 km/h, 90 s each."""
    cases = [(c, v) for c in "BC" for v in (25.0, 45.0, 70.0, 100.0)]
    road = lambda c: ss.RoadConfig(  # noqa: E731
        segments=(ss.RoadSegment(iso_class=c, waviness=2.0),), coherence=0.5,
        coherence_corner_cpm=1.0, envelopment=ss.Envelopment("hann", 0.2))
    vehicles = [ss.VehicleConfig(seed=40 + k, speed=ss.SpeedProfile.constant(v), road=road(c))
                for k, (c, v) in enumerate(cases)]
    chunks = list(ss.simulate_batch(vehicles, 90.0, chunk_s=90.0))
    z, n = _speed_z([(v, _identified(to_sensor_stream([ch.vehicles[i] for ch in chunks])))
                     for i, (_, v) in enumerate(cases)])
    _assert_covered(z, n)


def test_the_speed_estimate_round_trips_through_json():
    stream = simulate_drive(ZAFIRA_2001, 30.0, 50.0, rate_hz=200.0, seed=3,
                            roads=[RoadSegment(0.0, "C", 2.0, 3)])
    (result,) = _identified(stream)
    assert result.usable and result.speed_kmh.std > 0
    back = CornerIdentification.from_dict(json.loads(json.dumps(result.to_dict())))
    assert back.speed_kmh == result.speed_kmh and back.mean_speed_kmh == result.mean_speed_kmh


ONSET_S = 780.0  # after the 10-minute baseline (moving time of the usable windows)
DRIVE = ([0, 300, 600, 900, 1200], [40, 70, 50, 45, 65])


def _drive(faults: Faults, duration_s: float):
    stream = simulate_drive(ZAFIRA_2001, duration_s, DRIVE, rate_hz=200.0, seed=8,
                            roads=[RoadSegment(0.0, "C", 2.0, 8)],
                            phases=[Phase(0.0), Phase(ONSET_S, faults)])
    return analyse_stream(_without_speed(stream), ZAFIRA_2001, ride=False)


def _opened(analysis):
    return [f for s in analysis.steps for f in s.opened]


@pytest.mark.slow
def test_a_35_percent_low_tyre_is_found_within_5_minutes_without_a_speed_channel():
    """The car drives all the time (40-70 km/h), so driving minutes are minutes of data."""
    analysis = _drive(Faults(tyre_pressure_drop_pct={"front_left": 35.0}), ONSET_S + 300.0)
    ready = analysis.state.baseline.ready_s
    assert ready is not None and ready < ONSET_S
    (fault,) = _opened(analysis)
    assert (fault.kind, fault.position) == ("tyre_under_inflation", "front_left")
    assert ONSET_S < fault.detected_at_s <= ONSET_S + 300.0
    assert fault.estimate["pressure_drop_pct"] == pytest.approx(35.0, abs=10.0)


@pytest.mark.slow
def test_a_healthy_car_without_a_speed_channel_raises_nothing():
    analysis = _drive(Faults(), 1320.0)
    assert analysis.state.baseline.ready
    assert _opened(analysis) == []
    usable = [r["front_left"] for r in analysis.results if r["front_left"].usable]
    assert len(usable) >= 0.6 * len(analysis.results)
