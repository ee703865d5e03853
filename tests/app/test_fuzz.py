"""API fuzzing with schemathesis against the service's own OpenAPI schema, on SQLite and
PostgreSQL: every operation, with valid and with invalid input (malformed bodies, wrong types,
out-of-range parameters), with an admin key, a device token and no credential; no answer is a
5xx, and every answer conforms to the documented status codes, content type, headers and
response schema."""

from __future__ import annotations

import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from hypothesis.errors import Unsatisfiable
from ingest_helpers import ADMIN, ZAFIRA, make_batch, post_batch, register
from schemathesis import GenerationMode
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (
    content_type_conformance,
    response_headers_conformance,
    response_schema_conformance,
    status_code_conformance,
)

MAX_EXAMPLES = 20
CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance,
          response_headers_conformance, response_schema_conformance]


@pytest.fixture
def credentials(client) -> dict[str, dict]:
    """A registered vehicle with one stored batch; the credentials to fuzz with."""
    token = register(client, ZAFIRA)
    assert post_batch(client, token, make_batch()).status_code == 201
    return {"admin": ADMIN, "device": {"Authorization": f"Bearer {token}"}, "none": {}}


@pytest.mark.slow
@pytest.mark.parametrize("mode", list(GenerationMode), ids=lambda m: m.value)
def test_every_operation_answers_as_documented(client, credentials, mode):
    """(schemathesis' pytest plugin does not load under this pytest: its strategies are driven
    by hypothesis directly, one bounded run per operation.) An operation without input to
    get wrong (``/livez``) has no negative case: hypothesis reports it unsatisfiable."""
    schema = schemathesis.openapi.from_asgi("/openapi.json", client.app)
    operations = [result.ok() for result in schema.get_all_operations()]
    assert len(operations) >= 15
    negated = 0
    for operation in operations:
        @given(case=operation.as_strategy(generation_mode=mode))
        @settings(max_examples=MAX_EXAMPLES, deadline=None, derandomize=True, database=None,
                  suppress_health_check=list(HealthCheck))
        def answers_as_documented(case):
            for headers in credentials.values():
                case.call_and_validate(headers=headers, checks=CHECKS)

        try:
            answers_as_documented()
        except Unsatisfiable:
            assert mode is GenerationMode.NEGATIVE and not operation.body.items, operation.label
            continue
        negated += 1
    assert negated >= 12
