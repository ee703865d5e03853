"""Adapter: one vehicle's chunks of the second simulator as a ``model.sensors.SensorStream``.

The only module of the second simulator that imports the project (``model.sensors`` for the
``SensorStream`` and ``Channel`` containers); the simulator itself stays independent.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from model.sensors import Channel, SensorStream

from .second_sim import ChannelData, VehicleChunk


def join_chunks(chunks: Sequence[VehicleChunk]) -> dict[str, ChannelData]:
    """The channels of consecutive chunks of one vehicle, samples concatenated in time order."""
    if not chunks:
        raise ValueError("no chunks")
    ordered = sorted(chunks, key=lambda c: c.start_s)
    if len({c.vehicle for c in ordered}) != 1:
        raise ValueError("chunks of more than one vehicle")
    for before, after in zip(ordered, ordered[1:]):
        if abs(before.start_s + before.duration_s - after.start_s) > 1e-9:
            raise ValueError(f"gap or overlap between chunks at {after.start_s} s")
    joined = {}
    for key, first in ordered[0].channels.items():
        samples = np.concatenate([c.channels[key].samples for c in ordered])
        joined[key] = ChannelData(first.sensor, first.position, first.rate_hz, first.unit, samples)
    return joined


def to_sensor_stream(chunks: VehicleChunk | Sequence[VehicleChunk],
                     start_offset_s: float = 0.0) -> SensorStream:
    """``SensorStream(start_s=first chunk start + start_offset_s, channels=(Channel, ...))``."""
    chunks = [chunks] if isinstance(chunks, VehicleChunk) else list(chunks)
    channels = join_chunks(chunks)
    start_s = min(c.start_s for c in chunks) + start_offset_s
    return SensorStream(start_s=start_s, channels=tuple(
        Channel(sensor=ch.sensor, position=ch.position, sample_rate_hz=ch.rate_hz,
                unit=ch.unit, samples=ch.samples) for ch in channels.values()))
