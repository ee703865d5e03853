"""Reading a request body: after the caller is let in, within a size limit and a time limit.

FastAPI reads a declared body parameter before it runs the route's dependencies, so any
caller, credential or not, could make the service read and parse a body of any size. Routes
here read their bodies themselves instead: :func:`json_body` is a dependency that runs only
after the route's credential dependency has passed, and every body goes through
:func:`read_body`, with a limit per route (:func:`request_body` documents it in OpenAPI as
``x-max-body-bytes``):

* a declared ``Content-Length`` over the limit is 413 before a byte of the body is read;
* a body without one (chunked) is read as a stream and refused as soon as it passes the limit;
* the whole body must arrive within ``RIDEWATCH_BODY_TIMEOUT_S`` (else 408), so a client
  that stops half-way through its body does not hold its connection for ever;
* gzip is inflated in a worker thread (the event loop keeps serving), with the output capped
  at limit + 1 bytes (a gzip bomb costs at most the limit in memory), at most
  :data:`MAX_GZIP_MEMBERS` members, and within the same deadline.

Inflation costs time linear in the input: the inflater is fed :data:`INFLATE_INPUT_BYTES` at
a time, so what zlib copies for each member's leftover input (``unused_data``) is at most that
much, not the rest of the body (which made a body of empty members cost its size squared).

JSON is parsed with orjson (several times faster than the standard library on arrays of
numbers, the bulk of an upload). orjson refuses the non-JSON literals ``NaN`` and
``Infinity``; such a body is parsed again with the standard library so that the sample checks
can name the offending sample (422) rather than refusing the whole body as not JSON (415).
"""

from __future__ import annotations

import json
import time
import zlib
from collections.abc import Callable
from typing import Any, TypeVar

import anyio
import orjson
from fastapi import Depends, Request
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ValidationError
from starlette.datastructures import Headers

from app.api.errors import invalid_input
from app.auth.service import Principal
from app.core.errors import PayloadTooLarge, RequestTimeout, UnsupportedMediaType

ENCODINGS = ("identity", "gzip")
JSON = "application/json"
FORM = "application/x-www-form-urlencoded"
#: Most gzip members one body may hold (a gateway sends one; concatenated files a few).
MAX_GZIP_MEMBERS = 64
#: Compressed input handed to zlib at a time: bounds the copy of each member's leftover input.
INFLATE_INPUT_BYTES = 16 * 1024
_GZIP_WBITS = 16 + zlib.MAX_WBITS
#: Models of the bodies documented by :func:`request_body`, for the OpenAPI components.
DOCUMENTED_MODELS: dict[str, type[BaseModel]] = {}
M = TypeVar("M", bound=BaseModel)


def has_body(headers: Headers) -> bool:
    """Whether a request with ``headers`` carries a body (a non-zero Content-Length, or
    chunked)."""
    return headers.get("content-length", "0").strip() not in ("", "0") or \
        "transfer-encoding" in headers


async def read_body(request: Request, limit_bytes: int, media_type: str = JSON) -> bytes:
    """The decoded body, refusing other media types and encodings, and bodies over
    ``limit_bytes`` (as sent or inflated) or slower than the settings' body timeout."""
    encoding = request.headers.get("content-encoding", "identity").strip().lower() or "identity"
    if encoding not in ENCODINGS:
        raise UnsupportedMediaType(f"Content-Encoding {encoding!r} is not supported; "
                                   f"use {' or '.join(ENCODINGS)}")
    sent_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if sent_type != media_type:
        raise UnsupportedMediaType(f"Content-Type must be {media_type}, not "
                                   f"{sent_type or 'missing'!r}")
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > limit_bytes:
        raise PayloadTooLarge(_too_large("body", int(declared), limit_bytes))
    timeout_s = request.app.state.settings.body_timeout_s
    deadline = time.monotonic() + timeout_s
    pieces, size = [], 0
    try:
        with anyio.fail_after(timeout_s):
            async for piece in request.stream():
                size += len(piece)
                if size > limit_bytes:
                    raise PayloadTooLarge(_too_large("body", size, limit_bytes))
                pieces.append(piece)
    except TimeoutError:
        raise RequestTimeout(f"the body did not arrive within {timeout_s:g} s "
                             f"({size} bytes received)") from None
    body = b"".join(pieces)
    if encoding == "gzip":
        return await run_in_threadpool(gunzip_limited, body, limit_bytes, deadline=deadline)
    return body


