"""Webhooks on SQLite and PostgreSQL against a real HTTP receiver on loopback: registration and
its checks, the outbox written with the fault change, signatures checked with hmac here,
retries with backoff through a receiver that fails and heals, order per vehicle, leases
between deliverers, silences."""

from __future__ import annotations

import datetime as dt
import os
import subprocess
import threading

import httpx
import pytest
from fastapi.testclient import TestClient
from ingest_helpers import ADMIN, ADMIN_TOKEN, error_of
from prometheus_client.parser import text_string_to_metric_families
from sqlalchemy import update
from test_server import RIDEWATCH, serving
from webhook_receiver import receiving

from app.auth.service import issue_token
from app.core.config import Settings
from app.main import create_app
from app.models import WebhookDelivery, utcnow
from app.tools.bench.dashboard import seed_example
from app.webhooks import repository
from app.webhooks.deliverer import Deliverer
from app.webhooks.schemas import EVENTS

SECRET = "a-receiver-secret-0123456789"
#: First retry after 10 s: no test waits for it (they make deliveries due, _make_due), and no
#: loaded machine takes that long between two steps, so "not due yet" holds.
RETRY_BASE_S = 10.0


@pytest.fixture
def settings(database_url) -> Settings:
    return Settings(database_url=database_url, admin_token=ADMIN_TOKEN, db_lock_timeout_s=1.0,
                    webhook_allow_private=True, webhook_retry_base_s=RETRY_BASE_S,
                    webhook_timeout_s=5.0)


@pytest.fixture
def fleet(database):
    return seed_example(database)


@pytest.fixture
def receiver():
    with receiving() as r:
        yield r


def _create(client, url: str, events=EVENTS, secret: str = SECRET) -> int:
    response = client.post("/api/v1/webhooks", headers=ADMIN,
                           json={"url": url, "events": list(events), "secret": secret})
    assert response.status_code == 201, response.text
    return response.json()["webhook_id"]


def _deliveries(client, webhook_id: int, **params) -> list[dict]:
    response = client.get(f"/api/v1/webhooks/{webhook_id}/deliveries", headers=ADMIN,
                          params=params)
    assert response.status_code == 200, response.text
    return response.json()["items"]


def _deliver(database, settings, deliverer_id: str = "deliverer-a") -> list:
    deliverer = Deliverer(database, settings, deliverer_id)
    try:
        return deliverer.run_until_idle()
    finally:
        deliverer.close()


def _make_due(database) -> None:
    """Every pending delivery due now (the test does not wait out the backoff)."""
    with database.write() as session:
        session.execute(update(WebhookDelivery).where(WebhookDelivery.status == "pending")
                        .values(next_attempt_at=utcnow()))


def test_registration_lists_without_secret_and_deletes(client, receiver):
    webhook_id = _create(client, receiver.url, events=["fault.opened", "fault.resolved"])
    listed = client.get("/api/v1/webhooks", headers=ADMIN).json()["items"]
    assert [(h["webhook_id"], h["url"], h["events"]) for h in listed] == [
        (webhook_id, receiver.url, ["fault.opened", "fault.resolved"])]
    assert SECRET not in client.get("/api/v1/webhooks", headers=ADMIN).text
    assert listed[0]["created_by"] == "admin token (RIDEWATCH_ADMIN_TOKEN)"
    assert client.delete(f"/api/v1/webhooks/{webhook_id}", headers=ADMIN).status_code == 204
    gone = client.delete(f"/api/v1/webhooks/{webhook_id}", headers=ADMIN)
    assert gone.status_code == 404 and error_of(gone)["field"] == "webhook_id"
    assert client.get(f"/api/v1/webhooks/{webhook_id}/deliveries",
                      headers=ADMIN).status_code == 404


