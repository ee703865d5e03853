"""Database faults under a running service: PostgreSQL stopped and started again, SQLite locked
EXCLUSIVE past the timeout, a full disk. Each gives 503 with Retry-After and keeps nothing
half-written; the service recovers by itself when the database returns, and the gateways'
retries (same batch_id, paced by Retry-After) store every batch once."""

from __future__ import annotations

import contextlib
import shutil
import sqlite3
import subprocess
import threading
import time
import uuid

import pytest
from fastapi.testclient import TestClient
from ingest_helpers import ADMIN, ADMIN_TOKEN, ZAFIRA, error_of, make_batch, post_batch, register
from sqlalchemy import event, func, select

from app.core import migrations
from app.core.config import Settings
from app.core.db import Database
from app.main import create_app
from app.models import Batch, Chunk
from app.tools.gateway_sim import UploadStats, upload
from app.tools.postgres import ThrowawayPostgres

RETRY_AFTER_S = 1
SAMPLES_PER_BATCH = 2010  # make_batch: 2 channels of 1000 + speed 10
CHANNELS_PER_BATCH = 3


def _settings(database_url: str, lock_timeout_s: float = 0.3) -> Settings:
    return Settings(database_url=database_url, admin_token=ADMIN_TOKEN,
                    db_lock_timeout_s=lock_timeout_s, retry_after_s=RETRY_AFTER_S,
                    rate_limit_per_s=1e4, rate_limit_burst=10_000)


def _batches(n: int) -> list[dict]:
    return [make_batch(sequence=s, seed=s, started_at=f"2026-12-12T10:{s // 60:02d}:{s % 60:02d}Z")
            for s in range(n)]


def _assert_unavailable(response) -> None:
    assert response.status_code == 503, response.text
    assert error_of(response)["code"] == "unavailable"
    assert response.headers["Retry-After"] == str(RETRY_AFTER_S)


def _stored(database_url: str) -> dict[uuid.UUID, tuple[int, int]]:
    """batch_id -> (samples, chunks) of every stored batch."""
    database = Database.from_url(database_url)
    try:
        with database.read() as session:
            samples = dict(session.execute(select(Batch.batch_id, Batch.n_samples)).all())
            chunks = dict(session.execute(select(Chunk.batch_id, func.count())
                                          .group_by(Chunk.batch_id)).all())
    finally:
        database.dispose()
    return {b: (n, chunks.get(b, 0)) for b, n in samples.items()}


def _assert_each_stored_once_complete(database_url: str, batches: list[dict]) -> None:
    assert _stored(database_url) == {uuid.UUID(b["batch_id"]): (SAMPLES_PER_BATCH,
                                                                  CHANNELS_PER_BATCH)
                                     for b in batches}


def _gateway(client, token: str, batches: list[dict], acked: list, stats: UploadStats) -> None:
    """One gateway: each batch until 2xx, retrying the same batch_id as the contract says."""
    for batch in batches:
        upload(client, token, batch, max_attempts=40, backoff_s=0.05, stats=stats)
        acked.append(batch["batch_id"])


@pytest.fixture
def own_postgres(pg_cluster):
    """A PostgreSQL cluster of this test's own, to stop and start (``pg_cluster`` only for the
    rule that PostgreSQL tests never skip in CI); it comes back on the same socket."""
    with ThrowawayPostgres() as cluster:
        cluster.execute(f"ALTER SYSTEM SET unix_socket_directories = '{cluster.root}'")
        cluster.execute("ALTER SYSTEM SET listen_addresses = ''")
        url = cluster.create_database("faults")
        migrations.upgrade(url)
        yield cluster, url


def _pg_ctl(cluster: ThrowawayPostgres, *args: str) -> None:
    cluster._run(str(cluster.bindir / "pg_ctl"), "-D", str(cluster.data), "-w", *args)


@pytest.mark.slow
def test_postgresql_stopped_mid_uploads_is_503_and_recovers_without_restart(own_postgres):
    cluster, url = own_postgres
    batches = _batches(30)
    acked, stats = [], UploadStats()
    with TestClient(create_app(_settings(url))) as client:
        token = register(client, ZAFIRA)
        gateway = threading.Thread(target=_gateway, args=(client, token, batches, acked, stats))
        gateway.start()
        while len(acked) < 5:  # pytest-timeout bounds a gateway that never gets through
            assert gateway.is_alive(), "the gateway stopped before 5 acknowledgements"
            time.sleep(0.005)
        _pg_ctl(cluster, "-m", "fast", "stop")  # uploads in flight
        try:
            _assert_unavailable(post_batch(client, token, make_batch(sequence=99, seed=99)))
            _assert_unavailable(client.get("/readyz"))
            _assert_unavailable(client.get("/api/v1/vehicles/zafira-001", headers=ADMIN))
            time.sleep(1.5)  # the gateway meanwhile backs off and retries
            acked_while_down = len(acked)
        finally:
            _pg_ctl(cluster, "-l", str(cluster.root / "log"), "start")
        gateway.join(60)
        assert not gateway.is_alive()
        assert client.get("/readyz").status_code == 200  # the same app: no restart
    assert 5 <= acked_while_down < len(batches) and stats.retry_causes.get("503", 0) >= 1
    assert acked == [b["batch_id"] for b in batches]
    _assert_each_stored_once_complete(url, batches)  # the 503 probe (sequence 99) kept nothing


