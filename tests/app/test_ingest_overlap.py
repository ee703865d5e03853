"""A node's data time is stored once: a batch re-sending stored samples under a new batch_id is
409, naming the node and the span; other nodes for the same seconds are normal (SQLite and
PostgreSQL)."""

from __future__ import annotations

import copy
import datetime as dt
import uuid

import pytest
from ingest_helpers import ADMIN, ZAFIRA, error_of, make_batch, post_batch, register
from sqlalchemy import func, select

from app.core.errors import Conflict
from app.ingest import repository, service
from app.ingest.repository import read_channel
from app.ingest.schemas import BatchIn
from app.ingest.writer import commit_group
from app.models import AnalysisWork, Chunk

T0 = dt.datetime(2026, 12, 12, 10, 15, 30, tzinfo=dt.UTC)
#: A car instrumented at two corners: more channels than the gateway puts in one batch.
TWO_CORNERS = {**ZAFIRA, "vehicle_id": "zafira-4c", "nodes": ZAFIRA["nodes"] + [
    {"node_id": "vib-rr", "sensor": "accelerometer", "position": "rear_right",
     "sensitivity": 3.770},
    {"node_id": "dtps-rr", "sensor": "tyre_pressure", "position": "rear_right",
     "sensitivity": 11.43}]}


def _resent(batch: dict, shift_s: float = 0.0) -> dict:
    """The batch under a new batch_id and sequence, ``shift_s`` later."""
    again = copy.deepcopy(batch)
    again["batch_id"], again["sequence"] = str(uuid.uuid4()), batch["sequence"] + 1
    start = dt.datetime.fromisoformat(batch["started_at"]) + dt.timedelta(seconds=shift_s)
    again["started_at"] = start.isoformat()
    return again


def _chunks(database) -> int:
    with database.read() as session:
        return session.scalar(select(func.count()).select_from(Chunk))


def _stored_batches(client, vehicle_id="zafira-001") -> int:
    return client.get(f"/api/v1/vehicles/{vehicle_id}", headers=ADMIN).json()["batches"]["count"]


@pytest.mark.parametrize("shift_s", [0.0, 0.5, -0.5])
def test_stored_samples_resent_under_a_new_batch_id_are_409(client, device_token, database,
                                                             shift_s):
    batch = make_batch()
    assert post_batch(client, device_token, batch).status_code == 201
    response = post_batch(client, device_token, _resent(batch, shift_s))
    assert response.status_code == 409, response.text
    error = error_of(response)
    assert (error["code"], error["field"]) == ("conflict", "channels[0].samples")
    overlap_from = T0 + dt.timedelta(seconds=max(shift_s, 0.0))
    overlap_to = T0 + dt.timedelta(seconds=1.0 + min(shift_s, 0.0))
    assert "'vib-fl'" in error["message"] and batch["batch_id"] in error["message"]
    for t in (overlap_from, overlap_to):
        assert t.isoformat(timespec="milliseconds").replace("+00:00", "Z") in error["message"]
    assert (_stored_batches(client), _chunks(database)) == (1, 3)
    with database.read() as session:
        assert session.get(AnalysisWork, "zafira-001").pending_batches == 1
    # the same batch_id again is still the idempotent duplicate
    assert post_batch(client, device_token, batch).json()["status"] == "duplicate"


def test_consecutive_batches_within_the_clock_jitter_are_stored(client, device_token, database):
    first = make_batch()
    assert post_batch(client, device_token, first).status_code == 201
    # the next second, its clock 50 ms behind: 50 ms of overlap, within the 100 ms jitter
    assert post_batch(client, device_token, _resent(first, 0.95)).status_code == 201
    assert (_stored_batches(client), _chunks(database)) == (2, 6)


def test_a_slow_channel_one_sample_longer_than_the_batch_is_no_overlap(client, device_token,
                                                                         database):
    """A 1 Hz speed channel of 11 samples beside 10 s of accelerometer and pressure (channels may
    differ by one sample period): its last sample instant is the next batch's first, which
    follows exactly 10 s later and is stored, not refused (a 409 would make the gateway drop
    the whole batch)."""
    first = make_batch(duration_s=10.0)
    speed = first["channels"][2]
    speed["sample_rate_hz"], speed["samples"] = 1.0, [42.0] * 11
    assert post_batch(client, device_token, first).status_code == 201
    second = _resent(first, 10.0)
    assert post_batch(client, device_token, second).status_code == 201
    # a batch starting 1 s before the previous one ends overlaps its 1 kHz channels: refused
    third = _resent(second, 10.0)
    third["started_at"] = (dt.datetime.fromisoformat(second["started_at"])
                           + dt.timedelta(seconds=9.0)).isoformat()
    assert post_batch(client, device_token, third).status_code == 409
    assert _stored_batches(client) == 2


def test_other_nodes_for_the_same_seconds_are_stored_and_read_back(client, database):
    token = register(client, TWO_CORNERS)
    front = make_batch(vehicle_id="zafira-4c")
    rear = make_batch(vehicle_id="zafira-4c", seed=1)
    rear["batch_id"], rear["sequence"] = str(uuid.uuid4()), 2
    rear["channels"] = [dict(c, node_id=c["node_id"].replace("fl", "rr"), position="rear_right")
                        for c in rear["channels"][:2]]
    for body in (front, rear):
        assert post_batch(client, token, body).status_code == 201, body["channels"][0]["node_id"]
    assert _stored_batches(client, "zafira-4c") == 2
    with database.read() as session:
        for position, body in (("front_left", front), ("rear_right", rear)):
            (segment,) = read_channel(session, "zafira-4c", "accelerometer", position, T0,
                                      T0 + dt.timedelta(seconds=1))
            assert segment.batch_id == uuid.UUID(body["batch_id"])
    # and the rear's samples sent again under a new id are refused, naming the rear node
    response = post_batch(client, token, _resent(rear))
    assert response.status_code == 409 and "'vib-rr'" in error_of(response)["message"]


def test_a_group_stores_the_first_of_two_overlapping_batches(device_token, database):
    """One transaction (group commit) holding a batch and its copy under another batch_id:
    the first in store order is stored, the other is a conflict; a copy of the refused batch
    in the same group is refused too, not a duplicate."""
    batch = make_batch()
    copy_ = _resent(batch)
    with database.read() as session:
        nodes = repository.nodes_by_id(session, "zafira-001")
    prepared = [service.prepare(BatchIn.model_validate(b), nodes, service.ANY_DATA_TIME)
                for b in (copy_, batch, copy_)]
    outcomes = commit_group(database, prepared)
    assert outcomes[1].status == "stored"
    assert all(isinstance(o, Conflict) and o.field == "channels[0].samples"
               for o in (outcomes[0], outcomes[2]))
    assert _chunks(database) == 3
    with database.read() as session:
        assert session.get(AnalysisWork, "zafira-001").pending_batches == 1
