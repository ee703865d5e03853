"""Database engine and sessions: the one place that commits or rolls back.

SQLite (the default) runs in WAL mode with foreign keys on and
``synchronous=FULL``, so a commit is on disk before the service answers.
Write transactions start with ``BEGIN IMMEDIATE``: the write lock is taken at
the start, a concurrent writer waits up to the lock timeout, and no
transaction fails half-way on a stale read snapshot. Within one process,
SQLite writers also queue on a lock of ours, which hands over at once rather
than through SQLite's sleeping busy handler.

PostgreSQL (psycopg 3) gets the same lock timeout as ``lock_timeout`` and a
connect timeout, so an unreachable or locked database becomes a 503 quickly.
"""

from __future__ import annotations

import contextlib
import math
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field

from sqlalchemy import Engine, create_engine, event
from sqlalchemy.engine import make_url
from sqlalchemy.exc import DBAPIError, OperationalError
from sqlalchemy.exc import TimeoutError as PoolTimeout
from sqlalchemy.orm import Session, sessionmaker

from app.core.errors import Unavailable

#: Errors that mean "the database is unavailable or locked", answered with 503.
UNAVAILABLE_ERRORS = (OperationalError, PoolTimeout)


def make_engine(database_url: str, lock_timeout_s: float = 5.0) -> Engine:
    """An engine for ``database_url`` with the service's connection settings."""
    url = make_url(database_url)
    if url.get_backend_name() == "sqlite":
        engine = create_engine(url, connect_args={"timeout": lock_timeout_s,
                                                  "check_same_thread": False})
        _configure_sqlite(engine)
        return engine
    lock_ms = int(lock_timeout_s * 1000)
    return create_engine(
        url,
        pool_pre_ping=True,
        pool_timeout=lock_timeout_s,
        connect_args={"connect_timeout": max(1, math.ceil(lock_timeout_s)),
                      "options": f"-c lock_timeout={lock_ms}"},
    )


def _configure_sqlite(engine: Engine) -> None:
    @event.listens_for(engine, "connect")
    def _on_connect(dbapi_connection, _record):
        dbapi_connection.isolation_level = None  # we emit BEGIN ourselves, below
        cursor = dbapi_connection.cursor()
        cursor.execute("PRAGMA journal_mode=WAL")
        cursor.execute("PRAGMA synchronous=FULL")
        cursor.execute("PRAGMA foreign_keys=ON")
        cursor.close()

    @event.listens_for(engine, "begin")
    def _on_begin(connection):
        immediate = connection.get_execution_options().get("sqlite_immediate", False)
        connection.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")


@dataclass
class Database:
    """An engine and its session factories; ``write()`` and ``read()`` are the transactions."""

    engine: Engine
    _write_engine: Engine = field(init=False)
    _sessions: sessionmaker = field(init=False)
    _write_lock: contextlib.AbstractContextManager = field(init=False)

    def __post_init__(self) -> None:
        self._sessions = sessionmaker(self.engine, expire_on_commit=False)
        self._write_engine = self.engine.execution_options(sqlite_immediate=True)
        self._write_lock = (threading.Lock() if self.engine.dialect.name == "sqlite"
                            else contextlib.nullcontext())

    @classmethod
    def from_url(cls, database_url: str, lock_timeout_s: float = 5.0) -> Database:
        return cls(make_engine(database_url, lock_timeout_s))

    @contextlib.contextmanager
    def write(self) -> Iterator[Session]:
        """A write transaction: committed when the block ends, rolled back if it raises.

        Database unavailability (connection refused, lock timeout) is raised as
        :class:`~app.core.errors.Unavailable`; nothing of the block is kept.
        """
        with self._write_lock, self._transaction(self._write_engine) as session:
            yield session

    @contextlib.contextmanager
    def read(self) -> Iterator[Session]:
        """A read-only transaction (rolled back at the end)."""
        with self._transaction(self.engine, commit=False) as session:
            yield session

    @contextlib.contextmanager
    def _transaction(self, bind: Engine, commit: bool = True) -> Iterator[Session]:
        session = self._sessions(bind=bind)
        try:
            yield session
            if commit:
                session.commit()
        except UNAVAILABLE_ERRORS as exc:
            session.rollback()
            raise Unavailable(f"database unavailable: {_first_line(exc)}") from exc
        except BaseException:
            session.rollback()
            raise
        finally:
            session.close()

    def dispose(self) -> None:
        self.engine.dispose()


def _first_line(exc: DBAPIError | Exception) -> str:
    text = str(getattr(exc, "orig", None) or exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def dialect_insert(session_or_dialect: Session | str, model_or_table):
    """Core ``INSERT`` into a model's table in the session's (or the named) dialect, which
    has ``on_conflict_do_nothing/do_update``.

    Both SQLite (3.24+) and PostgreSQL decide conflicts on a unique key in the
    database, which is what makes idempotent writes race-free. (A Core statement
    on the table skips the ORM's bulk-persistence layer: a third of the cost of
    a batch upload's SQL.)
    """
    name = (session_or_dialect if isinstance(session_or_dialect, str)
            else session_or_dialect.get_bind().dialect.name)
    if name == "postgresql":
        from sqlalchemy.dialects.postgresql import insert
    elif name == "sqlite":
        from sqlalchemy.dialects.sqlite import insert
    else:  # pragma: no cover - the service supports these two
        raise NotImplementedError(f"unsupported database dialect {name!r}")
    return insert(getattr(model_or_table, "__table__", model_or_table))
