"""Sample arrays: NumPy's type inference agrees with a per-element check on every mix of JSON
values."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from pydantic_core import PydanticCustomError

from app.ingest.schemas import _samples_array

#: Every JSON value a parsed sample array can hold; numbers near 0 and 1 (where booleans hide).
JSON_VALUES = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(),
                        st.sampled_from([0, 1, 0.0, 1.0, -0.0, 2**63, 2**64, 1.5e308, 2**1024,
                                         10**400]),
                        st.booleans(), st.none(), st.text(max_size=3),
                        st.lists(st.floats(), max_size=2), st.dictionaries(st.text(), st.none()))


def reference(value: list) -> tuple[str, int] | list[float]:
    """One element at a time: the first non-number, else the first non-finite, else the floats."""
    for i, v in enumerate(value):
        if type(v) not in (int, float):
            return ("sample_type", i)
    floats = [to_float(v) for v in value]
    for i, v in enumerate(floats):
        if not math.isfinite(v):
            return ("sample_not_finite", i)
    return floats


def to_float(v: int | float) -> float:
    try:
        return float(v)
    except OverflowError:
        return math.inf


@settings(max_examples=300, deadline=None)
@given(st.lists(JSON_VALUES, max_size=12))
def test_samples_agree_with_a_check_of_each_element(value):
    expected = reference(value)
    try:
        samples = _samples_array(value)
    except PydanticCustomError as error:
        assert (error.type, error.context["index"]) == expected
    else:
        assert samples.dtype == np.float64 and samples.tolist() == expected
