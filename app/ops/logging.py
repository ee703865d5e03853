"""Structured logs: one JSON object per line, with the request id of the request being served.

:class:`JsonFormatter` renders a record as ``{"ts", "level", "logger", "message",
"request_id"?, ...fields}``; a record's ``extra={"fields": {...}}`` adds keys. The request
id lives in a context variable set by the request middleware (:mod:`app.ops.middleware`), so
every line logged while a request is served carries it. Credentials never reach a log line:
the middleware logs no headers, no query string and no body, and the formatter masks anything
shaped like a bearer token or one of our token prefixes as a second line of defence.
"""

from __future__ import annotations

import contextvars
import datetime as dt
import json
import logging
import logging.config
import re

#: The id of the request being served in this context (None outside a request).
REQUEST_ID: contextvars.ContextVar[str | None] = contextvars.ContextVar("request_id",
                                                                        default=None)
_SECRET = re.compile(r"(?i)(bearer\s+|\brw[dk]_)[A-Za-z0-9._~+/=-]+")


def redact(text: str) -> str:
    """``text`` with bearer credentials and ``rwd_``/``rwk_`` tokens masked."""
    return _SECRET.sub(lambda m: m.group(1) + "***", text)


class JsonFormatter(logging.Formatter):
    """A log record as one line of JSON."""

    def format(self, record: logging.LogRecord) -> str:
        line = {"ts": dt.datetime.fromtimestamp(record.created, dt.UTC)
                .isoformat(timespec="milliseconds").replace("+00:00", "Z"),
                "level": record.levelname.lower(), "logger": record.name,
                "message": redact(record.getMessage())}
        request_id = REQUEST_ID.get()
        if request_id is not None:
            line["request_id"] = request_id
        line.update(getattr(record, "fields", None) or {})
        if record.exc_info:
            line["exception"] = redact(self.formatException(record.exc_info))
        return json.dumps(line, default=str)


def configure_logging(level: str = "info") -> None:
    """JSON lines on stderr for the whole process (the CLI's long-running commands)."""
    logging.config.dictConfig(log_config(level))


def log_config(level: str = "info") -> dict:
    """A :func:`logging.config.dictConfig` for the service: JSON to stderr, uvicorn's own
    access log off (the request middleware writes one line per request instead)."""
    level = level.upper()
    return {
        "version": 1, "disable_existing_loggers": False,
        "formatters": {"json": {"()": f"{__name__}.JsonFormatter"}},
        "handlers": {"stderr": {"class": "logging.StreamHandler", "formatter": "json",
                                "stream": "ext://sys.stderr"}},
        "root": {"handlers": ["stderr"], "level": level},
        "loggers": {"uvicorn": {"handlers": [], "level": level, "propagate": True},
                    "uvicorn.error": {"handlers": [], "level": level, "propagate": True},
                    "uvicorn.access": {"handlers": [], "level": "WARNING", "propagate": False}},
    }

