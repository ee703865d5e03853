"""The one mapping from errors to the contract's error body.

``{"error": {"code", "message", "field"?}}`` with the status of the
:class:`~app.core.errors.RidewatchError` subclass; 429 and 503 carry
``Retry-After``. FastAPI's own request validation errors become 422 with the
field as a JSON path (``nodes[0].sensor``); a body that is not JSON is 415.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import DataError
from starlette.exceptions import HTTPException as StarletteHTTPException

from app.core.db import UNAVAILABLE_ERRORS
from app.core.errors import InvalidInput, RidewatchError, Unavailable, UnsupportedMediaType
from app.schemas import ErrorBody

_STATUS_CODES = {401: "unauthorized", 403: "forbidden", 404: "not_found",
                 405: "method_not_allowed", 408: "request_timeout", 413: "payload_too_large",
                 415: "unsupported_media_type"}

#: OpenAPI ``responses`` entries for the error statuses a route can answer.
ERROR_DESCRIPTIONS = {
    401: "Missing or unknown token.",
    403: "A valid token without the right to this action.",
    404: "No such resource.",
    408: "The body did not arrive within the body timeout.",
    409: "Exists with different content.",
    413: "Body over the limit, compressed or not.",
    415: "Not JSON, or an encoding other than gzip/identity.",
    422: "Invalid input; `field` names where.",
    429: "Too many requests from this caller; see Retry-After.",
    503: "Database unavailable; see Retry-After.",
}
_RETRY_AFTER = {"Retry-After": {"description": "Seconds to wait before retrying.",
                                "schema": {"type": "integer"}}}


def error_responses(*statuses: int) -> dict[int, dict[str, Any]]:
    return {s: {"model": ErrorBody, "description": ERROR_DESCRIPTIONS[s],
                **({"headers": _RETRY_AFTER} if s in (429, 503) else {})} for s in statuses}


def json_path(loc: Sequence[str | int]) -> str:
    """A pydantic location as a JSON path: ('channels', 1, 'samples', 407) ->
    channels[1].samples[407]."""
    path = ""
    for part in loc:
        path += f"[{part}]" if isinstance(part, int) else (f".{part}" if path else str(part))
    return path


def invalid_input(errors: Sequence[dict[str, Any]]) -> RidewatchError:
    """The first of pydantic's errors as ours; the sample validator puts the index in ``ctx``."""
    error = errors[0]
    if error["type"] == "json_invalid":
        return UnsupportedMediaType(f"body is not valid JSON: {error['msg']}")
    loc = list(error["loc"])
    if loc[:1] == ["body"]:
        loc = loc[1:]
    index = (error.get("ctx") or {}).get("index")
    if index is not None:
        loc.append(index)
    field = json_path(loc)
    more = f" (and {len(errors) - 1} more)" if len(errors) > 1 else ""
    return InvalidInput(f"{field or 'body'}: {error['msg']}{more}", field=field or None)


def error_response(exc: RidewatchError, retry_after_s: int | None = None) -> JSONResponse:
    return _body(exc.status_code, exc.code, exc.message, exc.field,
                 exc.retry_after_s or retry_after_s)


def _body(status: int, code: str, message: str, field: str | None = None,
          retry_after_s: int | None = None) -> JSONResponse:
    detail: dict[str, Any] = {"code": code, "message": message}
    if field is not None:
        detail["field"] = field
    headers = ({"Retry-After": str(retry_after_s)}
               if status in (429, 503) and retry_after_s else None)
    return JSONResponse({"error": detail}, status_code=status, headers=headers)


def install_error_handlers(app: FastAPI, retry_after_s: int) -> None:
    """Register the mapping on ``app``. Each answer notes its code in the request's state
    (:data:`ERROR_CODE_STATE`), where the request middleware reads it for the metrics."""

    @app.exception_handler(RidewatchError)
    async def _ours(request: Request, exc: RidewatchError) -> JSONResponse:
        return _noted(request, exc, retry_after_s)

    @app.exception_handler(RequestValidationError)
    async def _request_validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        return _noted(request, invalid_input(exc.errors()))

    for error_type in UNAVAILABLE_ERRORS:
        @app.exception_handler(error_type)
        async def _unavailable(request: Request, exc: Exception) -> JSONResponse:
            return _noted(request, Unavailable(f"database unavailable: {type(exc).__name__}"),
                          retry_after_s)

    @app.exception_handler(DataError)
    async def _unstorable(request: Request, exc: DataError) -> JSONResponse:
        """A value the database refuses (PostgreSQL: a NUL character in a string) is bad input."""
        reason = str(exc.orig).strip().splitlines()[0] if exc.orig else type(exc).__name__
        return _noted(request, InvalidInput(f"a value the database cannot store: {reason}"))

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = _STATUS_CODES.get(exc.status_code, "http_error")
        setattr(request.state, ERROR_CODE_STATE, code)
        return _body(exc.status_code, code, str(exc.detail))


#: The request-state attribute that holds the code of the error body answered.
ERROR_CODE_STATE = "error_code"


def _noted(request: Request, exc: RidewatchError, retry_after_s: int | None = None
           ) -> JSONResponse:
    setattr(request.state, ERROR_CODE_STATE, exc.code)
    return error_response(exc, retry_after_s)
