"""Property tests (hypothesis): unit conversions invert, chunks decode to what was sent, and any
interleaving and duplication of the same batches stores each exactly once (SQLite, PostgreSQL)."""

from __future__ import annotations

import collections
import datetime as dt
import itertools
import uuid

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from ingest_helpers import FIRST_STARTED_AT, make_batch
from sqlalchemy import func, select

from app.ingest import repository, service
from app.ingest.repository import SAMPLE_DTYPE
from app.ingest.schemas import BatchIn
from app.ingest.units import ACCEPTED_UNITS, CHARGE_UNIT, STORED_UNIT, factor_to_stored
from app.ingest.writer import commit_group
from app.models import Batch, Chunk
from model.parameters import G_MS2

Node = collections.namedtuple("Node", "node_id sensor position sensitivity")
#: Examples of the interleaving test, each given data times of its own (stored once per node).
_EXAMPLES = itertools.count()
FEW = settings(max_examples=15, deadline=None, database=None,
               suppress_health_check=[HealthCheck.function_scoped_fixture])
sensitivities = st.floats(0.1, 100.0)


@given(st.sampled_from(sorted(ACCEPTED_UNITS)).flatmap(
    lambda sensor: st.tuples(st.just(sensor), st.sampled_from(ACCEPTED_UNITS[sensor]),
                             st.sampled_from(ACCEPTED_UNITS[sensor]))),
       sensitivities, st.floats(-50.0, 50.0))
@settings(max_examples=100, deadline=None, database=None)
def test_unit_conversions_invert(units, sensitivity, value):
    """x in unit A -> stored -> unit B -> stored -> unit A is x again, and each factor is the
    physical one: 1 g = G_MS2 m/s^2, 1 bar = 100 kPa, 1 m/s = 3.6 km/h, a = q / S
    (S in pC/(m/s^2)), p = 100 kPa * q / S (S in pC per 0.1 MPa); the stored unit's is 1."""
    sensor, unit_a, unit_b = units
    to_stored_a = factor_to_stored(sensor, unit_a, sensitivity)
    to_stored_b = factor_to_stored(sensor, unit_b, sensitivity)
    in_b = value * to_stored_a / to_stored_b
    assert np.isclose(in_b * to_stored_b / to_stored_a, value, rtol=1e-12, atol=1e-12)
    physical = {STORED_UNIT[sensor]: 1.0, "g": G_MS2, "bar": 100.0, "m/s": 3.6,
                CHARGE_UNIT: (1.0 if sensor == "accelerometer" else 100.0) / sensitivity}
    assert np.isclose(to_stored_a, physical[unit_a], rtol=1e-12)


@given(arrays(np.float64, st.integers(500, 2000), elements=st.floats(-100.0, 100.0)),
       st.sampled_from(["m/s2", "g", "pC"]), sensitivities)
@settings(max_examples=30, deadline=None, database=None)
def test_chunks_decode_to_the_converted_samples(samples, unit, sensitivity):
    """Encode (prepare -> chunk row bytes) then decode (np.frombuffer, as read_channel does)
    gives float32 of the samples times the unit's factor."""
    body = make_batch()
    body["channels"] = [{"node_id": "vib-fl", "sensor": "accelerometer",
                         "position": "front_left", "sample_rate_hz": 1000.0, "unit": unit,
                         "samples": samples.tolist()}]
    nodes = {"vib-fl": Node("vib-fl", "accelerometer", "front_left", sensitivity)}
    prepared = service.prepare(BatchIn.model_validate(body), nodes, service.ANY_DATA_TIME)
    decoded = np.frombuffer(service._chunk_row(prepared, prepared.chunks[0])["samples"],
                            dtype=SAMPLE_DTYPE)
    expected = (samples * factor_to_stored("accelerometer", unit, sensitivity)).astype(np.float32)
    np.testing.assert_array_equal(decoded, expected)


@given(st.lists(st.lists(st.integers(0, 4), min_size=1, max_size=6), min_size=1, max_size=5))
@FEW
def test_any_interleaving_and_duplication_stores_each_batch_once(device_token, database, groups):
    """Groups of uploads (each group one transaction, as the writer commits them) naming five
    batches in any order, any number of times: each batch is answered `stored` exactly once,
    `duplicate` every other time, and the database holds it once with all its chunks."""
    run = uuid.uuid4().int >> 72  # fresh batch ids per example, and fresh data times
    first = FIRST_STARTED_AT + dt.timedelta(minutes=next(_EXAMPLES))
    bodies = []
    for i in range(5):
        body = make_batch(sequence=run * 10 + i, seed=i,
                          started_at=(first + dt.timedelta(seconds=i)).isoformat())
        body["batch_id"] = str(uuid.UUID(int=(run << 8) + i))
        bodies.append(BatchIn.model_validate(body))
    with database.read() as session:
        nodes = repository.nodes_by_id(session, "zafira-001")
    outcomes = collections.defaultdict(list)
    for group in groups:
        results = commit_group(database, [service.prepare(bodies[i], nodes, service.ANY_DATA_TIME)
                                             for i in group])
        for i, result in zip(group, results):
            outcomes[i].append(result.status)
    for statuses in outcomes.values():
        assert statuses[0] == "stored" and set(statuses[1:]) <= {"duplicate"}, statuses
    ids = [b.batch_id for i, b in enumerate(bodies) if i in outcomes]
    with database.read() as session:
        assert session.scalar(select(func.count()).select_from(Batch)
                              .where(Batch.batch_id.in_(ids))) == len(ids)
        assert session.scalar(select(func.count()).select_from(Chunk)
                              .where(Chunk.batch_id.in_(ids))) == 3 * len(ids)