@pytest.mark.parametrize("body, field", [
    ({"url": "ftp://127.0.0.1/x"}, "url"),
    ({"url": "http://user:pw@127.0.0.1/x"}, "url"),
    ({"url": "http://no-such-host.invalid/x"}, "url"),
    ({"events": ["fault.exploded"]}, "events[0]"),
    ({"events": ["fault.opened", "fault.opened"]}, "events"),
    ({"events": []}, "events"),
    ({"secret": "short"}, "secret"),
    ({"extra": 1}, "extra"),
])
def test_invalid_registrations_name_the_field(client, receiver, body, field):
    response = client.post("/api/v1/webhooks", headers=ADMIN, json={
        "url": receiver.url, "events": ["fault.opened"], "secret": SECRET, **body})
    assert response.status_code == 422, response.text
    assert error_of(response)["field"] == field


def test_private_and_loopback_targets_are_refused_by_default(database_url, database):
    settings = Settings(database_url=database_url, admin_token=ADMIN_TOKEN)
    with TestClient(create_app(settings)) as client:
        for url in ("http://127.0.0.1:8080/x", "http://localhost/x", "http://[::1]/x",
                    "http://10.1.2.3/x", "http://169.254.169.254/latest/meta-data",
                    "http://[::ffff:127.0.0.1]/x"):
            response = client.post("/api/v1/webhooks", headers=ADMIN, json={
                "url": url, "events": ["fault.opened"], "secret": SECRET})
            assert response.status_code == 422, url
            assert error_of(response)["field"] == "url"
            assert "RIDEWATCH_WEBHOOK_ALLOW_PRIVATE" in error_of(response)["message"]


def test_only_admins_manage_webhooks(client, database, receiver):
    with database.write() as session:
        reader = {"Authorization": f"Bearer {issue_token(session, 'reader')}"}
    assert client.get("/api/v1/webhooks").status_code == 401
    assert client.get("/api/v1/webhooks", headers=reader).status_code == 403
    refused = client.post("/api/v1/webhooks", headers=reader, json={
        "url": receiver.url, "events": ["fault.opened"], "secret": SECRET})
    assert refused.status_code == 403


@pytest.mark.slow
def test_fault_actions_are_delivered_signed_in_order_with_the_listed_fault(
        client, database, settings, fleet, receiver):
    webhook_id = _create(client, receiver.url)
    fault_id = fleet["open_fault_id"]
    assert client.post(f"/api/v1/faults/{fault_id}/acknowledge", headers=ADMIN).status_code == 200
    assert client.post(f"/api/v1/faults/{fault_id}/resolve", headers=ADMIN).status_code == 200
    # committed with the changes, before any deliverer ran
    pending = _deliveries(client, webhook_id)
    assert [(d["event"], d["status"], d["attempts"]) for d in pending] == [
        ("fault.resolved", "pending", 0), ("fault.acknowledged", "pending", 0)]
    attempts = _deliver(database, settings)
    assert [a.outcome for a in attempts] == ["delivered", "delivered"]
    got = receiver.delivered()
    assert [r.body["event"] for r in got] == ["fault.acknowledged", "fault.resolved"]
    listed = client.get("/api/v1/vehicles/zafira-001/faults", headers=ADMIN).json()["items"]
    for r in got:
        assert r.signed_with(SECRET) and not r.signed_with(SECRET + "x")
        assert r.headers["x-ridewatch-event"] == r.body["event"]
        assert r.headers["x-ridewatch-delivery"] == r.body["delivery_id"]
        assert r.headers["content-type"] == "application/json"
        assert set(r.body) == {"event", "delivery_id", "sent_at", "vehicle_id", "fault"}
        assert r.body["vehicle_id"] == "zafira-001"
        assert dt.datetime.fromisoformat(r.body["sent_at"]).tzinfo is not None
    assert got[1].body["fault"] == next(f for f in listed if f["fault_id"] == fault_id)
    assert got[0].body["fault"]["status"] == "acknowledged"
    assert got[1].body["fault"]["resolution"] == "operator"
    assert got[1].body["fault"]["severity"] == "critical"  # the seeded tyre is 28.6 % low
    done = _deliveries(client, webhook_id)
    assert [(d["status"], d["attempts"], d["last_status_code"]) for d in done] == [
        ("delivered", 1, 200)] * 2
    assert {d["delivery_id"] for d in done} == {r.body["delivery_id"] for r in got}


