"""Alembic, driven from code: upgrade, current and head revisions, the start-up check.

The migration scripts live in the ``migrations`` package (so they ship with
the installed service); ``alembic.ini`` at the repository root points the
``alembic`` command at the same place for writing new revisions.
"""

from __future__ import annotations

from pathlib import Path

from alembic import command
from alembic.config import Config
from alembic.runtime.migration import MigrationContext
from alembic.script import ScriptDirectory
from sqlalchemy import Engine

import migrations
from app.core.errors import SchemaOutOfDate


def alembic_config(database_url: str) -> Config:
    """An Alembic config for ``database_url`` that needs no ini file or working directory."""
    config = Config()
    config.set_main_option("script_location", str(Path(migrations.__file__).parent))
    config.set_main_option("sqlalchemy.url", database_url.replace("%", "%%"))
    return config


def upgrade(database_url: str, revision: str = "head") -> None:
    """Migrate the database to ``revision``."""
    command.upgrade(alembic_config(database_url), revision)


def head_revision() -> str:
    return ScriptDirectory.from_config(alembic_config("sqlite://")).get_current_head()


def current_revision(engine: Engine) -> str | None:
    """The database's revision (None before the first migration)."""
    with engine.connect() as connection:
        return MigrationContext.configure(connection).get_current_revision()


def require_head(engine: Engine) -> None:
    """Raise :class:`SchemaOutOfDate`, saying what to run, unless the schema is at head."""
    current, head = current_revision(engine), head_revision()
    if current != head:
        raise SchemaOutOfDate(
            f"database schema is at revision {current or 'none (empty database)'} but this "
            f"version of ridewatch needs {head}: run `ridewatch db upgrade` "
            f"(database {engine.url.render_as_string(hide_password=True)})")
