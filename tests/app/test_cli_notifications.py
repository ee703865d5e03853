"""`ridewatch webhooks ...` and `vehicles silence|unsilence|event|events` on a real database,
SQLite and PostgreSQL, with a real receiver on loopback."""

from __future__ import annotations

import datetime as dt
import json

import pytest
from webhook_receiver import receiving

from app.models import utcnow
from app.tools.bench.dashboard import seed_example

SECRET = "a-receiver-secret-0123456789"


@pytest.fixture(autouse=True)
def _loopback_webhooks(monkeypatch):
    """Webhooks to the loopback receiver allowed (read when the first command reads its
    settings, after the ``cli`` fixture cleared them)."""
    monkeypatch.setenv("RIDEWATCH_WEBHOOK_ALLOW_PRIVATE", "true")


@pytest.mark.slow
def test_webhooks_and_maintenance_from_the_command_line(cli, database):
    fleet = seed_example(database)
    with receiving() as receiver:
        status, out, _ = cli("webhooks", "add", receiver.url, "--event", "fault.resolved",
                             "--secret", SECRET)
        assert status == 0
        webhook_id = int(out)
        status, out, _ = cli("webhooks", "list", "--json")
        [hook] = [json.loads(line) for line in out.splitlines()]
        assert (hook["webhook_id"], hook["events"]) == (webhook_id, ["fault.resolved"])
        status, out, _ = cli("vehicles", "event", "zafira-001", "--kind", "tyre_inflated",
                             "--position", "front_left", "--note", "2.3 bar", "--json")
        assert status == 0 and json.loads(out)["resolved_faults"] == [fleet["open_fault_id"]]
        status, out, _ = cli("webhooks", "deliver", "--until-idle")
        assert status == 0 and out.startswith("1 delivered")
        [got] = receiver.delivered()
        assert got.signed_with(SECRET) and got.body["fault"]["resolution"] == "maintenance"
    status, out, _ = cli("webhooks", "deliveries", str(webhook_id), "--json")
    assert [json.loads(line)["status"] for line in out.splitlines()] == ["delivered"]
    status, out, _ = cli("vehicles", "events", "zafira-001")
    assert status == 0 and "tyre_inflated" in out and "2.3 bar" in out
    until = (utcnow() + dt.timedelta(hours=2)).isoformat()
    status, out, _ = cli("vehicles", "silence", "zafira-001", "--until", until)
    assert status == 0 and "silenced until" in out
    assert cli("vehicles", "unsilence", "zafira-001")[0] == 0
    assert cli("webhooks", "delete", str(webhook_id))[0] == 0


def test_command_line_errors_are_one_line(cli, database):
    seed_example(database)
    status, _, err = cli("vehicles", "event", "zafira-001", "--kind", "damper_replaced")
    assert status == 2 and err.strip().count("\n") == 0 and "position" in err
    status, _, err = cli("vehicles", "silence", "zafira-001", "--until", "tomorrow")
    assert status == 2 and "until" in err
    status, _, err = cli("webhooks", "delete", "99")
    assert status == 2 and "no webhook 99" in err
    status, _, err = cli("webhooks", "add", "ftp://127.0.0.1/x", "--secret", SECRET)
    assert status == 2 and "url" in err


@pytest.mark.slow
def test_result_commands_answer_json(cli, database):
    """--json gives what the services hold: the webhook the list shows, the silence the API's
    `GET .../silence` reads, the deliverer's outcomes as the deliveries record them."""
    from app.webhooks import service

    fleet = seed_example(database)
    with receiving() as receiver:
        status, out, _ = cli("webhooks", "add", receiver.url, "--secret", SECRET, "--json")
        webhook_id = json.loads(out)["webhook_id"]
        status, out, _ = cli("webhooks", "list", "--json")
        assert status == 0 and [json.loads(line)["webhook_id"] for line in out.splitlines()] == [
            webhook_id]
        assert cli("vehicles", "event", "zafira-001", "--kind", "tyre_inflated", "--position",
                   "front_left")[0] == 0
        status, out, _ = cli("webhooks", "deliver", "--until-idle", "--json")
        delivered = json.loads(out)
        assert status == 0 and len(receiver.delivered()) == 1
    with database.read() as session:
        recorded = service.deliveries(session, webhook_id, None, 100, None).items
    assert delivered == {"attempts": len(recorded), "outcomes": {"delivered": len(recorded)}}
    assert [d.fault_id for d in recorded] == [fleet["open_fault_id"]]
    until = (utcnow() + dt.timedelta(hours=2)).isoformat()
    status, out, _ = cli("vehicles", "silence", "zafira-001", "--until", until, "--note", "MOT",
                         "--json")
    with database.read() as session:
        stored = service.silence_out(session, "zafira-001")
    assert status == 0 and json.loads(out) == json.loads(stored.model_dump_json())
    assert stored.note == "MOT" and stored.active
    status, out, _ = cli("vehicles", "unsilence", "zafira-001", "--json")
    assert json.loads(out) == {"vehicle_id": "zafira-001", "silenced": False}
    assert cli("vehicles", "unsilence", "zafira-001")[0] == 2  # it is gone
    status, out, _ = cli("webhooks", "delete", str(webhook_id), "--json")
    assert json.loads(out) == {"webhook_id": webhook_id, "deleted": True}
    assert cli("webhooks", "list", "--json")[1] == ""
