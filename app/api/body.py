"""Reading a JSON request body within a size limit, gzip or identity.

The limit applies to the body as sent and again after decompression. The
body is read as a stream and refused as soon as it passes the limit; gzip is
inflated incrementally with the output capped at limit + 1 bytes, so a small
compressed body that inflates to gigabytes (a gzip bomb) costs at most the
limit in memory.

JSON is parsed with orjson (several times faster than the standard library
on arrays of numbers, the bulk of an upload). orjson refuses the non-JSON
literals ``NaN`` and ``Infinity``; such a body is parsed again with the
standard library so that the sample checks can name the offending sample
(422) rather than refusing the whole body as not JSON (415).
"""

from __future__ import annotations

import json
import zlib
from typing import Any

import orjson
from fastapi import Request

from app.core.errors import PayloadTooLarge, UnsupportedMediaType

ENCODINGS = ("identity", "gzip")
_GZIP_WBITS = 16 + zlib.MAX_WBITS


async def read_body(request: Request, limit_bytes: int) -> bytes:
    """The decoded body of a JSON request, refusing other media types, encodings and sizes."""
    encoding = request.headers.get("content-encoding", "identity").strip().lower() or "identity"
    if encoding not in ENCODINGS:
        raise UnsupportedMediaType(f"Content-Encoding {encoding!r} is not supported; "
                                   f"use {' or '.join(ENCODINGS)}")
    media_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if media_type != "application/json":
        raise UnsupportedMediaType(f"Content-Type must be application/json, not "
                                   f"{media_type or 'missing'!r}")
    declared = request.headers.get("content-length", "")
    if declared.isdigit() and int(declared) > limit_bytes:
        raise PayloadTooLarge(_too_large("body", int(declared), limit_bytes))
    pieces, size = [], 0
    async for piece in request.stream():
        size += len(piece)
        if size > limit_bytes:
            raise PayloadTooLarge(_too_large("body", size, limit_bytes))
        pieces.append(piece)
    body = b"".join(pieces)
    return gunzip_limited(body, limit_bytes) if encoding == "gzip" else body


def gunzip_limited(data: bytes, limit_bytes: int) -> bytes:
    """Inflate gzip ``data`` (one or more members), refusing output over ``limit_bytes``."""
    pieces, size = [], 0
    inflater = zlib.decompressobj(_GZIP_WBITS)
    try:
        while True:
            piece = inflater.decompress(data, limit_bytes + 1 - size)
            size += len(piece)
            if size > limit_bytes:
                raise PayloadTooLarge(_too_large("decompressed body", size, limit_bytes))
            pieces.append(piece)
            if not inflater.eof:
                if not inflater.unconsumed_tail:
                    raise UnsupportedMediaType("gzip body is truncated")
                data = inflater.unconsumed_tail
            elif inflater.unused_data:
                data, inflater = inflater.unused_data, zlib.decompressobj(_GZIP_WBITS)
            else:
                return b"".join(pieces)
    except zlib.error as exc:
        raise UnsupportedMediaType(f"body is not valid gzip: {exc}") from exc


def parse_json(body: bytes) -> Any:
    """The JSON value of ``body``; :class:`UnsupportedMediaType` if it is not JSON."""
    try:
        return orjson.loads(body)
    except orjson.JSONDecodeError as fast_error:
        try:
            return json.loads(body)
        except (ValueError, RecursionError):
            raise UnsupportedMediaType(f"body is not JSON: {fast_error}") from None


def _too_large(what: str, size: int, limit: int) -> str:
    return f"{what} is over the limit of {limit} bytes (at least {size})"
