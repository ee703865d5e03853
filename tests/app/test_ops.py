"""Operations: request ids and JSON request logs, Prometheus metrics, raw-data retention."""

from __future__ import annotations

import collections
import datetime as dt
import json
import logging
import platform
import time
import uuid

import httpx
import pytest
from ingest_helpers import ADMIN, ADMIN_TOKEN, ZAFIRA, make_batch, post_batch
from prometheus_client.parser import text_string_to_metric_families
from sqlalchemy import delete, func, select
from test_server import serving

from app.analysis.repository import record_batches, save_state
from app.auth.service import issue_token
from app.cli import main as cli_main
from app.models import AnalysisWindow, Batch, Chunk, Fault
from app.ops.logging import JsonFormatter, redact
from app.ops.metrics import analysis_lag_s
from app.ops.retention import apply_retention


def samples(text: str) -> dict[tuple[str, tuple], float]:
    """Prometheus text -> {(sample name, sorted labels): value}."""
    return {(s.name, tuple(sorted(s.labels.items()))): s.value
            for family in text_string_to_metric_families(text) for s in family.samples}


@pytest.mark.slow
def test_two_workers_log_json_lines_without_tokens_and_sum_their_metrics(database_url,
                                                                          tmp_path):
    """`ridewatch serve --workers 2`: every stderr line is JSON; each request one line with its
    id, method, path template, status and duration; no token ever appears; /metrics, answered
    by either worker, counts the uploads of both (multiprocess mode)."""
    log_path = tmp_path / "serve.log"
    n_batches = 6
    with serving(database_url, "--workers", "2", log_path=log_path) as base:
        token = httpx.post(f"{base}/api/v1/vehicles", json=ZAFIRA, headers=ADMIN
                           ).json()["device_token"]
        for s in range(n_batches):
            body = make_batch(sequence=s + 1, seed=s, started_at=f"2026-12-12T10:16:{s:02d}Z")
            for expected in (201, 200):  # each batch once, then its retry
                with httpx.Client() as fresh:  # new connections spread over both workers
                    response = fresh.post(f"{base}/api/v1/ingest/batches",
                                          content=json.dumps(body), headers={
                                              "Authorization": f"Bearer {token}",
                                              "Content-Type": "application/json",
                                              "X-Request-ID": f"upload-{s}-{expected}"})
                assert response.status_code == expected, response.text
                assert response.headers["X-Request-ID"] == f"upload-{s}-{expected}"
        refused = httpx.get(f"{base}/api/v1/vehicles/zafira-001",
                            headers={"Authorization": "Bearer rwk_not-a-real-key-0000"})
        assert refused.status_code == 401
        generated = refused.headers["X-Request-ID"]
        assert len(generated) == 32 and int(generated, 16) >= 0
        scrapes = []
        for _ in range(4):
            with httpx.Client() as fresh:
                scrapes.append(samples(fresh.get(f"{base}/metrics", headers=ADMIN).text))
        while log_path.read_text().count('"message": "request"') < 2 * n_batches + 6:
            time.sleep(0.05)  # the last request lines reach the log (pytest-timeout bounds it)
    for scraped in scrapes:
        assert scraped[("ridewatch_batches_total", (("outcome", "stored"),))] == n_batches
        assert scraped[("ridewatch_batches_total", (("outcome", "duplicate"),))] == n_batches
        assert scraped[("ridewatch_http_requests_total", (
            ("method", "POST"), ("route", "/api/v1/ingest/batches"), ("status", "201")))
        ] == n_batches
    text = log_path.read_text()
    assert token not in text and ADMIN_TOKEN not in text and token[4:] not in text
    assert "rwk_not-a-real-key" not in text
    lines = [json.loads(line) for line in text.splitlines() if line.strip()]
    requests = [line for line in lines if line["message"] == "request"]
    uploads = [r for r in requests if r["path"] == "/api/v1/ingest/batches"]
    assert sorted(r["request_id"] for r in uploads) == sorted(
        f"upload-{s}-{e}" for s in range(n_batches) for e in (201, 200))
    assert {r["status"] for r in uploads} == {200, 201}
    assert all(r["method"] == "POST" and r["duration_ms"] > 0 for r in uploads)
    assert any(r["path"] == "/api/v1/vehicles/{vehicle_id}" and r["status"] == 401
               and r["request_id"] == generated for r in requests)


def test_formatter_masks_credentials_and_refuses_unsafe_request_ids(client):
    record = logging.LogRecord("x", logging.INFO, __file__, 1,
                               "Authorization: Bearer abc.DEF-123 then rwd_Zx9-_q", None, None)
    line = json.loads(JsonFormatter().format(record))
    assert line["message"] == "Authorization: Bearer *** then rwd_***"
    assert redact("no secret here") == "no secret here"
    response = client.get("/livez", headers={"X-Request-ID": "evil\"}\n{\"level\": \"x"})
    request_id = response.headers["X-Request-ID"]
    assert request_id != "evil" and len(request_id) == 32


