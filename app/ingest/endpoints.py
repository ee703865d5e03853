"""POST /api/v1/ingest/batches (device token).

One worker-thread hop authenticates the device and reads its vehicle's nodes;
what it found is cached for :data:`UPLOADER_TTL_S` (:class:`TokenCache`, whose
docstring gives the staleness bound), so a device's next uploads within that
time take no database read, and one read of the auth generation per
``RIDEWATCH_CREDENTIAL_CHECK_INTERVAL_S`` (per process, not per device) drops
the cache when a right was withdrawn. The role and upload rate are checked on every
upload (as :func:`app.api.deps.device`). The body is read only then
(async, within the limit and the body timeout; gzip inflated in a worker
thread), parsed, validated and prepared on the event loop
(CPU only, no I/O), then handed to the process's :class:`BatchWriter`, which
commits it together with the batches of concurrent uploads; the answer is
written after that commit.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import orjson
from fastapi import APIRouter, Depends, Request, Response
from fastapi.concurrency import run_in_threadpool
from fastapi.security import HTTPAuthorizationCredentials
from pydantic import ValidationError
from sqlalchemy import Row
from starlette.datastructures import State

from app.api.body import read_body, request_body
from app.api.deps import bearer, device, get_database, get_settings
from app.api.errors import error_responses, invalid_input
from app.auth.service import Principal, TokenCache, authenticate, read_generation, require_role
from app.core.config import CONTRACT_MAX_BODY_BYTES
from app.core.errors import RequestTimeout, Unavailable
from app.ingest import repository, service
from app.ingest.parsing import parse_batch
from app.ingest.schemas import BatchDuplicate, BatchIn, BatchStored
from app.ingest.writer import BatchWriter
from app.models import utcnow

router = APIRouter(prefix="/api/v1/ingest", tags=["ingest"])
#: How long an uploader's credential and nodes are reused without a database read, s.
UPLOADER_TTL_S = 5.0



@dataclass(frozen=True)
class Uploader:
    """An authenticated device within its upload rate, and its vehicle's nodes by id."""

    device: Principal
    nodes: dict[str, Row]


def _look_up(request: Request, token: str | None) -> tuple[int, Uploader]:
    """The auth generation (read first) and the uploader, in one read transaction."""
    with get_database(request).read() as session:
        generation = read_generation(session)
        caller = require_role(authenticate(session, token, request.app.state.admin_token_hash),
                              "device")
        return generation, Uploader(caller, repository.nodes_by_id(session, caller.vehicle_id))


def _generation(request: Request) -> int:
    with get_database(request).read() as session:
        return read_generation(session)


async def uploader(request: Request,
                   credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
                   ) -> Uploader:
    token = credentials.credentials if credentials else None
    cache = uploader_cache(request.app.state)
    if cache.check_due():
        started_s = cache.clock()
        cache.observe(await run_in_threadpool(_generation, request), started_s)
    found = cache.get(token) if token else None
    if found is None:
        generation, found = await run_in_threadpool(_look_up, request, token)
        cache.put(token, found, generation)
    device(request, found.device)
    return found


def _other_vehicle_error(request: Request, caller: Principal, batch: BatchIn) -> Exception:
    with get_database(request).read() as session:
        return service.other_vehicle_error(session, caller, batch)


def uploader_cache(state: State) -> TokenCache[Uploader]:
    """The app's cache of uploaders, created on the first upload (on the event loop: no race)."""
    cache = getattr(state, "uploader_cache", None)
    if cache is None:
        cache = state.uploader_cache = TokenCache(
            UPLOADER_TTL_S, check_interval_s=state.settings.credential_check_interval_s)
    return cache


def batch_writer(state: State) -> BatchWriter:
    """The app's writer, created on the first upload (on the event loop: no race)."""
    writer = getattr(state, "batch_writer", None)
    if writer is None:
        writer = state.batch_writer = BatchWriter(state.database)
    return writer


@router.post(
    "/batches", status_code=201, response_model=BatchStored | BatchDuplicate,
    summary="Upload a batch of samples",
    responses={201: {"model": BatchStored, "description": "Stored (committed)."},
               200: {"model": BatchDuplicate, "description": "Already stored, same content."},
               **error_responses(401, 403, 409, 413, 415, 422, 429, 503)},
    openapi_extra=request_body(BatchIn, CONTRACT_MAX_BODY_BYTES,
                               note="The limit is RIDEWATCH_MAX_BODY_BYTES (the contract's "
                                    "8 MiB by default). A body slower than "
                                    "RIDEWATCH_BODY_TIMEOUT_S is 503 with Retry-After (the "
                                    "gateway retries it), not 408. "),
)
async def upload_batch(request: Request, caller: Annotated[Uploader, Depends(uploader)]
                       ) -> Response:
    """Store a batch once; a retry with the same `batch_id` and content is a duplicate."""
    settings = get_settings(request)
    try:
        body = await read_body(request, settings.max_body_bytes)
    except RequestTimeout as exc:  # a gateway drops a batch on a 4xx other than 429, retries 503
        raise Unavailable(exc.message, retry_after_s=settings.retry_after_s) from None
    try:
        batch = BatchIn.model_validate(parse_batch(body))
    except ValidationError as exc:
        raise invalid_input(exc.errors()) from None
    if batch.vehicle_id != caller.device.vehicle_id:
        raise await run_in_threadpool(_other_vehicle_error, request, caller.device, batch)
    window = service.DataTimeWindow.around(utcnow(), settings.max_clock_ahead_s,
                                           settings.max_data_age_days)
    result = await batch_writer(request.app.state).store(service.prepare(batch, caller.nodes,
                                                                         window))
    if result.status == "duplicate":
        answer, status = {"batch_id": str(result.batch_id), "status": "duplicate"}, 200
    else:
        answer = {"batch_id": str(result.batch_id), "status": "stored", "samples": result.samples}
        status = 201
    return Response(orjson.dumps(answer), status_code=status, media_type="application/json")
