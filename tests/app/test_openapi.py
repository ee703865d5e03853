"""The OpenAPI schema documents the contract: bodies, answers, errors, bearer auth."""

from __future__ import annotations

import uuid

import pytest
from fastapi.testclient import TestClient
from ingest_helpers import ADMIN_TOKEN

from app.core.config import Settings
from app.ingest.schemas import BatchIn
from app.main import create_app


def test_openapi_documents_upload_and_errors(tmp_path):
    app = create_app(Settings(database_url=f"sqlite:///{tmp_path / 'x.db'}"))
    schema = TestClient(app).get("/openapi.json").json()
    upload = schema["paths"]["/api/v1/ingest/batches"]["post"]
    assert (upload["requestBody"]["content"]["application/json"]["schema"]["$ref"]
            == "#/components/schemas/BatchIn")
    assert set(upload["responses"]) == {"200", "201", "401", "403", "409", "413", "415", "422",
                                        "429", "503"}  # a slow upload body is 503: retried
    for status in ("409", "413", "422", "503"):
        ref = upload["responses"][status]["content"]["application/json"]["schema"]["$ref"]
        assert ref == "#/components/schemas/ErrorBody"
    assert "Retry-After" in upload["responses"]["503"]["headers"]
    assert upload["security"] == [{"HTTPBearer": []}]
    assert schema["components"]["securitySchemes"]["HTTPBearer"]["scheme"] == "bearer"
    components = schema["components"]["schemas"]
    assert set(components["BatchIn"]["required"]) == set(BatchIn.model_json_schema()["required"])
    assert components["ChannelIn"]["properties"]["samples"]["items"] == {"type": "number"}
    assert "HTTPValidationError" not in components  # every 422 is the contract's ErrorBody
    register = schema["paths"]["/api/v1/vehicles"]["post"]
    assert register["requestBody"]["content"]["application/json"]["schema"]["$ref"].endswith(
        "/VehicleIn")


def _body_operations(schema: dict) -> list[tuple[str, str, dict]]:
    return [(method, path.replace("{fault_id}", str(uuid.uuid4())), operation)
            for path, operations in schema["paths"].items()
            for method, operation in operations.items() if "requestBody" in operation]


@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_every_answer_to_a_bad_body_is_documented_with_the_routes_limit(client, device_token):
    """On every operation with a body: the limit is documented (``x-max-body-bytes``, in the
    description too), and what the real app answers to no credential, a malformed body, a
    wrong media type, an unknown encoding and a declared length over the limit is among the
    operation's documented statuses (413 for the last). A malformed fault-action body once
    answered an undocumented 400, a re-analysis one an undocumented 415."""
    schema = client.get("/openapi.json").json()
    operations = _body_operations(schema)
    assert len(operations) >= 5
    for method, path, operation in operations:
        limit = operation["requestBody"]["x-max-body-bytes"]
        assert f"at most {limit} bytes" in operation["requestBody"]["description"]
        documented = {int(status) for status in operation["responses"]}
        slow_body = 503 if path.startswith("/api/v1/ingest") else 408  # a gateway retries 503
        assert {401, 403, slow_body, 413, 415, 422, 503} <= documented, path
        token = device_token if path.startswith("/api/v1/ingest") else ADMIN_TOKEN
        credential = {"Authorization": f"Bearer {token}"}
        json_type = {"Content-Type": "application/json"}
        for headers, content in [
            ({}, b"{}"),
            ({**credential, **json_type}, b'{"note": '),
            ({**credential, **json_type}, b"\xff\xfe not json"),
            ({**credential, "Content-Type": "text/plain"}, b"{}"),
            ({**credential, **json_type, "Content-Encoding": "br"}, b"{}"),
        ]:
            response = client.request(method, path, content=content, headers=headers)
            assert response.status_code in documented, (path, headers, response.text)
            assert response.status_code < 500
        over = {**credential, **json_type, "Content-Length": str(limit + 1)}
        response = client.request(method, path, content=b"x" * (limit + 1), headers=over)
        assert response.status_code == 413, (path, response.text)


def test_openapi_describes_the_whole_api_and_docs_need_no_cdn(tmp_path):
    """Every operation is under a tag that says what it is for, every described tag has
    operations (ingestion is one of nine), and /docs and /redoc reference only this host (the
    bundles installed with the package)."""
    app = create_app(Settings(database_url=f"sqlite:///{tmp_path / 'x.db'}"))
    client = TestClient(app)
    schema = client.get("/openapi.json").json()
    described = {t["name"] for t in schema["tags"] if t["description"]}
    used = {tag for ops in schema["paths"].values() for op in ops.values() for tag in op["tags"]}
    assert used == described and len(used) >= 9
    assert "ingestion" in schema["info"]["summary"] and "export" in schema["info"]["summary"]
    for page in ("/docs", "/redoc"):
        html = client.get(page)
        assert html.status_code == 200
        assert "cdn." not in html.text and "https://" not in html.text, page
        assert html.headers["content-security-policy"].startswith("default-src 'self'")
    for asset in ("swagger-ui-bundle.js", "swagger-ui.css", "redoc.standalone.js"):
        assert client.get(f"/docs/assets/{asset}").status_code == 200
