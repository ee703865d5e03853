"""Group commit: several batches in one transaction, each with its own outcome, on SQLite and
PostgreSQL."""

from __future__ import annotations

import asyncio
import copy
import dataclasses
import uuid

import httpx
import numpy as np
from ingest_helpers import ZAFIRA, make_batch, register
from sqlalchemy import event, func, select
from sqlalchemy.exc import IntegrityError
from test_unavailable import write_lock_held

from app.core.db import Database
from app.core.errors import Conflict, Unavailable
from app.ingest import repository, service
from app.ingest.schemas import BatchIn
from app.ingest.writer import commit_group
from app.models import AnalysisWork, Batch, Chunk


def prepared(database: Database, body: dict) -> service.PreparedBatch:
    with database.read() as session:
        nodes = repository.nodes_by_id(session, body["vehicle_id"])
    return service.prepare(BatchIn.model_validate(body), nodes, service.ANY_DATA_TIME)


def counts(database: Database) -> tuple[int, int]:
    with database.read() as session:
        return tuple(session.execute(select(func.count()).select_from(t)).scalar_one()
                     for t in (Batch, Chunk))


def body(sequence: int) -> dict:
    return make_batch(sequence=sequence, seed=sequence,
                      started_at=f"2026-12-12T10:15:{30 + sequence:02d}.000Z")


def test_group_stores_each_batch_once_with_its_own_outcome(device_token, database):
    """One transaction, outcomes as if stored one after another: a copy is a duplicate,
    other content under a stored batch_id a conflict; sequences 1, 2, 5 leave a gap of 2."""
    first, second, fifth = body(1), body(2), body(5)
    changed = copy.deepcopy(first)
    changed["channels"][0]["samples"][3] += 0.5
    group = [prepared(database, b) for b in (fifth, first, first, changed, second)]
    outcomes = commit_group(database, group)
    assert [getattr(o, "status", None) for o in outcomes] == [
        "stored", "stored", "duplicate", None, "stored"]
    assert isinstance(outcomes[3], Conflict) and outcomes[3].field == "batch_id"
    assert counts(database) == (3, 9)
    with database.read() as session:
        rows = {b.sequence: (b.late, b.gap_before) for b in session.query(Batch)}
        assert rows == {1: (False, 0), 2: (False, 0), 5: (False, 2)}
        assert session.get(AnalysisWork, "zafira-001").pending_batches == 3
    # a later group sees the committed one: all three are duplicates now
    again = commit_group(database, [prepared(database, b) for b in (second, first, fifth)])
    assert [o.status for o in again] == ["duplicate"] * 3


def test_a_failing_batch_fails_alone(device_token, database):
    """A batch whose chunk violates a foreign key (a node the vehicle does not have) fails;
    the other batches of its group are stored, and nothing of the bad one is."""
    good, bad, other = (prepared(database, body(s)) for s in (1, 2, 3))
    ghost = dataclasses.replace(bad.chunks[0], node_id="ghost")
    bad = dataclasses.replace(bad, chunks=(ghost, *bad.chunks[1:]))
    outcomes = commit_group(database, [good, bad, other])
    assert [o.status for o in (outcomes[0], outcomes[2])] == ["stored", "stored"]
    assert isinstance(outcomes[1], IntegrityError)
    assert counts(database) == (2, 6)


def test_database_locked_fails_the_whole_group_and_keeps_nothing(device_token, database_url):
    impatient = Database.from_url(database_url, lock_timeout_s=0.3)
    group = [prepared(impatient, body(s)) for s in (1, 2, 3)]
    with write_lock_held(database_url):
        outcomes = commit_group(impatient, group)
    assert all(isinstance(o, Unavailable) for o in outcomes)
    assert counts(impatient) == (0, 0)
    assert [o.status for o in commit_group(impatient, group)] == ["stored"] * 3
    impatient.dispose()


