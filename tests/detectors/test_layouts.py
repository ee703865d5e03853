"""Sensor layouts beyond the front-left pair: all four corners instrumented, faults at two of
them at once, each found and sized at its own corner (the project's simulator)."""

from __future__ import annotations

import pytest

from detectors.pipeline import analyse_stream
from model.parameters import CORNERS, ZAFIRA_2001, Faults
from model.sensors import Phase, RoadSegment, simulate_drive

ONSET_S = 660.0


@pytest.mark.slow
def test_faults_at_two_corners_at_once_are_each_found_and_sized_at_their_corner():
    """Front-left tyre 35 % low and rear-right damper 40 % weaker from 11 min on, nodes at all
    four corners (12 chains, thresholds for 4 corners): exactly those two faults open, at their
    corners, within two windows of the onset, sized within 5 points (the targets' tolerance)."""
    stream = simulate_drive(ZAFIRA_2001, ONSET_S + 180.0, 60.0, rate_hz=500.0, seed=7,
                            positions=CORNERS, roads=[RoadSegment(0.0, "C", 2.0, 107)],
                            phases=[Phase(0.0, Faults()), Phase(ONSET_S, Faults(
                                tyre_pressure_drop_pct={"front_left": 35.0},
                                damper_scale={"rear_right": 0.6}))])
    analysis = analyse_stream(stream, ZAFIRA_2001, ride=False)
    opened = {(f.kind, f.position): (w.end_s, f) for w, s in zip(analysis.windows, analysis.steps)
              for f in s.opened}
    assert set(opened) == {("tyre_under_inflation", "front_left"), ("damper_wear", "rear_right")}
    assert all(ONSET_S < t <= ONSET_S + 90.0 for t, _ in opened.values())
    latest = {f.key: f for f in analysis.state.open_faults}
    tyre = latest[opened["tyre_under_inflation", "front_left"][1].key]
    damper = latest[opened["damper_wear", "rear_right"][1].key]
    assert abs(tyre.estimate["pressure_drop_pct"] - 35.0) < 5.0
    assert abs(damper.estimate["damping_change_pct"] + 40.0) < 5.0
