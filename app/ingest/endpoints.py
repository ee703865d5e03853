"""POST /api/v1/ingest/batches (device token).

The route reads the body (async, within the limit), then parses, validates
and stores it in one worker-thread call: one hop off the event loop per
upload, the transaction committed before the answer is written.
"""

from __future__ import annotations

from fastapi import APIRouter, Request, Response
from fastapi.concurrency import run_in_threadpool
from pydantic import ValidationError

from app.api.body import parse_json, read_body
from app.api.deps import DatabaseDep, Device, SettingsDep
from app.api.errors import error_responses, invalid_input
from app.auth.service import Principal
from app.core.db import Database
from app.ingest import service
from app.ingest.schemas import BatchDuplicate, BatchIn, BatchStored

router = APIRouter(prefix="/api/v1/ingest", tags=["ingest"])

#: The request body, documented from the model (it is read and parsed by the route itself).
BATCH_REQUEST_BODY = {"requestBody": {
    "required": True,
    "content": {"application/json": {"schema": {"$ref": "#/components/schemas/BatchIn"}}},
    "description": "Optionally `Content-Encoding: gzip`; at most 8 MiB, compressed or not.",
}}


def _parse_and_store(database: Database, device: Principal, body: bytes) -> service.IngestResult:
    try:
        batch = BatchIn.model_validate(parse_json(body))
    except ValidationError as exc:
        raise invalid_input(exc.errors()) from None
    with database.write() as session:
        return service.ingest(session, device, batch)


@router.post(
    "/batches", status_code=201, response_model=BatchStored | BatchDuplicate,
    summary="Upload a batch of samples",
    responses={201: {"model": BatchStored, "description": "Stored (committed)."},
               200: {"model": BatchDuplicate, "description": "Already stored, same content."},
               **error_responses(401, 403, 409, 413, 415, 422, 429, 503)},
    openapi_extra=BATCH_REQUEST_BODY,
)
async def upload_batch(request: Request, device: Device, database: DatabaseDep,
                       settings: SettingsDep, response: Response
                       ) -> BatchStored | BatchDuplicate:
    """Store a batch once; a retry with the same `batch_id` and content is a duplicate."""
    body = await read_body(request, settings.max_body_bytes)
    result = await run_in_threadpool(_parse_and_store, database, device, body)
    if result.status == "duplicate":
        response.status_code = 200
        return BatchDuplicate(batch_id=result.batch_id)
    return BatchStored(batch_id=result.batch_id, samples=result.samples)
