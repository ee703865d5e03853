"""Scenarios end to end (simulated sensor streams -> windows -> identification -> decisions):
faults are found at the right corner, of the right kind and size, within the targets
(35 % under-inflation within a minute of its onset, 20 % within 3 minutes, damper -30 % within
5, spring -25 % within 10); payload, speed, road class and waviness never raise one;
re-inflation resolves."""

from __future__ import annotations

import json

import numpy as np
import pytest

from detectors.decision import DetectorState
from detectors.pipeline import analyse_stream
from detectors.windows import WINDOW_S
from model.parameters import ZAFIRA_2001, Faults
from model.sensors import Phase, RoadSegment, simulate_drive

ONSET_S = 720.0  # after the 10-minute baseline (and two more healthy windows)
SPEEDS = ([0, 300, 600, 900, 1200, 1500], [30, 80, 50, 40, 70, 55])
ROADS = [RoadSegment(0, "B", 2.0, 1), RoadSegment(500, "C", 1.5, 2), RoadSegment(1000, "D", 2.5, 3)]


def _drive(phases, duration_s=1440.0, seed=5, roads=ROADS):
    stream = simulate_drive(ZAFIRA_2001, duration_s, SPEEDS, rate_hz=200.0, roads=roads,
                            phases=phases, seed=seed)
    return analyse_stream(stream, ZAFIRA_2001)


def _opened(analysis):
    return [f for s in analysis.steps for f in s.opened]


@pytest.mark.slow
def test_healthy_drive_with_payload_speed_and_road_changes_raises_nothing():
    phases = [Phase(0.0), Phase(800.0, Faults(payload_kg=300.0, payload_x_m=-0.8)),
              Phase(1300.0, Faults(payload_kg=80.0, payload_x_m=0.3))]
    a = _drive(phases, duration_s=1800.0)
    assert a.state.baseline.ready
    assert _opened(a) == []
    mass = np.array([r["front_left"].sprung_mass_ratio.value for r in a.results])
    start = np.array([w.start_s for w in a.windows])
    # the payload is seen as mass (the fit puts it at the CG; this one sits 0.8 m behind it)
    loaded, empty = (start >= 840) & (start < 1260), start < 600
    assert np.median(mass[loaded]) - np.median(mass[empty]) > 0.1


@pytest.fixture(scope="module")
def pressure_drop():
    return _drive([Phase(0.0), Phase(ONSET_S, Faults(tyre_pressure_drop_pct={"front_left": 20.0})),
                   Phase(1260.0)], duration_s=1500.0)


@pytest.mark.slow
def test_pressure_drop_found_sized_and_within_three_minutes(pressure_drop):
    (fault,) = _opened(pressure_drop)
    assert (fault.kind, fault.position) == ("tyre_under_inflation", "front_left")
    assert ONSET_S <= fault.evidence_from_s < fault.detected_at_s <= ONSET_S + 180.0
    est = fault.estimate
    assert abs(est["pressure_drop_pct"] - 20.0) < max(2.5 * est["pressure_drop_pct_std"], 3.0)
    ev = fault.evidence
    assert ev["current_wheel_hop_frequency_hz"] < ev["baseline_wheel_hop_frequency_hz"] * 0.97
    assert abs(ev["current_body_frequency_hz"] / ev["baseline_body_frequency_hz"] - 1) < 0.03


@pytest.mark.slow
def test_reinflation_resolves_the_fault(pressure_drop):
    resolved = [f for s in pressure_drop.steps for f in s.resolved]
    assert [f.kind for f in resolved] == ["tyre_under_inflation"]
    assert 1260.0 < resolved[0].resolved_at_s <= 1260.0 + 240.0
    assert pressure_drop.state.open_faults == ()


@pytest.mark.slow
def test_large_under_inflation_is_found_in_the_first_whole_window():
    """35 %: about 7 standard deviations in one window, past the one-window threshold. The onset
    falls inside a window; the next whole window confirms it, within a minute of the onset.
    The size leaves out the straddling window: within 2.5 of its stated standard deviations
    at the alarm (one window), and within the issue's +-5 points three windows later."""
    onset = ONSET_S + 0.4 * WINDOW_S
    a = _drive([Phase(0.0), Phase(onset, Faults(tyre_pressure_drop_pct={"front_left": 35.0}))],
               duration_s=onset + 150.0)
    (fault,) = _opened(a)
    assert fault.kind == "tyre_under_inflation"
    assert fault.evidence_from_s <= onset < fault.detected_at_s <= onset + 60.0
    est = fault.estimate
    assert abs(est["pressure_drop_pct"] - 35.0) < 2.5 * est["pressure_drop_pct_std"]
    (latest,) = a.state.open_faults
    assert latest.estimate["pressure_drop_pct"] == pytest.approx(35.0, abs=5.0)


@pytest.mark.parametrize("faults, kind, key, size_pct, within_s", [
    (Faults(damper_scale={"front_left": 0.7}), "damper_wear", "damping_change_pct", -30.0, 300.0),
    # the body modes are known to ~9 % a window (spring) against ~3 % (damper): slower
    (Faults(spring_scale={"front_left": 0.75}), "spring_weakening", "stiffness_change_pct",
     -25.0, 600.0),
])
@pytest.mark.slow
def test_damper_wear_and_spring_weakening_are_told_apart(faults, kind, key, size_pct, within_s):
    a = _drive([Phase(0.0), Phase(ONSET_S, faults)], duration_s=ONSET_S + within_s)
    opened = _opened(a)
    assert [(f.kind, f.position) for f in opened] == [(kind, "front_left")]
    assert opened[0].detected_at_s <= ONSET_S + within_s
    estimate = opened[0].estimate
    assert estimate[key] == pytest.approx(size_pct, abs=3 * estimate[f"{key}_std"] + 2)


@pytest.mark.slow
def test_state_resumes_from_what_was_stored():
    """Analysing in two parts through JSON gives the same decisions as in one go."""
    phases = [Phase(0.0), Phase(600.0, Faults(damper_scale={"front_left": 0.6}))]
    stream = simulate_drive(ZAFIRA_2001, 960.0, 50.0, rate_hz=200.0, phases=phases, seed=2)
    whole = analyse_stream(stream, ZAFIRA_2001)
    first = analyse_stream(_cut(stream, 0, 600), ZAFIRA_2001)
    stored = json.loads(json.dumps(first.state.to_dict()))
    second = analyse_stream(_cut(stream, 600, 960), ZAFIRA_2001, DetectorState.from_dict(stored),
                            first.warm_start)
    assert first.state.baseline.ready and not whole.steps[9].opened
    assert second.state.open_faults == whole.state.open_faults != ()


def _cut(stream, t0, t1):
    from model.sensors import Channel, SensorStream
    chans = tuple(Channel(c.sensor, c.position, c.sample_rate_hz, c.unit,
                          c.samples[int(t0 * c.sample_rate_hz):int(t1 * c.sample_rate_hz)])
                  for c in stream.channels)
    return SensorStream(start_s=stream.start_s + t0, channels=chans)