def gunzip_limited(data: bytes, limit_bytes: int, *, max_members: int = MAX_GZIP_MEMBERS,
                   deadline: float | None = None) -> bytes:
    """Inflate gzip ``data`` (at most ``max_members`` members), refusing output over
    ``limit_bytes`` and work past ``deadline`` (a :func:`time.monotonic` value)."""
    view, offset = memoryview(data), 0
    pieces, size, members = [], 0, 1
    inflater, pending = zlib.decompressobj(_GZIP_WBITS), b""
    try:
        while pending or offset < len(data):
            if deadline is not None and time.monotonic() > deadline:
                raise RequestTimeout("the gzip body was not inflated within the body timeout")
            if not pending:
                pending, offset = view[offset:offset + INFLATE_INPUT_BYTES], \
                    offset + INFLATE_INPUT_BYTES
            piece = inflater.decompress(pending, limit_bytes + 1 - size)
            size += len(piece)
            if size > limit_bytes:
                raise PayloadTooLarge(_too_large("decompressed body", size, limit_bytes))
            pieces.append(piece)
            if not inflater.eof:
                pending = inflater.unconsumed_tail
            elif inflater.unused_data or offset < len(data):
                members += 1
                if members > max_members:
                    raise PayloadTooLarge(f"gzip body has more than {max_members} members")
                pending, inflater = inflater.unused_data, zlib.decompressobj(_GZIP_WBITS)
            else:
                return b"".join(pieces)
    except zlib.error as exc:
        raise UnsupportedMediaType(f"body is not valid gzip: {exc}") from exc
    raise UnsupportedMediaType("gzip body is truncated")


def parse_json(body: bytes) -> Any:
    """The JSON value of ``body``; :class:`UnsupportedMediaType` if it is not JSON."""
    try:
        return orjson.loads(body)
    except orjson.JSONDecodeError as fast_error:
        try:
            return json.loads(body)
        except (ValueError, RecursionError):
            raise UnsupportedMediaType(f"body is not JSON: {fast_error}") from None


def json_body(model: type[M], limit_bytes: int, role: Callable[..., Principal], *,
              required: bool = True) -> Any:
    """A dependency giving the route's JSON body as ``model``, read only once the ``role``
    dependency (:func:`app.api.deps.admin`, ...) has let the caller in; invalid is 422 naming
    the field. An optional body (``required=False``) that is absent gives None."""

    async def read(request: Request, _: Principal = Depends(role)) -> M | None:
        if not required and not has_body(request.headers):
            return None
        try:
            return model.model_validate(parse_json(await read_body(request, limit_bytes)))
        except ValidationError as exc:
            raise invalid_input(exc.errors()) from None

    return Depends(read)


def request_body(model: type[BaseModel], limit_bytes: int, *, required: bool = True,
                 note: str = "") -> dict[str, Any]:
    """The ``openapi_extra`` documenting a body read by :func:`read_body`: its model, that it
    may be gzip, and its limit (also as ``x-max-body-bytes``)."""
    DOCUMENTED_MODELS[model.__name__] = model
    return {"requestBody": {
        "required": required,
        "content": {JSON: {"schema": {"$ref": f"#/components/schemas/{model.__name__}"}}},
        "description": f"{note}Optionally `Content-Encoding: gzip`; at most {limit_bytes} "
                       "bytes, compressed or not (a larger Content-Length is 413 at once).",
        "x-max-body-bytes": limit_bytes,
    }}


def _too_large(what: str, size: int, limit: int) -> str:
    return f"{what} is over the limit of {limit} bytes (at least {size})"
