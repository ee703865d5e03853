"""The service's one exception family.

Services and repositories raise these; ``app.api.errors`` maps every one of
them, once, to the contract's error body ``{"error": {"code", "message",
"field"?}}`` with the class's HTTP status. ``field`` is a JSON path into the
request body such as ``channels[1].samples[407]``.
"""

from __future__ import annotations


class RidewatchError(Exception):
    """Base of the family: an HTTP status, a stable machine-readable code, a message."""

    status_code = 500
    code = "internal_error"

    def __init__(self, message: str, *, field: str | None = None,
                 retry_after_s: int | None = None):
        super().__init__(message)
        self.message = message
        self.field = field
        self.retry_after_s = retry_after_s


class Unauthorized(RidewatchError):
    """No credential, or one the service does not know (401)."""

    status_code, code = 401, "unauthorized"


class Forbidden(RidewatchError):
    """A valid credential without the right to this action (403)."""

    status_code, code = 403, "forbidden"


class NotFound(RidewatchError):
    status_code, code = 404, "not_found"


class Conflict(RidewatchError):
    """The resource exists with other content (409)."""

    status_code, code = 409, "conflict"


class RequestTimeout(RidewatchError):
    """The request's body did not arrive (or could not be decoded) in time (408)."""

    status_code, code = 408, "request_timeout"


class PayloadTooLarge(RidewatchError):
    status_code, code = 413, "payload_too_large"


class UnsupportedMediaType(RidewatchError):
    """Not JSON, or an encoding other than gzip/identity (415)."""

    status_code, code = 415, "unsupported_media_type"


class InvalidInput(RidewatchError):
    """Anything else invalid; ``field`` names where (422)."""

    status_code, code = 422, "invalid"


class HeadersTooLarge(RidewatchError):
    """A request head (request line and headers) over the server's limit (431)."""

    status_code, code = 431, "headers_too_large"


class RateLimited(RidewatchError):
    status_code, code = 429, "rate_limited"


class Unavailable(RidewatchError):
    """The database is unavailable or locked past the timeout (503)."""

    status_code, code = 503, "unavailable"


class SchemaOutOfDate(RuntimeError):
    """The database schema is not at the migrations' head; the message says what to run."""