def test_metrics_count_uploads_and_report_analysis_lag(client, device_token, database):
    """Lag reference: two 1 s batches 10 s apart, never analysed: pending data time 11 s, then
    9 s once the analysis is through the first 2 s."""
    assert client.get("/metrics").status_code == 401
    assert client.get("/metrics", headers={"Authorization": f"Bearer {device_token}"}
                      ).status_code == 403
    first = make_batch(sequence=1, started_at="2026-12-12T10:15:30Z")
    later = make_batch(sequence=2, seed=1, started_at="2026-12-12T10:15:40Z")
    for body, status in ((first, 201), (first, 200), (later, 201)):
        assert post_batch(client, device_token, body).status_code == status
    with database.write() as session:
        reader = issue_token(session, "reader")
    text = client.get("/metrics", headers={"Authorization": f"Bearer {reader}"}).text
    scraped = samples(text)
    assert scraped[("ridewatch_batches_total", (("outcome", "stored"),))] == 2
    assert scraped[("ridewatch_batches_total", (("outcome", "duplicate"),))] == 1
    assert scraped[("ridewatch_http_request_duration_seconds_count", (
        ("method", "POST"), ("route", "/api/v1/ingest/batches")))] == 3
    assert scraped[("ridewatch_database_up", ())] == 1
    vehicle = (("vehicle_id", "zafira-001"),)
    assert scraped[("ridewatch_analysis_pending_batches", vehicle)] == 2
    assert scraped[("ridewatch_analysis_lag_seconds", vehicle)] == pytest.approx(11.0)
    t0 = dt.datetime(2026, 12, 12, 10, 15, 30, tzinfo=dt.UTC)
    assert analysis_lag_s(t0, t0 + dt.timedelta(seconds=11), t0 + dt.timedelta(seconds=2)
                          ) == pytest.approx(9.0)
    assert analysis_lag_s(None, None, t0) == 0.0
    assert client.get("/nowhere/../etc").status_code == 404
    routes = {dict(labels).get("route") for name, labels in samples(
        client.get("/metrics", headers=ADMIN).text) if name == "ridewatch_http_requests_total"}
    assert "unmatched" in routes and not any(".." in r for r in routes)


def test_metrics_count_rejected_uploads_by_code_and_carry_the_standard_collectors(
        client, device_token):
    """Each refused upload counts under its error body's code; the process and Python
    collectors of prometheus_client are there (this process's own pid and Python version)."""
    bad_field = make_batch(sequence=1)
    bad_field["channels"][0]["sensor"] = "laser"
    refused = [post_batch(client, None, make_batch(sequence=1)),
               post_batch(client, device_token, bad_field),
               post_batch(client, device_token, b"{not json"),
               post_batch(client, device_token, make_batch(sequence=1),
                          headers={"Content-Encoding": "br"})]
    codes = [r.json()["error"]["code"] for r in refused]
    assert [r.status_code for r in refused] == [401, 422, 415, 415]
    assert post_batch(client, device_token, make_batch(sequence=1)).status_code == 201
    scraped = samples(client.get("/metrics", headers=ADMIN).text)
    rejected = {dict(labels)["code"]: value for (name, labels), value in scraped.items()
                if name == "ridewatch_upload_rejections_total"}
    assert rejected == dict(collections.Counter(codes))
    assert scraped[("ridewatch_batches_total", (("outcome", "stored"),))] == 1
    assert scraped[("process_resident_memory_bytes", ())] > 0
    assert scraped[("process_cpu_seconds_total", ())] > 0
    info = {dict(labels)["version"] for (name, labels), _ in scraped.items()
            if name == "python_info"}
    assert info == {platform.python_version()}
    assert any(name == "python_gc_collections_total" for name, _ in scraped)


def _state(session, vehicle_id: str, analyzed_through: dt.datetime, used: list[dict]) -> None:
    """The vehicle analysed through ``analyzed_through``, the ``used`` batches in the ledger."""
    assert save_state(session, vehicle_id, None, {
        "detector_version": "test", "state": {}, "warm_start": {},
        "analyzed_through": analyzed_through, "baseline_status": "ready",
        "baseline_progress_s": 600.0})
    record_batches(session, vehicle_id, [uuid.UUID(b["batch_id"]) for b in used], "analysed")