def test_only_subscribed_events_are_written_and_a_refused_change_writes_none(
        client, database, settings, fleet, receiver):
    webhook_id = _create(client, receiver.url, events=["fault.resolved"])
    fault_id = fleet["open_fault_id"]
    client.post(f"/api/v1/faults/{fault_id}/acknowledge", headers=ADMIN)
    assert _deliveries(client, webhook_id) == []
    client.post(f"/api/v1/faults/{fault_id}/resolve", headers=ADMIN)
    again = client.post(f"/api/v1/faults/{fault_id}/resolve", headers=ADMIN)
    assert again.status_code == 409  # rolled back: its notification with it
    assert [d["event"] for d in _deliveries(client, webhook_id)] == ["fault.resolved"]


@pytest.mark.slow
def test_a_failing_receiver_is_retried_with_backoff_until_it_heals(
        client, database, settings, fleet):
    with receiving(answers=[500, 503, 500]) as receiver:
        webhook_id = _create(client, receiver.url)
        client.post(f"/api/v1/faults/{fleet['open_fault_id']}/acknowledge", headers=ADMIN)
        waits_s = []
        for _ in range(3):
            [attempt] = _deliver(database, settings)
            assert attempt.outcome == "retry" and attempt.error.startswith("HTTP 5")
            [d] = _deliveries(client, webhook_id)
            waits_s.append((dt.datetime.fromisoformat(d["next_attempt_at"])
                            - dt.datetime.fromisoformat(d["last_attempt_at"])).total_seconds())
            assert _deliver(database, settings) == []  # not due before its backoff
            _make_due(database)
        assert waits_s == pytest.approx([RETRY_BASE_S, 2 * RETRY_BASE_S, 4 * RETRY_BASE_S],
                                        abs=1e-3)
        assert [a.outcome for a in _deliver(database, settings)] == ["delivered"]
        [d] = _deliveries(client, webhook_id)
        assert (d["status"], d["attempts"], d["last_error"]) == ("delivered", 4, None)
        ids = {r.body["delivery_id"] for r in receiver.received}
        assert len(receiver.received) == 4 and len(ids) == 1  # the same delivery each time


@pytest.mark.slow
def test_a_vehicles_notifications_wait_behind_its_failing_one(client, database, settings,
                                                              fleet):
    with receiving(answers=[500]) as receiver:
        _create(client, receiver.url)
        fault_id = fleet["open_fault_id"]
        client.post(f"/api/v1/faults/{fault_id}/acknowledge", headers=ADMIN)
        client.post(f"/api/v1/faults/{fault_id}/resolve", headers=ADMIN)
        assert [a.outcome for a in _deliver(database, settings)] == ["retry"]  # not the 2nd
        _make_due(database)
        assert [a.outcome for a in _deliver(database, settings)] == ["delivered", "delivered"]
        assert [r.body["event"] for r in receiver.received] == [
            "fault.acknowledged", "fault.acknowledged", "fault.resolved"]


@pytest.mark.slow
def test_redirects_are_not_followed(client, database, settings, fleet):
    with receiving() as elsewhere, receiving(answers=[302], location=elsewhere.url) as receiver:
        webhook_id = _create(client, receiver.url)
        client.post(f"/api/v1/faults/{fleet['open_fault_id']}/acknowledge", headers=ADMIN)
        [attempt] = _deliver(database, settings)
        assert attempt.outcome == "retry"
        [d] = _deliveries(client, webhook_id)
        assert d["last_status_code"] == 302 and "not followed" in d["last_error"]
        assert elsewhere.received == []


