"""A throwaway PostgreSQL cluster for tests and benchmarks.

Starts ``initdb`` + ``pg_ctl`` from the installed PostgreSQL binaries in a
temporary directory, listening only on a Unix socket inside it (no port to
collide with). As root, the server runs as the ``postgres`` OS user, which
PostgreSQL requires. ``durable=False`` turns fsync off (tests);
benchmarks keep PostgreSQL's durable defaults.

Whatever ends the ``with`` block, an exception or SIGTERM/SIGINT raised as one
(``ridewatch`` turns SIGTERM into an exception, :func:`app.cli.main`), even one
arriving while the server is still starting, stops the server and removes its
directory; a second signal during that cleanup waits until it is done.
"""

from __future__ import annotations

import glob
import os
import shutil
import signal
import subprocess
import tempfile
import threading
from pathlib import Path

import psycopg


def find_bindir() -> Path | None:
    """The directory of ``initdb``/``pg_ctl`` (newest installed version), or None."""
    candidates = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"),
                        key=lambda p: int(Path(p).parts[-3]) if Path(p).parts[-3].isdigit() else 0)
    if candidates:
        return Path(candidates[-1]).parent
    found = shutil.which("initdb")
    return Path(found).parent if found else None


class ThrowawayPostgres:
    """``with ThrowawayPostgres() as pg: url = pg.create_database("x")``."""

    def __init__(self, bindir: Path | None = None, durable: bool = False):
        self.bindir = bindir or find_bindir()
        if self.bindir is None:
            raise FileNotFoundError("PostgreSQL binaries (initdb, pg_ctl) not found")
        self.durable = durable
        self.root = Path(tempfile.mkdtemp(prefix="rwpg-"))
        self.data = self.root / "data"
        self._as_postgres = ["runuser", "-u", "postgres", "--"] if os.geteuid() == 0 else []
        self.user = "postgres" if os.geteuid() == 0 else os.environ.get("USER", "postgres")

    def _run(self, *args: str) -> None:
        subprocess.run([*self._as_postgres, *args], check=True, capture_output=True, cwd="/")

    def start(self) -> ThrowawayPostgres:
        if self._as_postgres:
            shutil.chown(self.root, "postgres", "postgres")
        self._run(str(self.bindir / "initdb"), "-D", str(self.data), "-A", "trust",
                  "-U", self.user, "-E", "UTF8", "--no-sync")
        options = f"-k {self.root} -c listen_addresses='' -c max_connections=200"
        if not self.durable:
            options += " -c fsync=off -c synchronous_commit=off -c full_page_writes=off"
        self._run(str(self.bindir / "pg_ctl"), "-D", str(self.data), "-o", options,
                  "-l", str(self.root / "log"), "-w", "start")
        return self

    def stop(self) -> None:
        """Stop the server (immediate shutdown) and remove its directory, with SIGTERM and
        SIGINT held back meanwhile so that a second signal cannot cut the cleanup short."""
        in_main_thread = threading.current_thread() is threading.main_thread()
        held = {signal.SIGTERM, signal.SIGINT}
        if in_main_thread:
            signal.pthread_sigmask(signal.SIG_BLOCK, held)
        try:
            if (self.data / "postmaster.pid").exists():
                # not checked: a server that a terminal's Ctrl-C already stopped is fine
                subprocess.run([*self._as_postgres, str(self.bindir / "pg_ctl"), "-D",
                                str(self.data), "-m", "immediate", "-w", "stop"],
                               capture_output=True, cwd="/")
            shutil.rmtree(self.root, ignore_errors=True)
        finally:
            if in_main_thread:
                signal.pthread_sigmask(signal.SIG_UNBLOCK, held)

    def __enter__(self) -> ThrowawayPostgres:
        try:
            return self.start()
        except BaseException:  # interrupted or failed half-way: __exit__ will not run
            self.stop()
            raise

    def __exit__(self, *exc) -> None:
        self.stop()

    def url(self, database: str) -> str:
        """SQLAlchemy URL of ``database`` on this cluster (psycopg 3, Unix socket)."""
        return f"postgresql+psycopg://{self.user}@/{database}?host={self.root}"

    def execute(self, sql: str) -> None:
        """Run a statement outside a transaction in the ``postgres`` database."""
        with psycopg.connect(host=str(self.root), user=self.user, dbname="postgres",
                             autocommit=True) as connection:
            connection.execute(sql)

    def create_database(self, name: str, template: str | None = None) -> str:
        """Create ``name`` (optionally as a copy of ``template``); returns its URL."""
        suffix = f" TEMPLATE {template} STRATEGY FILE_COPY" if template else ""
        self.execute(f"CREATE DATABASE {name}{suffix}")
        return self.url(name)

    def drop_database(self, name: str) -> None:
        self.execute(f"DROP DATABASE IF EXISTS {name} WITH (FORCE)")
