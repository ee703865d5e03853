"""Pure parts of the request path: bounded gzip inflation, the token bucket, JSON paths."""

from __future__ import annotations

import gzip
import time
import tracemalloc
import zlib

import pytest

from app.api import body as body_module
from app.api.body import MAX_GZIP_MEMBERS, gunzip_limited, parse_json
from app.api.errors import json_path
from app.core.errors import PayloadTooLarge, RequestTimeout, UnsupportedMediaType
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


class CountingInflater:
    """zlib's inflater, counting the compressed bytes it is handed (the work of inflation)."""

    fed_bytes = 0
    make = zlib.decompressobj

    def __init__(self, wbits):
        self._inflater = CountingInflater.make(wbits)

    def decompress(self, data, max_length=0):
        CountingInflater.fed_bytes += len(data)
        return self._inflater.decompress(data, max_length)

    def __getattr__(self, name):
        return getattr(self._inflater, name)


@pytest.fixture
def counting_inflater(monkeypatch):
    CountingInflater.fed_bytes = 0
    monkeypatch.setattr(body_module.zlib, "decompressobj", CountingInflater)
    return CountingInflater


@pytest.mark.parametrize("members", [8, MAX_GZIP_MEMBERS])
def test_inflation_work_is_linear_in_the_input(counting_inflater, members):
    """Each member's input is handed to zlib once, plus at most one input chunk of leftover
    per member: the bytes zlib is fed stay within a constant of the body's size (a body of
    many members once cost its size squared)."""
    part = gzip.compress(bytes(range(256)) * 2000)  # 512 kB of data per member
    data = part * members
    assert gunzip_limited(data, 2**30) == bytes(range(256)) * 2000 * members
    assert counting_inflater.fed_bytes <= len(data) + members * body_module.INFLATE_INPUT_BYTES


def test_many_empty_members_are_refused_after_the_member_limit(counting_inflater):
    """2 MB of empty gzip members (100 000 of them): refused once the limit is passed, having
    handed zlib at most that many members' worth of input."""
    empty = gzip.compress(b"")
    data = empty * (2_000_000 // len(empty))
    with pytest.raises(PayloadTooLarge, match=f"more than {MAX_GZIP_MEMBERS} members"):
        gunzip_limited(data, 8 * MIB)
    assert counting_inflater.fed_bytes <= (MAX_GZIP_MEMBERS + 1) * body_module.INFLATE_INPUT_BYTES


def test_many_empty_members_cost_less_than_inflating_one_real_body():
    """The same 2 MB of empty members against a baseline measured here: inflating one 1 MiB
    body. The refusal must not cost more (it cost 6 s, some 3000 times the baseline, before
    inflation was linear and bounded in members). Best of 5 each, so that a preemption on a
    loaded machine does not decide."""
    real, empty_members = gzip.compress(bytes(range(256)) * 4096), gzip.compress(b"") * 100_000

    def best_s(data: bytes) -> float:
        times = []
        for _ in range(5):
            started = time.perf_counter()
            try:
                gunzip_limited(data, 8 * MIB)
            except PayloadTooLarge:
                pass
            times.append(time.perf_counter() - started)
        return min(times)

    assert best_s(empty_members) < best_s(real)


def test_inflation_stops_at_its_deadline():
    data = gzip.compress(b"x" * 1000)
    with pytest.raises(RequestTimeout):
        gunzip_limited(data, 8 * MIB, deadline=time.monotonic() - 1.0)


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