@pytest.mark.slow
def test_sqlite_exclusive_lock_past_timeout_is_503_and_recovers(tmp_path, sqlite_template):
    path = tmp_path / "ridewatch.db"
    shutil.copy(sqlite_template, path)
    url = f"sqlite:///{path}"
    first, second = _batches(2)
    stats = UploadStats()
    with TestClient(create_app(_settings(url))) as client:
        token = register(client, ZAFIRA)
        assert post_batch(client, token, first).status_code == 201
        holder = sqlite3.connect(path, isolation_level=None, check_same_thread=False)
        holder.execute("BEGIN EXCLUSIVE")
        started = time.monotonic()
        response = post_batch(client, token, second)
        assert time.monotonic() - started >= 0.3  # it waited the lock timeout
        _assert_unavailable(response)
        # WAL: readers are not blocked by a writer, the service keeps answering queries
        stats_response = client.get("/api/v1/vehicles/zafira-001", headers=ADMIN)
        assert stats_response.json()["batches"]["count"] == 1
        release = threading.Timer(1.0, holder.rollback)
        release.start()
        try:
            assert upload(client, token, second, max_attempts=10, stats=stats)["status"] == "stored"
        finally:
            release.join()
            holder.close()
    assert stats.retry_causes == {"503": stats.retries} and stats.retries >= 1
    _assert_each_stored_once_complete(url, [first, second])


@contextlib.contextmanager
def _small_filesystem(directory):
    """An 8 MiB tmpfs at ``directory`` (root, where mounting is allowed); None if it cannot be
    mounted here."""
    directory.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=8M", "tmpfs", str(directory)],
                             capture_output=True).returncode == 0
    try:
        yield directory if mounted else None
    finally:
        if mounted:
            subprocess.run(["umount", "-l", str(directory)], check=True)


@pytest.mark.parametrize("full", ["tmpfs", "max_page_count"])
def test_full_disk_is_503_keeps_acknowledged_batches_and_serves_reads(full, tmp_path,
                                                                      sqlite_template):
    """A real full filesystem (an 8 MiB tmpfs, where it can be mounted; else like the other
    case), and SQLite's max_page_count (SQLITE_FULL, the error a full disk gives): uploads past
    full get 503, every acknowledged batch stays intact, reads go on."""
    with (_small_filesystem(tmp_path / "small") if full == "tmpfs"
          else contextlib.nullcontext()) as filesystem:
        path = (filesystem or tmp_path) / "ridewatch.db"
        shutil.copy(sqlite_template, path)
        url = f"sqlite:///{path}"
        app = create_app(_settings(url))
        filler = None
        if filesystem is not None:  # leave ~600 KiB free
            filler = filesystem / "filler"
            free = shutil.disk_usage(filesystem).free
            filler.write_bytes(b"\0" * max(0, free - 600 * 1024))
        else:
            @event.listens_for(app.state.database.engine, "connect")
            def _limit(dbapi_connection, _record):
                pages = dbapi_connection.execute("PRAGMA page_count").fetchone()[0]
                dbapi_connection.execute(f"PRAGMA max_page_count = {pages + 50}")

        batches = _batches(400)
        acked = []
        with TestClient(app) as client:
            token = register(client, ZAFIRA)
            for batch in batches:
                response = post_batch(client, token, batch)
                if response.status_code != 201:
                    break
                acked.append(batch)
            _assert_unavailable(response)
            assert "full" in error_of(response)["message"], response.text
            assert 0 < len(acked) < len(batches)
            reads = client.get("/api/v1/vehicles/zafira-001", headers=ADMIN)
            assert reads.status_code == 200
            assert reads.json()["batches"]["count"] == len(acked)
            assert reads.json()["batches"]["samples"] == SAMPLES_PER_BATCH * len(acked)
            assert client.get("/readyz").status_code == 200
            if filler is not None:  # space again: the next upload is stored
                filler.unlink()
                assert post_batch(client, token, batches[len(acked)]).status_code == 201
                acked.append(batches[len(acked)])
        with contextlib.closing(sqlite3.connect(path)) as check:
            assert check.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
        _assert_each_stored_once_complete(url, acked)