@pytest.mark.slow
def test_a_delivery_failing_past_the_retry_period_is_given_up(database_url, database, fleet):
    # waits of 10 s and 20 s fit in 35 s after the first attempt, the third's 40 s does not;
    # the attempts themselves are made due at once, so the test runs in well under the 5 s of
    # slack a loaded machine may spend between them
    settings = Settings(database_url=database_url, admin_token=ADMIN_TOKEN,
                        webhook_allow_private=True, webhook_retry_base_s=10.0,
                        webhook_retry_for_s=35.0)
    with receiving(answers=[500] * 10) as receiver, \
            TestClient(create_app(settings)) as client:
        webhook_id = _create(client, receiver.url)
        client.post(f"/api/v1/faults/{fleet['open_fault_id']}/acknowledge", headers=ADMIN)
        outcomes = []
        while not outcomes or outcomes[-1] == "retry":
            _make_due(database)
            outcomes += [a.outcome for a in _deliver(database, settings)]
        assert outcomes == ["retry", "retry", "failed"]
        [d] = _deliveries(client, webhook_id, status="failed")
        assert d["attempts"] == 3 and d["next_attempt_at"] is None and d["finished_at"]


def test_a_lease_keeps_a_second_deliverer_off_until_it_runs_out(client, database, settings,
                                                                fleet, receiver):
    _create(client, receiver.url)
    client.post(f"/api/v1/faults/{fleet['open_fault_id']}/acknowledge", headers=ADMIN)
    with database.write() as session:  # a deliverer claims, then dies before sending
        assert repository.claim_next(session, "dead-deliverer", utcnow(), 60.0) is not None
    assert _deliver(database, settings, "deliverer-b") == []
    with database.write() as session:  # its lease runs out
        session.execute(update(WebhookDelivery).values(
            lease_until=utcnow() - dt.timedelta(seconds=1)))
    assert [a.outcome for a in _deliver(database, settings, "deliverer-b")] == ["delivered"]
    assert len(receiver.received) == 1


