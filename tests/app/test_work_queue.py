"""The analysis work queue: enqueued with the batch, claimed by one worker, completed safely."""

from __future__ import annotations

import datetime as dt

from ingest_helpers import make_batch, post_batch

from app.work.repository import claim_next, complete

T0 = dt.datetime(2026, 12, 12, 10, 15, 30, tzinfo=dt.UTC)


def test_claim_complete_and_new_data_during_a_claim(client, device_token, database):
    assert post_batch(client, device_token, make_batch(sequence=1)).status_code == 201
    with database.write() as session:
        claim = claim_next(session, "worker-a")
    assert (claim.vehicle_id, claim.pending_from, claim.pending_until) == (
        "zafira-001", T0, T0 + dt.timedelta(seconds=1))
    with database.write() as session:
        assert claim_next(session, "worker-b") is None  # held by worker-a
    # a batch arriving during the analysis keeps the vehicle pending after completion
    later = make_batch(sequence=2, started_at="2026-12-12T10:15:31Z", seed=2)
    assert post_batch(client, device_token, later).status_code == 201
    with database.write() as session:
        assert complete(session, claim) is False
    with database.write() as session:
        again = claim_next(session, "worker-b")
        assert again.pending_until == T0 + dt.timedelta(seconds=2)
        assert again.pending_batches == 2
    with database.write() as session:
        assert complete(session, again) is True
    with database.write() as session:
        assert claim_next(session, "worker-a") is None


def test_a_stale_claim_is_taken_over(client, device_token, database):
    assert post_batch(client, device_token, make_batch()).status_code == 201
    with database.write() as session:
        dead = claim_next(session, "worker-dead")
    with database.write() as session:
        assert claim_next(session, "worker-b", stale_after_s=600) is None
        taken = claim_next(session, "worker-b", stale_after_s=-1.0)
    assert taken.vehicle_id == dead.vehicle_id and taken.worker_id == "worker-b"
    with database.write() as session:
        assert complete(session, dead) is False  # no longer its claim: nothing deleted
        assert complete(session, taken) is True
