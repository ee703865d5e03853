"""Parsing a batch body with its sample arrays going straight to float64, no Python float each.

An upload is almost all samples: 10 s x 2 channels x 1 kHz is 20000 numbers
in 170 kB. The general parser (:func:`app.api.body.parse_json`, orjson) makes
a Python float of every number and numpy then copies them into an array:
about 0.8 ms of the event loop per such batch. simdjson (pysimdjson) parses
the body into its own tape and hands each ``samples`` array over as a buffer
of doubles, in about 0.2 ms.

The fast path gives exactly what the general parser would, or is not taken:
the body must be an object with distinct keys (no more than the model has,
none with a NUL)
whose ``channels`` is an array of at most :data:`MAX_CHANNELS` such objects,
each with an array of numbers as ``samples``,
and the body's ``[`` bytes must be exactly those arrays (so no sample is
itself an array: simdjson's buffer would flatten it). Anything else, including
every invalid body, goes to the general parser, whose result the validators
check field by field and whose errors name what is wrong.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import simdjson

from app.api.body import parse_json
from app.ingest.schemas import MAX_CHANNELS, BatchIn, ChannelIn


def parse_batch(body: bytes) -> Any:
    """The JSON value of a batch body, its ``channels[i].samples`` as float64 arrays if exact."""
    try:
        document = simdjson.Parser().parse(body)
    except (ValueError, RuntimeError, UnicodeDecodeError):
        return parse_json(body)
    value = _fast_batch(document, body)
    return parse_json(body) if value is None else value


def _fast_batch(document: Any, body: bytes) -> dict | None:
    envelope = _distinct_object(document, len(BatchIn.model_fields))
    if (envelope is None or not isinstance(envelope.get("channels"), simdjson.Array)
            or len(envelope["channels"]) > MAX_CHANNELS):
        return None
    channels = [_distinct_object(c, len(ChannelIn.model_fields)) for c in envelope["channels"]]
    if any(c is None or not isinstance(c.get("samples"), simdjson.Array) for c in channels):
        return None
    if body.count(b"[") != 1 + len(channels):  # a '[' elsewhere: maybe a nested array
        return None
    try:
        for channel in channels:
            channel["samples"] = np.frombuffer(channel["samples"].as_buffer(of_type="d"),
                                               dtype=np.float64)
    except TypeError:  # a sample that is not a number
        return None
    return {**{key: _python(v) for key, v in envelope.items() if key != "channels"},
            "channels": [{key: _python(v) for key, v in c.items()} for c in channels]}


def _distinct_object(value: Any, max_keys: int) -> dict | None:
    """A simdjson object as a dict of its (lazy) values, if its keys are distinct, few (a
    lookup by key is a linear search) and free of NUL (a lookup stops at the first)."""
    if not isinstance(value, simdjson.Object):
        return None
    keys = list(value.keys())
    if len(keys) > max_keys or len(set(keys)) != len(keys) or any("\0" in k for k in keys):
        return None
    return {key: value[key] for key in keys}


def _python(value: Any) -> Any:
    return value.as_dict() if isinstance(value, simdjson.Object) else value
