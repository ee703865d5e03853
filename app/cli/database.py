"""Opening the configured database from the command line, and calling the services on it,
with one-line errors.

What an operator can get wrong before any command runs: a URL SQLAlchemy cannot parse or has
no driver for, a SQLite file in a directory that does not exist, a server that does not
answer, a schema behind the code, a ``RIDEWATCH_*`` setting out of range. Each becomes a
:class:`~app.cli.CLIError` naming the cause. Only the first connection is checked this way:
an error later in a command is the command's own, and keeps its traceback.

A command calls a service as the admin API does, so that the rules and the messages are the
same: :func:`validated` builds the service's input (pydantic's refusal names the field) and
:func:`service_errors` turns the service's own refusal (a
:class:`~app.core.errors.RidewatchError`: unknown vehicle, conflict, invalid value) into one
line; nothing else is caught, so a bug inside a service keeps its traceback.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TypeVar

from sqlalchemy import Engine
from sqlalchemy.engine import URL, make_url
from sqlalchemy.exc import ArgumentError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeout

from app.cli import CLIError
from app.core.config import Settings, get_settings

#: Who the services record as acting from the command line.
CLI_ACTOR = "ridewatch CLI"

T = TypeVar("T")


def settings(kind: Callable[[], T] = get_settings) -> T:
    """The process's settings (``kind``: a package's own settings class, e.g.
    ``WorkerSettings``); an invalid ``RIDEWATCH_*`` variable is a :class:`CLIError` naming it."""
    from pydantic import ValidationError

    try:
        return kind()
    except ValidationError as exc:
        error = exc.errors()[0]
        prefix = getattr(kind, "model_config", Settings.model_config)["env_prefix"]
        name = prefix.upper() + "_".join(str(p) for p in error["loc"]).upper()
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


def validated(schema: type[T], data: dict) -> T:
    """``data`` as the service input ``schema`` (a pydantic model); a refused value is a
    :class:`CLIError` naming its field as the API's error body does."""
    from pydantic import ValidationError

    from app.api.errors import invalid_input

    try:
        return schema.model_validate(data)
    except ValidationError as exc:
        raise CLIError(invalid_input(exc.errors()).message) from None


@contextlib.contextmanager
def service_errors() -> Iterator[None]:
    """A service's refusal (:class:`~app.core.errors.RidewatchError`) as a :class:`CLIError`:
    ``field: message``, or the message where no field is to blame."""
    from app.core.errors import RidewatchError

    try:
        yield
    except RidewatchError as exc:
        raise CLIError(f"{exc.field}: {exc.message}" if exc.field else exc.message) from None


@contextlib.contextmanager
def opened() -> Iterator:
    """The configured :class:`~app.core.db.Database`, for a command that runs its own
    transactions, disposed on leaving; the service's refusals as one line."""
    database = open_database()
    try:
        with service_errors():
            yield database
    finally:
        database.dispose()


@contextlib.contextmanager
def write() -> Iterator:
    """A write transaction on the configured database, committed on leaving; the service's
    refusals as one line."""
    with opened() as database, database.write() as session:
        yield session


def read(query: Callable[..., T]) -> T:
    """``query(session)`` in a read transaction on the configured database; the service's
    refusals as one line."""
    with opened() as database, database.read() as session:
        return query(session)


def _parsed(url: str) -> URL:
    try:
        return make_url(url)
    except ArgumentError:
        raise CLIError("the database URL is not a SQLAlchemy URL (sqlite:///path.db or "
                       "postgresql+psycopg://user:password@host/db)") from None


def _shown(url: URL) -> str:
    return url.render_as_string(hide_password=True)