def test_retention_deletes_old_analysed_samples_only(client, device_token, database, capsys,
                                                     monkeypatch):
    """Three batches: 40 days old (analysed), 39 days old but in no analysis (kept: a batch
    that arrived late, say, and waits for the worker), and 1 day old (kept: within 30 days).
    Windows, faults and batch rows stay."""
    now = dt.datetime.now(dt.UTC).replace(microsecond=0)
    old, old_unanalysed, recent = (now - dt.timedelta(days=40), now - dt.timedelta(days=39),
                                   now - dt.timedelta(days=1))
    bodies = [make_batch(sequence=i + 1, seed=i, started_at=t.isoformat())
              for i, t in enumerate((old, old_unanalysed, recent))]
    for body in bodies:
        assert post_batch(client, device_token, body).status_code == 201
    with database.write() as session:
        _state(session, "zafira-001", recent + dt.timedelta(seconds=1), [bodies[0], bodies[2]])
        session.add(AnalysisWindow(vehicle_id="zafira-001", position="front_left",
                                   started_at=old, ended_at=old + dt.timedelta(seconds=60),
                                   detector_version="test", usable=True, reason="ok",
                                   analysed_by="test"))
        session.add(Fault(fault_id=uuid.uuid4(), vehicle_id="zafira-001",
                          fault_key="k", kind="tyre_under_inflation", position="front_left",
                          status="open", detected_at=old, evidence_from=old, estimate={},
                          evidence={}, detector_version="test"))
    monkeypatch.setenv("RIDEWATCH_DATABASE_URL", database.engine.url.render_as_string(False))
    monkeypatch.setenv("RIDEWATCH_RETENTION_DAYS", "30")
    from app.core.config import get_settings
    get_settings.cache_clear()
    try:
        assert cli_main(["retention", "apply", "--dry-run", "--json"]) == 0
        dry = json.loads(capsys.readouterr().out)
        assert (dry["chunks"], dry["samples"], dry["dry_run"]) == (3, 2010, True)
        with database.read() as session:
            assert session.scalar(select(func.count()).select_from(Chunk)) == 9
        assert cli_main(["retention", "apply", "--json"]) == 0
        done = json.loads(capsys.readouterr().out)
    finally:
        get_settings.cache_clear()
    assert (done["chunks"], done["samples"], done["dry_run"]) == (3, 2010, False)
    with database.read() as session:
        left = set(session.scalars(select(Chunk.batch_id)))
        assert left == {uuid.UUID(b["batch_id"]) for b in bodies[1:]}
        assert session.scalar(select(func.count()).select_from(Batch)) == 3
        assert session.scalar(select(func.count()).select_from(AnalysisWindow)) == 1
        assert session.scalar(select(func.count()).select_from(Fault)) == 1
    # a retry of the expired batch is still a duplicate, and a second pass deletes nothing
    assert post_batch(client, device_token, bodies[0]).status_code == 200
    assert apply_retention(database, 30, chunk_limit=1).chunks == 0


def test_retention_deletes_in_bounded_transactions(client, device_token, database):
    now = dt.datetime.now(dt.UTC)
    old = now - dt.timedelta(days=10)
    bodies = [make_batch(sequence=i + 1, seed=i,
                         started_at=(old + dt.timedelta(seconds=2 * i)).isoformat())
              for i in range(3)]
    for body in bodies:
        assert post_batch(client, device_token, body).status_code == 201
    with database.write() as session:
        _state(session, "zafira-001", now, bodies)
    report = apply_retention(database, 5, chunk_limit=2)  # 9 chunks in 5 transactions
    assert (report.chunks, report.samples) == (9, 3 * 2010)
    with database.read() as session:
        assert session.scalar(select(func.count()).select_from(Chunk)) == 0


def test_retention_without_a_setting_is_a_one_line_error(monkeypatch, capsys):
    monkeypatch.delenv("RIDEWATCH_RETENTION_DAYS", raising=False)
    assert cli_main(["retention", "apply"]) == 2
    assert "RIDEWATCH_RETENTION_DAYS" in capsys.readouterr().err


def test_the_migration_marks_batches_retention_deleted_in_part(client, device_token, database):
    """Upgrading to the retention marks: a vehicle whose batch lost a chunk (deleted by an
    earlier retention) gets a mark at that batch's data end; whole batches give none."""
    from alembic import command

    from app.core import migrations
    from app.models import RetentionMark

    bodies = [make_batch(sequence=i + 1, seed=i, started_at=f"2026-12-12T10:15:{30 + i}Z")
              for i in range(2)]
    for body in bodies:
        assert post_batch(client, device_token, body).status_code == 201
    url = database.engine.url.render_as_string(False)
    command.downgrade(migrations.alembic_config(url), "0007")
    with database.write() as session:
        session.execute(delete(Chunk).where(Chunk.batch_id == uuid.UUID(bodies[0]["batch_id"]),
                                            Chunk.sensor == "speed"))
    migrations.upgrade(url)
    with database.read() as session:
        (mark,) = session.scalars(select(RetentionMark)).all()
    assert (mark.vehicle_id, mark.deleted_through) == (
        "zafira-001", dt.datetime(2026, 12, 12, 10, 15, 31, tzinfo=dt.UTC))
