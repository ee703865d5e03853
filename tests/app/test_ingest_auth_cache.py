"""The uploaders' token cache: a device is looked up once per TTL, and a right withdrawn through
the service holds on another app instance on the same database within the check interval, on
SQLite and PostgreSQL."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from ingest_helpers import ADMIN, error_of, make_batch, post_batch
from sqlalchemy import delete, event

from app.auth.service import TokenCache, hash_token
from app.ingest.endpoints import UPLOADER_TTL_S
from app.main import create_app
from app.models import Credential


class Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def test_an_entry_lives_for_its_ttl_keyed_by_hash():
    clock = Clock()
    cache = TokenCache(ttl_s=5.0, clock=clock)
    cache.put("rwd_secret", "value", 0)
    assert cache.get("rwd_secret") == "value" and cache.get("rwd_other") is None
    assert "rwd_secret" not in repr(cache._entries) and hash_token("rwd_secret") in cache._entries
    clock.now_s += 4.999
    assert cache.get("rwd_secret") == "value"
    clock.now_s += 0.001
    assert cache.get("rwd_secret") is None


def test_a_full_cache_drops_expired_entries_first():
    clock = Clock()
    cache = TokenCache(ttl_s=5.0, max_entries=2, clock=clock)
    cache.put("old", 1, 0)
    clock.now_s += 3.0
    cache.put("young", 2, 0)
    clock.now_s += 2.5  # "old" expired, "young" not
    cache.put("new", 3, 0)
    assert (cache.get("old"), cache.get("young"), cache.get("new")) == (None, 2, 3)
    cache.put("newest", 4, 0)  # full of live entries: start over
    assert (cache.get("young"), cache.get("new"), cache.get("newest")) == (None, None, 4)


def test_a_moved_generation_empties_the_cache_and_a_read_under_an_older_one_is_dropped():
    clock = Clock()
    cache = TokenCache(ttl_s=5.0, check_interval_s=0.5, clock=clock)
    assert cache.check_due()
    cache.observe(3, clock.now_s)
    cache.put("rwd_a", "a", 3)
    clock.now_s += 0.499
    assert not cache.check_due() and cache.get("rwd_a") == "a"
    clock.now_s += 0.001
    assert cache.check_due()
    cache.observe(3, clock.now_s)  # unchanged: entries stay
    assert cache.get("rwd_a") == "a" and not cache.check_due()
    cache.observe(4, clock.now_s)  # a right was withdrawn: start over
    assert cache.get("rwd_a") is None
    cache.put("rwd_a", "a as read before the change", 3)  # a lookup that raced the change
    assert cache.get("rwd_a") is None
    cache.put("rwd_b", "b", 5)  # a lookup that saw a newer change than the cache had
    cache.put("rwd_a", "a", 4)
    assert (cache.get("rwd_a"), cache.get("rwd_b")) == (None, "b")


def test_uploads_within_the_ttl_read_no_credential(client, device_token, database):
    """The first upload reads the credential and nodes; the next ones within the TTL do not.
    A credential deleted behind the service's back works until its entry expires, then is 401;
    the rate limit and other checks still apply on every upload."""
    assert post_batch(client, device_token, make_batch(sequence=1)).status_code == 201
    cache = client.app.state.uploader_cache
    clock = cache.clock = Clock()
    cache.put(device_token, cache.get(device_token), cache._generation)  # on the test's clock
    reads: list[str] = []
    engine = client.app.state.database.engine
    listener = lambda _c, _cur, statement, *_a: reads.append(statement)  # noqa: E731
    event.listen(engine, "before_cursor_execute", listener)
    try:
        assert post_batch(client, device_token, make_batch(sequence=2, seed=2)).status_code == 201
        assert not [s for s in reads if "credentials" in s or "FROM nodes" in s]
        with database.write() as session:
            session.execute(delete(Credential).where(Credential.vehicle_id == "zafira-001"))
        assert post_batch(client, device_token, make_batch(sequence=3, seed=3)).status_code == 201
        clock.now_s += 5.0
        refused = post_batch(client, device_token, make_batch(sequence=4, seed=4))
        assert refused.status_code == 401 and "unknown token" in error_of(refused)["message"]
    finally:
        event.remove(engine, "before_cursor_execute", listener)


@pytest.fixture
def second_client(settings):
    """Another app on the same database: a second worker process, as far as caches go."""
    with TestClient(create_app(settings)) as test_client:
        yield test_client


def _cached_on_test_clock(client, device_token: str) -> tuple[TokenCache, Clock]:
    """``client``'s uploader cache, on a test clock, after an upload that filled it."""
    clock = Clock()
    cache = client.app.state.uploader_cache = TokenCache(
        UPLOADER_TTL_S, check_interval_s=client.app.state.settings.credential_check_interval_s,
        clock=clock)
    assert post_batch(client, device_token, make_batch(sequence=1)).status_code == 201
    assert cache.get(device_token) is not None
    return cache, clock


def _device_credential_id(client) -> int:
    listed = client.get("/api/v1/credentials", params={"vehicle_id": "zafira-001"}, headers=ADMIN)
    return listed.json()["items"][0]["credential_id"]


@pytest.mark.parametrize("withdraw, status, code", [
    (lambda c, cid: c.delete(f"/api/v1/credentials/{cid}", headers=ADMIN), 401, "unauthorized"),
    (lambda c, cid: c.post(f"/api/v1/credentials/{cid}/rotate", headers=ADMIN), 401,
     "unauthorized"),
    (lambda c, _: c.post("/api/v1/vehicles/zafira-001/decommission", headers=ADMIN), 403,
     "forbidden"),
], ids=["revoke", "rotate", "decommission"])
def test_a_right_withdrawn_on_one_app_holds_on_another_within_the_check_interval(
        client, second_client, device_token, withdraw, status, code):
    """The second app has the device cached for 5 s. After the first app withdraws the right,
    the second acts on its cache only until its next generation check, due
    ``check_interval_s`` (0.5 s) after the last one: then the token is refused."""
    cache, clock = _cached_on_test_clock(second_client, device_token)
    assert withdraw(client, _device_credential_id(client)).status_code in (200, 201)
    clock.now_s += cache.check_interval_s / 2
    assert post_batch(second_client, device_token, make_batch(sequence=2, seed=2)
                      ).status_code == 201  # within the interval: the cache still answers
    clock.now_s += cache.check_interval_s / 2
    refused = post_batch(second_client, device_token, make_batch(sequence=3, seed=3))
    assert refused.status_code == status and error_of(refused)["code"] == code
    assert clock.now_s < 100.0 + cache.ttl_s  # the refusal came from the check, not the TTL
