"""The batch parser's fast path (simdjson, samples straight to float64) against the general
parser (orjson, then the standard library): for any body, the validated batch, or the error, is
the same; and the contract's ordinary bodies do take the fast path."""

from __future__ import annotations

import json
import uuid

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from app.api.body import parse_json
from app.core.errors import RidewatchError
from app.ingest.parsing import parse_batch
from app.ingest.schemas import BatchIn

#: Raw JSON tokens for a sample: numbers of every form, edge values, and things not numbers.
sample_tokens = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False).map(repr),
    st.integers(-2**70, 2**70).map(str),
    st.sampled_from(["-0.0", "5e-324", "1e308", "1e400", "-1e400", "NaN", "Infinity", "1E+2",
                     "0.1e-400", "18446744073709551615", "true", "false", "null", '"1.5"',
                     "[]", "[1.0]", "[[2]]", '{"a": 1}', "01", "1.", ".5", "+1"]),
)


def _channel(node_id: str, samples: list[str], extra: list[str], drop: int = -1) -> str:
    fields = [f'"node_id": {json.dumps(node_id)}', '"sensor": "accelerometer"',
              '"position": "front_left"', '"sample_rate_hz": 1000.0', '"unit": "m/s2"',
              f'"samples": [{", ".join(samples)}]']
    return "{" + ", ".join([f for i, f in enumerate(fields) if i != drop] + extra) + "}"


extra_fields = st.lists(st.sampled_from([
    '"unit": "g"',                  # a duplicate key (the last one counts)
    '"\\u0075nit": "g"',            # the same, spelled with an escape
    '"unit\\u0000": "g"',           # a key with a NUL (simdjson's lookup stops there)
    '"sequence\\u0000x": 3',
    '"note": "[not an array]"',     # a '[' inside a string
    '"[": 1',                       # ... inside a key
    '"note": "\\u005b"',            # an escaped '['
    '"tags": [1, 2]',               # another array
    '"meta": {"k": [1]}',           # an array inside an object
    '"position": null',
]), max_size=2)


@st.composite
def bodies(draw) -> bytes:
    n_channels = draw(st.integers(0, 3))
    plain = st.lists(st.floats(-1e3, 1e3).map(repr), max_size=30)
    channels = []
    for i in range(n_channels):
        samples = draw(plain)
        if draw(st.booleans()):  # one sample of another kind, anywhere
            samples.insert(draw(st.integers(0, len(samples))), draw(sample_tokens))
        channels.append(_channel(f"n{i}", samples,
                                 draw(extra_fields) if draw(st.integers(0, 2)) == 0 else [],
                                 drop=draw(st.sampled_from([-1, -1, 2, 5]))))
    envelope = [f'"batch_id": "{uuid.UUID(int=draw(st.integers(0, 2**128 - 1)))}"',
                '"vehicle_id": "car-1"', '"gateway_id": "gw-1"',
                f'"sequence": {draw(st.sampled_from(["7"] * 8 + ["-1", "1e2", "2" * 20]))}',
                '"started_at": "2026-05-01T08:00:00Z"', f'"channels": [{", ".join(channels)}]',
                *(draw(extra_fields) if draw(st.integers(0, 2)) == 0 else [])]
    text = "{" + ", ".join(draw(st.permutations(envelope))) + "}"
    prefix = draw(st.sampled_from([""] * 6 + [" \n", "\ufeff"]))
    suffix = draw(st.sampled_from([""] * 6 + [" ", ",", "]"]))
    return (prefix + text + suffix).encode()


def _outcome(parse, body: bytes):
    """What validating the parsed body gives: the batch as plain data, or the errors."""
    try:
        batch = BatchIn.model_validate(parse(body))
    except RidewatchError as exc:
        return "not JSON", type(exc).__name__
    except ValidationError as exc:
        return "invalid", [(e["loc"], e["type"], e.get("ctx", {}).get("index"))
                           for e in exc.errors()]
    return "valid", {**batch.model_dump(exclude={"channels"}), "channels": [
        {**c.model_dump(exclude={"samples"}), "samples": c.samples.tobytes()}
        for c in batch.channels]}


@pytest.mark.slow
@given(bodies())
@settings(max_examples=600, deadline=None, database=None, derandomize=True)
def test_the_fast_path_gives_what_the_general_parser_gives(body):
    assert _outcome(parse_batch, body) == _outcome(parse_json, body)


def _body(channel: str) -> bytes:
    return ("{" + ", ".join([
        f'"batch_id": "{uuid.uuid4()}"', '"vehicle_id": "car-1"', '"gateway_id": "gw-1"',
        '"sequence": 1', '"started_at": "2026-05-01T08:00:00Z"', f'"channels": [{channel}]'])
        + "}").encode()


def test_an_ordinary_batch_takes_the_fast_path():
    """A contract batch comes back with float64 arrays (the fast path), equal to the general
    parser's lists, bit for bit. A nested array, a '[' in a string, a duplicate key and a key
    with a NUL go to the general parser, and give what it gives."""
    samples = [repr(s) for s in (0.5, -0.0, 5e-324, 1e308, 3, -7, 18446744073709551615)]
    body = _body(_channel("n0", samples, []))
    fast = parse_batch(body)["channels"][0]["samples"]
    assert isinstance(fast, np.ndarray) and fast.dtype == np.float64
    assert fast.tobytes() == np.array(parse_json(body)["channels"][0]["samples"],
                                      dtype=np.float64).tobytes()
    for other in (body.replace(b"[0.5,", b"[[0.5],"), body.replace(b'"gw-1"', b'"gw-["'),
                  _body(_channel("n0", samples, ['"unit": "g"'], drop=2)),
                  _body(_channel("n0", samples, ['"unit\\u0000": "g"'], drop=2))):
        assert isinstance(parse_batch(other)["channels"][0]["samples"], list)
        assert _outcome(parse_batch, other) == _outcome(parse_json, other)


@pytest.mark.parametrize("samples, index", [("[[1.0], [2.0]]", 0), ("[1.0, true]", 1),
                                             ("[1.0, NaN]", 1), ("[2, 1e400]", 1)])
def test_samples_that_are_not_finite_numbers_are_named(samples, index):
    body = _body(_channel("n0", [samples[1:-1]], []))
    with pytest.raises(ValidationError) as caught:
        BatchIn.model_validate(parse_batch(body))
    (error,) = caught.value.errors()
    assert error["loc"] == ("channels", 0, "samples") and error["ctx"]["index"] == index