def test_concurrent_deliverers_send_each_delivery_once(client, database, settings, fleet,
                                                       receiver):
    for n in range(3):
        _create(client, receiver.url, secret=f"{SECRET}-{n}")
    fault_id = fleet["open_fault_id"]
    client.post(f"/api/v1/faults/{fault_id}/acknowledge", headers=ADMIN)
    client.post(f"/api/v1/faults/{fault_id}/resolve", headers=ADMIN)
    threads = [threading.Thread(target=_deliver, args=(database, settings, f"d{k}"))
               for k in range(3)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    got = receiver.delivered()
    assert len(got) == 6 and len({r.body["delivery_id"] for r in got}) == 6
    for hook_secret in {f"{SECRET}-{n}" for n in range(3)}:  # in order per webhook
        events = [r.body["event"] for r in got if r.signed_with(hook_secret)]
        assert events == ["fault.acknowledged", "fault.resolved"]


def _silence(client, vehicle_id: str, minutes: float) -> dict:
    response = client.put(f"/api/v1/vehicles/{vehicle_id}/silence", headers=ADMIN, json={
        "until": (utcnow() + dt.timedelta(minutes=minutes)).isoformat(), "note": "workshop"})
    assert response.status_code == 200, response.text
    return response.json()


def test_a_silence_holds_notifications_until_it_is_lifted(client, database, settings, fleet,
                                                          receiver):
    webhook_id = _create(client, receiver.url)
    silence = _silence(client, "zafira-001", 60)
    assert silence["active"] and silence["note"] == "workshop"
    client.post(f"/api/v1/faults/{fleet['open_fault_id']}/acknowledge", headers=ADMIN)
    assert _deliver(database, settings) == []
    [held] = _deliveries(client, webhook_id)
    assert held["held"] and held["status"] == "pending"
    assert client.get("/api/v1/vehicles/zafira-001/silence",
                      headers=ADMIN).json()["held_deliveries"] == 1
    assert client.delete("/api/v1/vehicles/zafira-001/silence", headers=ADMIN).status_code == 204
    assert [a.outcome for a in _deliver(database, settings)] == ["delivered"]
    assert [r.body["event"] for r in receiver.received] == ["fault.acknowledged"]


@pytest.mark.slow
def test_a_fault_announced_before_a_silence_still_gets_its_resolution(
        client, database, settings, fleet, receiver):
    _create(client, receiver.url)
    fault_id = fleet["open_fault_id"]
    client.post(f"/api/v1/faults/{fault_id}/acknowledge", headers=ADMIN)
    assert [a.outcome for a in _deliver(database, settings)] == ["delivered"]  # announced
    _silence(client, "zafira-001", 60)
    client.post(f"/api/v1/faults/{fault_id}/resolve", headers=ADMIN)
    assert _deliver(database, settings) == []
    client.delete("/api/v1/vehicles/zafira-001/silence", headers=ADMIN)
    assert [a.outcome for a in _deliver(database, settings)] == ["delivered"]
    assert [r.body["event"] for r in receiver.received] == ["fault.acknowledged",
                                                            "fault.resolved"]


def test_a_fault_unannounced_and_resolved_during_a_silence_is_dropped(
        client, database, settings, fleet, receiver):
    webhook_id = _create(client, receiver.url)
    fault_id = fleet["open_fault_id"]
    _silence(client, "zafira-001", 60)
    client.post(f"/api/v1/faults/{fault_id}/acknowledge", headers=ADMIN)
    client.post(f"/api/v1/faults/{fault_id}/resolve", headers=ADMIN)
    client.delete("/api/v1/vehicles/zafira-001/silence", headers=ADMIN)
    assert [a.outcome for a in _deliver(database, settings)] == ["dropped", "dropped"]
    assert receiver.received == []
    assert [(d["status"], d["held"]) for d in _deliveries(client, webhook_id)] == [
        ("dropped", True)] * 2


@pytest.mark.parametrize("until, field", [
    ("2026-12-18T17:00:00", "until"),  # no time zone
    ("2020-01-01T00:00:00Z", "until"),  # past
    ("2999-01-01T00:00:00Z", "until"),  # beyond 90 days
])
def test_invalid_silences_name_the_field(client, fleet, until, field):
    response = client.put("/api/v1/vehicles/zafira-001/silence", headers=ADMIN,
                          json={"until": until})
    assert response.status_code == 422 and error_of(response)["field"] == field
    unknown = client.put("/api/v1/vehicles/nope/silence", headers=ADMIN, json={
        "until": (utcnow() + dt.timedelta(hours=1)).isoformat()})
    assert unknown.status_code == 404


def _gauges(client, name: str) -> dict[tuple, float]:
    families = text_string_to_metric_families(client.get("/metrics", headers=ADMIN).text)
    return {tuple(sorted(s.labels.items())): s.value
            for f in families if f.name == name for s in f.samples}


@pytest.mark.slow
def test_metrics_count_open_faults_by_severity_and_deliveries_by_outcome(
        client, database, settings, fleet):
    faults = _gauges(client, "ridewatch_open_faults")
    assert len(faults) == 3 * 4 * 2 and sum(faults.values()) == 1  # the resolved one is not
    key = (("kind", "tyre_under_inflation"), ("position", "front_left"),
           ("severity", "critical"))
    assert faults[key] == 1
    assert not any("vehicle_id" in dict(k) for k in faults)
    with receiving(answers=[500]) as receiver:
        _create(client, receiver.url)
        client.post(f"/api/v1/faults/{fleet['open_fault_id']}/acknowledge", headers=ADMIN)
        _deliver(database, settings)
        assert _gauges(client, "ridewatch_webhook_deliveries") == {
            (("outcome", "pending"),): 1, (("outcome", "delivered"),): 0,
            (("outcome", "failed"),): 0, (("outcome", "dropped"),): 0}
        _make_due(database)
        _deliver(database, settings)
    assert _gauges(client, "ridewatch_webhook_deliveries")[(("outcome", "delivered"),)] == 1
    client.post(f"/api/v1/faults/{fleet['open_fault_id']}/resolve", headers=ADMIN)
    assert sum(_gauges(client, "ridewatch_open_faults").values()) == 0


#: Bound of the waits on a receiver (a condition is awaited; this only turns a hang into a
#: failure; a deliverer process needs seconds to import on a loaded machine).
PROCESS_WAIT_S = 120.0


@pytest.mark.slow
def test_serve_delivers_in_process(database_url, database, receiver):
    fleet = seed_example(database)
    env = {"RIDEWATCH_WEBHOOK_ALLOW_PRIVATE": "true", "RIDEWATCH_WEBHOOK_POLL_INTERVAL_S": "0.1"}
    with serving(database_url, extra_env=env) as base:
        created = httpx.post(f"{base}/api/v1/webhooks", headers=ADMIN, json={
            "url": receiver.url, "events": ["fault.acknowledged"], "secret": SECRET})
        assert created.status_code == 201, created.text
        acknowledged = httpx.post(f"{base}/api/v1/faults/{fleet['open_fault_id']}/acknowledge",
                                  headers=ADMIN)
        assert acknowledged.status_code == 200
        [got] = receiver.wait_for(1, PROCESS_WAIT_S)
    assert got.signed_with(SECRET) and got.body["fault"]["status"] == "acknowledged"


@pytest.mark.slow
def test_a_deliverer_killed_mid_delivery_and_a_receiver_down_lose_nothing(
        client, database_url, database, fleet):
    """`ridewatch webhooks deliver` is SIGKILLed while the receiver holds its first request;
    the receiver then fails twice more and heals; a second deliverer takes the lease over once
    it runs out and delivers both notifications, in order."""
    env = {**os.environ, "RIDEWATCH_DATABASE_URL": database_url,
           "RIDEWATCH_WEBHOOK_ALLOW_PRIVATE": "true", "RIDEWATCH_WEBHOOK_TIMEOUT_S": "2",
           "RIDEWATCH_WEBHOOK_LEASE_S": "3", "RIDEWATCH_WEBHOOK_RETRY_BASE_S": "0.2",
           "RIDEWATCH_WEBHOOK_POLL_INTERVAL_S": "0.1"}
    hang = threading.Event()
    with receiving(answers=[500, 500, 500], hold_first=hang) as receiver:
        webhook_id = _create(client, receiver.url)
        fault_id = fleet["open_fault_id"]
        client.post(f"/api/v1/faults/{fault_id}/acknowledge", headers=ADMIN)
        client.post(f"/api/v1/faults/{fault_id}/resolve", headers=ADMIN)
        first = subprocess.Popen([RIDEWATCH, "webhooks", "deliver"], env=env,
                                 stderr=subprocess.DEVNULL)
        try:
            receiver.wait_until_received(1, PROCESS_WAIT_S)
        finally:
            first.kill()
            first.wait()
        [held] = [d for d in _deliveries(client, webhook_id) if d["event"] == "fault.acknowledged"]
        assert held["status"] == "pending" and held["attempts"] == 0  # died before recording
        hang.set()
        second = subprocess.Popen([RIDEWATCH, "webhooks", "deliver"], env=env,
                                  stderr=subprocess.DEVNULL)
        try:
            got = receiver.wait_for(2, PROCESS_WAIT_S)
        finally:
            second.terminate()
            second.wait()
    delivered = receiver.delivered()
    assert [r.body["event"] for r in delivered] == ["fault.acknowledged", "fault.resolved"]
    assert len(got) >= 5  # the hung one, two more failures, then both
    statuses = {d["event"]: (d["status"], d["attempts"]) for d in _deliveries(client, webhook_id)}
    assert statuses == {"fault.acknowledged": ("delivered", 3), "fault.resolved": ("delivered", 1)}


def test_ids_beyond_the_columns_are_invalid_not_errors(client):
    huge = client.get(f"/api/v1/webhooks/{2**40}/deliveries", headers=ADMIN)
    assert huge.status_code == 422 and error_of(huge)["field"] == "path.webhook_id"
    before = client.get("/api/v1/webhooks/1/deliveries", headers=ADMIN,
                        params={"before": 2**70})
    assert before.status_code == 422 and error_of(before)["field"] == "query.before"
