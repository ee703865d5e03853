"""The OpenAPI schema documents the contract: bodies, answers, errors, bearer auth."""

from __future__ import annotations

from fastapi.testclient import TestClient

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
                                        "429", "503"}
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
