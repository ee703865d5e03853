"""Window usability: each fault of the data is named, clean driving passes, decimation keeps
the analysis band, stops and single bumps cost only the segments they touch. The checks are
exercised on 60 s windows (a corruption in the second one leaves the first untouched); the
default length cuts the same drive into WINDOW_S pieces."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.signal

from detectors.windows import MIN_SPEED_KMH, SEGMENT_HOP_S, SEGMENT_S, WINDOW_S, analysis_windows
from model.parameters import ZAFIRA_2001
from model.sensors import Channel, RoadSegment, SensorNoise, SensorStream, simulate_drive


@pytest.fixture(scope="module")
def drive():
    return simulate_drive(ZAFIRA_2001, 120.0, 50.0, rate_hz=1000.0, seed=1)


def _with(stream, sensor, change):
    chans = tuple(dataclasses.replace(c, samples=change(c.samples.copy()))
                  if c.sensor == sensor else c
                  for c in stream.channels)
    return SensorStream(stream.start_s, chans)


def _reasons(stream):
    return [w.reason for w in analysis_windows(stream, window_s=60.0)]


def test_default_windows_tile_the_drive(drive):
    windows = analysis_windows(drive)
    assert [(w.start_s, w.end_s, w.reason) for w in windows] == [
        (k * WINDOW_S, (k + 1) * WINDOW_S, "ok") for k in range(int(120 / WINDOW_S))]


def test_clean_drive_is_usable_and_decimated_to_200_hz(drive):
    windows = analysis_windows(drive, window_s=60.0)
    assert [w.reason for w in windows] == ["ok", "ok"]
    w = windows[0]
    assert (w.start_s, w.end_s, w.rate_hz, w.moving_s) == (0.0, 60.0, 200.0, 60.0)
    raw = drive.channel("accelerometer", "front_left").samples[:60000]
    f1, p1 = scipy.signal.welch(raw, fs=1000.0, nperseg=8000)
    f2, p2 = scipy.signal.welch(w.acceleration_ms2["front_left"], fs=200.0, nperseg=1600)
    band = (f2 > 0.5) & (f2 < 20)
    np.testing.assert_allclose(p2[band], np.interp(f2[band], f1, p1), rtol=1e-2)


def _set(i0, i1, value):
    def change(x):
        x[i0:i1] = value
        return x
    return change


@pytest.mark.parametrize("sensor, change, reason", [
    ("accelerometer", _set(70000, 70100, np.nan), "dropout"),
    ("tyre_pressure", _set(70000, 71000, 0.25), "flatline"),
    ("accelerometer", lambda x: np.concatenate([x[:60000], np.clip(x[60000:], -2.5, 2.5)]),
     "clipped"),
    # a bump every 3 s from 60 s on: no 8 s segment of the second window is free of one
    ("accelerometer", lambda x: x + 40 * np.exp(-((np.arange(x.size) % 3000 - 1500) / 30.0) ** 2)
     * (np.arange(x.size) >= 60000), "transient"),
    ("speed", lambda v: np.where(np.arange(v.size) > 650, 10.0, v), "too_slow"),
    ("speed", lambda v: np.where(np.arange(v.size) > 650, 3.0, v), "standstill"),
])
def test_each_defect_is_named(drive, sensor, change, reason):
    """Second window corrupted, first one untouched."""
    assert _reasons(_with(drive, sensor, change)) == ["ok", reason]


def _segments_covering(t_s: float) -> set[float]:
    """Starts (s from the window's start) of the segments that contain t_s."""
    starts = np.arange(0.0, 60.0 - SEGMENT_S + 1e-9, SEGMENT_HOP_S)
    return {float(s) for s in starts if s <= t_s < s + SEGMENT_S}


def test_a_single_bump_costs_only_the_segments_it_touches(drive):
    stream = _with(drive, "accelerometer",
                   lambda x: x + 40 * np.exp(-((np.arange(x.size) - 90000) / 30.0) ** 2))
    first, second = analysis_windows(stream, window_s=60.0)
    assert (first.reason, second.reason) == ("ok", "ok")
    used = {i / second.rate_hz for i in second.segment_starts}
    every = {i / first.rate_hz for i in first.segment_starts}
    assert every == set(np.arange(0.0, 60.0 - SEGMENT_S + 1e-9, SEGMENT_HOP_S))
    assert used == every - _segments_covering(30.0)


def test_stops_and_ramps_leave_the_moving_segments_usable():
    """Stop-and-go: 0 -> 40 km/h in 5 s, 20 s at 40, back to 0 in 5 s, 30 s stopped. The
    window keeps exactly the segments whose lowest speed is at least MIN_SPEED_KMH."""
    knots = ([0, 5, 25, 30, 60], [0, 40, 40, 0, 0])
    stream = simulate_drive(ZAFIRA_2001, 60.0, knots, rate_hz=500.0, seed=2)
    (w,) = analysis_windows(stream, window_s=60.0)
    assert w.usable
    starts = np.arange(0.0, 60.0 - SEGMENT_S + 1e-9, SEGMENT_HOP_S)
    t = np.linspace(0.0, 60.0, 60001)
    v = np.interp(t, *knots)
    moving = [s for s in starts if v[(t >= s) & (t < s + SEGMENT_S)].min() >= MIN_SPEED_KMH]
    assert [i / w.rate_hz for i in w.segment_starts] == moving == [4.0, 8.0, 12.0, 16.0, 20.0]


def test_short_stream_marks_its_last_window(drive):
    short = SensorStream(drive.start_s, tuple(
        Channel(c.sensor, c.position, c.sample_rate_hz, c.unit,
                c.samples[: int(90 * c.sample_rate_hz)])
        for c in drive.channels))
    assert _reasons(short) == ["ok", "too_short"]


def test_500_hz_nodes_are_resampled():
    s = simulate_drive(ZAFIRA_2001, 60.0, 40.0, rate_hz=500.0, noise=SensorNoise())
    (w,) = analysis_windows(s, window_s=60.0)
    assert w.usable and w.acceleration_ms2["front_left"].size == 12000


def _without(stream, sensor: str, position: str | None = None) -> SensorStream:
    """``stream`` without its ``sensor`` channels (at ``position`` only, when given)."""
    return SensorStream(stream.start_s, tuple(
        c for c in stream.channels
        if not (c.sensor == sensor and (position is None or c.position == position))))


def test_a_car_without_a_speed_channel_has_its_windows_speed_estimated(drive):
    """No speed node, a rolling car: every window is judged moving from the data, all its
    segments used, and marked for the identification to estimate its speed."""
    windows = analysis_windows(_without(drive, "speed"))
    assert [w.reason for w in windows] == ["ok"] * 4
    assert all(w.speed_estimated and w.moving_s == WINDOW_S and w.speed_kmh.size == 0
               for w in windows)
    assert [len(w.segment_starts) for w in windows] == [6] * 4
    assert not any(w.speed_estimated for w in analysis_windows(drive))


def _idling(stream, amplitude_ms2: float, seed: int = 0):
    """``stream`` with an idling engine's tones at its accelerometers (m/s^2 each) and a tenth of
    that, in kPa, at its DTPS: a four-cylinder's firing frequency at 800 rpm (26.7 Hz), a
    three-cylinder's (1.5th order at 750 rpm: 18.75 Hz, inside the fit's band), a first-order
    unbalance (13.3 Hz) and its harmonic, at random phases."""
    rng = np.random.default_rng(seed)
    tones_hz = (26.7, 18.75, 13.3, 26.6)

    def add(c):
        if c.sensor == "speed":
            return c
        t = np.arange(c.samples.size) / c.sample_rate_hz
        scale = amplitude_ms2 * (1.0 if c.sensor == "accelerometer" else 0.1)
        x = sum(np.sin(2 * np.pi * f * t + rng.uniform(0, 2 * np.pi)) for f in tones_hz)
        return dataclasses.replace(c, samples=c.samples + scale * x)
    return SensorStream(stream.start_s, tuple(add(c) for c in stream.channels))


def test_a_standing_car_with_its_engine_idling_is_not_judged_moving():
    """Standing (the road does not move under the tyres), engine idling with tones of 0.1 m/s^2
    each at the strut top, one of them inside the fit's band, ten times the accelerometer's
    noise RMS: without a speed channel no block is judged moving, so every window is a
    ``standstill`` with no moving time (the baseline's progress stays put). The same tones on a
    rolling car leave it moving."""
    standing = _without(_idling(simulate_drive(ZAFIRA_2001, 90.0, 0.0, rate_hz=500.0, seed=3),
                                0.1), "speed")
    windows = analysis_windows(standing)
    assert [(w.reason, w.moving_s) for w in windows] == [("standstill", 0.0)] * 3
    rolling = _without(_idling(simulate_drive(ZAFIRA_2001, 60.0, 20.0, rate_hz=500.0, seed=3,
                                              roads=[RoadSegment(0.0, "A", 2.0, 3)]), 0.1),
                       "speed")
    assert [(w.reason, w.moving_s) for w in analysis_windows(rolling)] == [("ok", WINDOW_S)] * 2


def test_stops_are_judged_from_the_data_without_a_speed_channel():
    """Stop-and-go on a class B road without a speed channel: 0 -> 40 km/h in 5 s, 20 s at 40,
    back to 0 in 5 s, 30 s stopped. The moving time is the 4 s blocks the rule judges moving:
    within one block of the 28.75 s above 5 km/h that a speed channel would count, the stop
    never counted; the segments used lie within the drive's moving part."""
    knots = ([0, 5, 25, 30, 60], [0, 40, 40, 0, 0])
    stream = simulate_drive(ZAFIRA_2001, 60.0, knots, rate_hz=500.0, seed=2,
                            roads=[RoadSegment(0.0, "B", 2.0, 2)])
    (w,) = analysis_windows(_without(stream, "speed"), window_s=60.0)
    assert w.usable and w.speed_estimated
    assert abs(w.moving_s - 28.75) <= SEGMENT_HOP_S
    used = [i / w.rate_hz for i in w.segment_starts]
    assert len(used) >= 4 and max(used) + SEGMENT_S <= 30.0


def test_a_car_whose_speed_cannot_be_estimated_gets_windows_of_their_own_reason(drive):
    """No speed node and no corner with both an accelerometer and a DTPS (the speed rests on
    their cross-spectrum): every whole window is ``no_speed`` (never ``dropout``, which means
    lost samples); the other checks keep their order (an incomplete window is still
    ``too_short``)."""
    no_speed = _without(_without(drive, "speed"), "tyre_pressure")
    cut = SensorStream(drive.start_s, tuple(dataclasses.replace(c, samples=c.samples[:-100])
                                            for c in no_speed.channels))
    windows = analysis_windows(cut)
    assert [w.reason for w in windows] == ["no_speed"] * 3 + ["too_short"]
    assert not any(w.usable for w in windows)
