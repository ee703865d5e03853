"""POST /api/v1/ingest/batches (device token)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Request, Response
from pydantic import ValidationError

from app.api.body import parse_json, read_body
from app.api.deps import Device, SettingsDep, WriteSession
from app.api.errors import error_responses, invalid_input
from app.ingest import service
from app.ingest.schemas import BatchDuplicate, BatchIn, BatchStored

router = APIRouter(prefix="/api/v1/ingest", tags=["ingest"])


async def _raw_body(request: Request, settings: SettingsDep) -> bytes:
    return await read_body(request, settings.max_body_bytes)


def _uploaded_batch(body: Annotated[bytes, Depends(_raw_body)]) -> BatchIn:
    try:
        return BatchIn.model_validate(parse_json(body))
    except ValidationError as exc:
        raise invalid_input(exc.errors()) from None


#: The request body, documented from the model (it is read and parsed by the route itself).
BATCH_REQUEST_BODY = {"requestBody": {
    "required": True,
    "content": {"application/json": {"schema": {"$ref": "#/components/schemas/BatchIn"}}},
    "description": "Optionally `Content-Encoding: gzip`; at most 8 MiB, compressed or not.",
}}


@router.post(
    "/batches", status_code=201, response_model=BatchStored | BatchDuplicate,
    summary="Upload a batch of samples",
    responses={201: {"model": BatchStored, "description": "Stored (committed)."},
               200: {"model": BatchDuplicate, "description": "Already stored, same content."},
               **error_responses(401, 403, 409, 413, 415, 422, 429, 503)},
    openapi_extra=BATCH_REQUEST_BODY,
)
def upload_batch(device: Device, batch: Annotated[BatchIn, Depends(_uploaded_batch)],
                 session: WriteSession, response: Response) -> BatchStored | BatchDuplicate:
    """Store a batch once; a retry with the same `batch_id` and content is a duplicate."""
    result = service.ingest(session, device, batch)
    if result.status == "duplicate":
        response.status_code = 200
        return BatchDuplicate(batch_id=result.batch_id)
    return BatchStored(batch_id=result.batch_id, samples=result.samples)
