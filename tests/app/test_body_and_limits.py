"""Pure parts of the request path: bounded gzip inflation, the token bucket, JSON paths."""

from __future__ import annotations

import gzip
import tracemalloc
import zlib

import pytest

from app.api.body import gunzip_limited, parse_json
from app.api.errors import json_path
from app.core.errors import PayloadTooLarge, UnsupportedMediaType
from app.core.ratelimit import TokenBucket

MIB = 1024 * 1024


def test_gzip_bomb_is_refused_within_the_limit_of_memory():
    """1 GiB of zeros in 64 gzip members of 16 MiB (about 1 MB on the wire)."""
    member = gzip.compress(bytes(16 * MIB), compresslevel=9)
    bomb = member * 64
    assert len(bomb) < 2 * MIB
    tracemalloc.start()
    with pytest.raises(PayloadTooLarge, match="decompressed"):
        gunzip_limited(bomb, 8 * MIB)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 3 * 8 * MIB  # O(limit), against the 1 GiB it inflates to


def test_gzip_members_and_exact_limit():
    data = b'{"a": 1}' * 1000
    assert gunzip_limited(gzip.compress(data), len(data)) == data
    assert gunzip_limited(gzip.compress(data[:4000]) + gzip.compress(data[4000:]),
                          len(data)) == data
    with pytest.raises(PayloadTooLarge):
        gunzip_limited(gzip.compress(data), len(data) - 1)
    with pytest.raises(UnsupportedMediaType, match="truncated"):
        gunzip_limited(gzip.compress(data)[:-12], len(data))
    with pytest.raises(UnsupportedMediaType):
        gunzip_limited(zlib.compress(data), len(data))  # zlib framing, not gzip


def test_parse_json_keeps_non_finite_literals_for_the_sample_checks():
    assert parse_json(b'{"s": [1.5, 2]}') == {"s": [1.5, 2]}
    values = parse_json(b'[NaN, Infinity, -Infinity, 1e400]')
    assert [str(v) for v in values] == ["nan", "inf", "-inf", "inf"]
    with pytest.raises(UnsupportedMediaType):
        parse_json(b"<xml/>")


def test_token_bucket_burst_then_rate():
    now = [0.0]
    bucket = TokenBucket(rate_per_s=2.0, burst=3, clock=lambda: now[0])
    assert [bucket.take("d") for _ in range(3)] == [0.0, 0.0, 0.0]
    assert bucket.take("d") == pytest.approx(0.5)  # one token per 1/rate = 0.5 s
    assert bucket.take("other") == 0.0  # per caller
    now[0] = 0.5
    assert bucket.take("d") == 0.0
    now[0] = 100.0  # refills to the burst, no further
    assert [bucket.take("d") for _ in range(4)][-1] > 0


def test_json_path():
    assert json_path(("channels", 1, "samples", 407)) == "channels[1].samples[407]"
    assert json_path(("parameters", "k_f")) == "parameters.k_f"
    assert json_path(()) == ""
