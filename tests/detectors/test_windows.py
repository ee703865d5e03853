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
from model.sensors import Channel, SensorNoise, SensorStream, simulate_drive


@pytest.fixture(scope="module")
def drive():
    return simulate_drive(ZAFIRA_2001, 120.0, 50.0, rate_hz=1000.0, seed=1)


def _with(stream, sensor, change):
    chans = tuple(dataclasses.replace(c, samples=change(c.samples.copy())) if c.sensor == sensor else c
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
    ("accelerometer", lambda x: np.concatenate([x[:60000], np.clip(x[60000:], -2.5, 2.5)]), "clipped"),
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
        Channel(c.sensor, c.position, c.sample_rate_hz, c.unit, c.samples[: int(90 * c.sample_rate_hz)])
        for c in drive.channels))
    assert _reasons(short) == ["ok", "too_short"]


def test_500_hz_nodes_are_resampled():
    s = simulate_drive(ZAFIRA_2001, 60.0, 40.0, rate_hz=500.0, noise=SensorNoise())
    (w,) = analysis_windows(s, window_s=60.0)
    assert w.usable and w.acceleration_ms2["front_left"].size == 12000


def test_a_car_without_a_speed_channel_gets_windows_of_their_own_reason(drive):
    """No speed node: every whole window is ``no_speed`` (never ``dropout``, which means lost
    samples), with no moving time; the other corners' data keep their own checks' order (an
    incomplete window is still ``too_short``)."""
    no_speed = SensorStream(drive.start_s, tuple(c for c in drive.channels if c.sensor != "speed"))
    cut = SensorStream(drive.start_s, tuple(dataclasses.replace(c, samples=c.samples[:-100])
                                            for c in no_speed.channels))
    windows = analysis_windows(cut)
    assert [w.reason for w in windows] == ["no_speed"] * 3 + ["too_short"]
    assert all(w.moving_s == 0.0 and not w.usable for w in windows)
