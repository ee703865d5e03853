"""The uploaders' token cache: a device is looked up once per TTL, on SQLite and PostgreSQL."""

from __future__ import annotations

from ingest_helpers import error_of, make_batch, post_batch
from sqlalchemy import delete, event

from app.auth.service import TokenCache, hash_token
from app.models import Credential


class Clock:
    def __init__(self) -> None:
        self.now_s = 100.0

    def __call__(self) -> float:
        return self.now_s


def test_an_entry_lives_for_its_ttl_keyed_by_hash():
    clock = Clock()
    cache = TokenCache(ttl_s=5.0, clock=clock)
    cache.put("rwd_secret", "value")
    assert cache.get("rwd_secret") == "value" and cache.get("rwd_other") is None
    assert "rwd_secret" not in repr(cache._entries) and hash_token("rwd_secret") in cache._entries
    clock.now_s += 4.999
    assert cache.get("rwd_secret") == "value"
    clock.now_s += 0.001
    assert cache.get("rwd_secret") is None


def test_a_full_cache_drops_expired_entries_first():
    clock = Clock()
    cache = TokenCache(ttl_s=5.0, max_entries=2, clock=clock)
    cache.put("old", 1)
    clock.now_s += 3.0
    cache.put("young", 2)
    clock.now_s += 2.5  # "old" expired, "young" not
    cache.put("new", 3)
    assert (cache.get("old"), cache.get("young"), cache.get("new")) == (None, 2, 3)
    cache.put("newest", 4)  # full of live entries: start over
    assert (cache.get("young"), cache.get("new"), cache.get("newest")) == (None, None, 4)


def test_uploads_within_the_ttl_read_no_credential(client, device_token, database):
    """The first upload reads the credential and nodes; the next ones within the TTL do not.
    A credential deleted behind the service's back works until its entry expires, then is 401;
    the rate limit and other checks still apply on every upload."""
    assert post_batch(client, device_token, make_batch(sequence=1)).status_code == 201
    cache = client.app.state.uploader_cache
    clock = cache.clock = Clock()
    cache.put(device_token, cache.get(device_token))  # expiring on the test's clock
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
