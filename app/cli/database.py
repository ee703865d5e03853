"""Opening the configured database from the command line, with one-line errors.

What an operator can get wrong before any command runs: a URL SQLAlchemy cannot parse or has
no driver for, a SQLite file in a directory that does not exist, a server that does not
answer, a schema behind the code, a ``RIDEWATCH_*`` setting out of range. Each becomes a
:class:`~app.cli.CLIError` naming the cause. Only the first connection is checked this way:
an error later in a command is the command's own, and keeps its traceback.
"""

from __future__ import annotations

from pathlib import Path

from sqlalchemy import Engine
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeout

from app.cli import CLIError
from app.core.config import Settings, get_settings


def settings() -> Settings:
    """The process's settings; an invalid ``RIDEWATCH_*`` variable is a :class:`CLIError`."""
    from pydantic import ValidationError

    try:
        return get_settings()
    except ValidationError as exc:
        error = exc.errors()[0]
        name = "RIDEWATCH_" + "_".join(str(p) for p in error["loc"]).upper()
        raise CLIError(f"{name}: {error['msg']}") from None


def database_url(given: str | None = None) -> str:
    """``given`` (a ``--database`` option) or ``RIDEWATCH_DATABASE_URL``."""
    return given or settings().database_url


def open_engine(url: str) -> Engine:
    """An engine on ``url`` that has connected once."""
    from app.core.db import make_engine

    parsed = _parsed(url)
    if parsed.get_backend_name() == "sqlite" and parsed.database not in (None, "", ":memory:"):
        directory = Path(parsed.database).expanduser().resolve().parent
        if not directory.is_dir():
            raise CLIError(f"directory {directory} does not exist (the SQLite database "
                           f"{parsed.database} would be in it)")
    try:
        engine = make_engine(url)
    except ArgumentError as exc:  # includes NoSuchModuleError: no such dialect or driver
        raise CLIError(f"database URL {_shown(parsed)}: {exc}") from None
    try:
        with engine.connect():
            pass
    except (OperationalError, PoolTimeout) as exc:
        engine.dispose()
        reason = str(getattr(exc, "orig", None) or exc).strip().splitlines()[0]
        raise CLIError(f"cannot reach the database {_shown(parsed)}: {reason}") from None
    return engine


def open_database(url: str | None = None):
    """The :class:`~app.core.db.Database` at ``url`` (default: the configured one), refused
    unless it answers and its schema is at head."""
    from app.core import migrations
    from app.core.db import Database
    from app.core.errors import SchemaOutOfDate

    url = database_url(url)
    database = Database(open_engine(url))
    try:
        migrations.require_head(database.engine)
    except SchemaOutOfDate as exc:
        database.dispose()
        raise CLIError(str(exc)) from None
    return database


def _parsed(url: str) -> URL:
    try:
        return make_url(url)
    except ArgumentError:
        raise CLIError("the database URL is not a SQLAlchemy URL (sqlite:///path.db or "
                       "postgresql+psycopg://user:password@host/db)") from None


def _shown(url: URL) -> str:
    return url.render_as_string(hide_password=True)