def test_concurrent_uploads_answer_each_and_store_once(client, device_token, database):
    """Eight uploads at once through the app's writer: three batches sent twice each, one
    of them also with other content under its batch_id. Each batch_id is stored once
    (201), its copies with the stored content are 200 and the others 409."""
    batches = [body(s) for s in (1, 2, 3)]
    changed = copy.deepcopy(batches[0])
    changed["channels"][1]["samples"][0] += 0.25
    sent = [b for b in batches for _ in range(2)] + [changed, changed]
    headers = {"Authorization": f"Bearer {device_token}"}

    async def upload_all() -> list[httpx.Response]:
        transport = httpx.ASGITransport(app=client.app)
        async with httpx.AsyncClient(transport=transport, base_url="http://test") as http:
            return await asyncio.gather(*(http.post("/api/v1/ingest/batches", json=b,
                                                    headers=headers) for b in sent))

    statuses = [r.status_code for r in asyncio.run(upload_all())]
    assert counts(database) == (3, 9)
    with database.read() as session:
        stored = session.execute(select(Chunk.samples).where(
            Chunk.batch_id == uuid.UUID(batches[0]["batch_id"]), Chunk.node_id == "dtps-fl")
        ).scalar_one()
    kept_first = np.frombuffer(stored, "<f4")[0] == np.float32(
        batches[0]["channels"][1]["samples"][0])
    by_content = {"original": statuses[0:2], "changed": statuses[6:8]}
    winner, loser = ("original", "changed") if kept_first else ("changed", "original")
    assert sorted(by_content[winner]) == [200, 201] and by_content[loser] == [409, 409]
    assert sorted(statuses[2:6]) == [200, 200, 201, 201]



def test_a_group_costs_a_few_statements_whatever_its_size(client, device_token, database,
                                                          monkeypatch):
    """Round trips to PostgreSQL are the cost of a group: its statements (insert, stored
    fingerprints if a duplicate, work upsert, overlap read, sequence read, sequence records,
    chunks) are per group, not per batch, vehicle or gateway; each gateway's gaps and late
    batches (a sequence stored before, under another batch_id, too) and each vehicle's pending
    batches come out as if stored one by one; and the batch rows, whose locks come first, go in
    batch_id order (one global lock order for concurrent groups)."""
    register(client, {**ZAFIRA, "vehicle_id": "zafira-002"})
    executed: list[str] = []
    inserted_orders: list[list[uuid.UUID]] = []
    insert_batches = repository.insert_batches

    def count(_conn, _cursor, statement, *_args):
        executed.append(statement)

    def recording_insert(session, rows):
        inserted_orders.append([row["batch_id"] for row in rows])
        return insert_batches(session, rows)

    def batch(vehicle: str, gateway: str, sequence: int, resent: int = 0) -> dict:
        """Another gateway of the vehicle, or a sequence resent, carries other seconds (the
        same node for the same seconds twice is a 409)."""
        seconds = sequence + 10 * resent + 20 * (gateway == "gw-b")
        return {**body(seconds), "vehicle_id": vehicle, "gateway_id": gateway,
                "sequence": sequence,
                "batch_id": str(uuid.uuid5(uuid.NAMESPACE_URL,
                                           f"{vehicle}/{gateway}/{sequence}/{resent}"))}

    groups = [[("zafira-001", "gw-a", s) for s in (1, 2)],
              [("zafira-001", "gw-a", s) for s in (4, 5, 7, 9, 10)]      # gaps after 2, 5, 7
              + [("zafira-001", "gw-a", 2)]                               # a duplicate
              + [("zafira-001", "gw-b", s) for s in (1, 3)]               # another gateway
              + [("zafira-002", "gw-a", s) for s in (6, 2, 3)],           # in sequence order
              [("zafira-001", "gw-a", 8), ("zafira-001", "gw-a", 10, 1)]]  # late; 10 again
    monkeypatch.setattr(repository, "insert_batches", recording_insert)
    event.listen(database.engine, "before_cursor_execute", count)
    try:
        seen = set()
        for group in groups:
            executed.clear()
            outcomes = commit_group(database, [prepared(database, batch(*b)) for b in group])
            assert [o.status for o in outcomes] == [
                "duplicate" if b in seen else "stored" for b in group]
            seen |= set(group)
            assert len([s for s in executed if not s.startswith(("BEGIN", "SELECT node"))]) <= 7
    finally:
        event.remove(database.engine, "before_cursor_execute", count)
    assert all(order == sorted(order) and len(order) > 1 for order in inserted_orders)
    with database.read() as session:
        rows = {(b.vehicle_id[-1], b.gateway_id[-1], b.sequence, b.late, b.gap_before)
                for b in session.query(Batch)}
        pending = {w.vehicle_id: w.pending_batches for w in session.query(AnalysisWork)}
    assert {r for r in rows if r[3:] != (False, 0)} == {
        ("1", "a", 4, False, 1), ("1", "a", 7, False, 1), ("1", "a", 9, False, 1),
        ("1", "b", 3, False, 1), ("2", "a", 6, False, 2),
        ("1", "a", 8, True, 0), ("1", "a", 10, True, 0)}
    assert pending == {"zafira-001": 11, "zafira-002": 3}
