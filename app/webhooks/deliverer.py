"""The webhook deliverer: claim a due delivery from the outbox, POST it, record the outcome.

It runs as a thread inside ``ridewatch serve`` (unless ``RIDEWATCH_WEBHOOK_IN_PROCESS=false``)
and as ``ridewatch webhooks deliver`` processes; any number may run against one database, the
leases keep them off each other's rows (:func:`app.webhooks.repository.claim_next`).

One attempt:

1. claim (a short write transaction): the due delivery, leased for ``RIDEWATCH_WEBHOOK_LEASE_S``;
   a held one whose fault was resolved meanwhile is dropped there (:mod:`app.webhooks.service`);
2. outside any transaction: resolve and check the target (:mod:`app.webhooks.targets`), POST
   the body ``{"event", "delivery_id", "sent_at", "vehicle_id", "fault"}`` signed with
   ``X-Ridewatch-Signature: sha256=<hex HMAC-SHA256 of the body under the secret>``, within
   ``RIDEWATCH_WEBHOOK_TIMEOUT_S``, redirects not followed;
3. record (a short write transaction, only while the lease is still ours): ``delivered`` on a
   2xx answer; otherwise the next attempt waits ``base * 2^(attempts - 1)`` (at most
   ``RIDEWATCH_WEBHOOK_RETRY_MAX_S``), and a delivery still failing
   ``RIDEWATCH_WEBHOOK_RETRY_FOR_S`` after its first attempt is ``failed``.

At least once: a deliverer that dies between 2 and 3 leaves its lease to run out and the row
is sent again, with the same ``delivery_id`` for the receiver to recognise.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import hmac
import json
import logging
import threading
from dataclasses import dataclass

import httpx

from app.core.config import Settings
from app.core.db import Database
from app.models import WebhookDelivery, utcnow
from app.webhooks import repository, targets
from app.work.repository import runner_id

log = logging.getLogger(__name__)
USER_AGENT = "ridewatch-webhooks/1"
#: Longest error message kept per delivery (the column's size).
MAX_ERROR_CHARS = 500


@dataclass(frozen=True)
class Attempt:
    """What one attempt did: ``outcome`` delivered, retry, failed or dropped."""

    delivery_id: str
    outcome: str
    status_code: int | None = None
    error: str | None = None


def signature(secret: str, body: bytes) -> str:
    """The X-Ridewatch-Signature value: ``sha256=`` and the hex HMAC-SHA256 of the body."""
    return "sha256=" + hmac.new(secret.encode(), body, hashlib.sha256).hexdigest()


def body_of(delivery: WebhookDelivery, sent_at: dt.datetime) -> bytes:
    """The JSON body of one attempt: the stored payload with this attempt's ``sent_at``."""
    p = delivery.payload
    return json.dumps({"event": p["event"], "delivery_id": p["delivery_id"],
                       "sent_at": sent_at.isoformat(), "vehicle_id": p["vehicle_id"],
                       "fault": p["fault"]}, separators=(",", ":")).encode()


def retry_delay_s(attempts: int, settings: Settings) -> float:
    """Wait after the ``attempts``-th failed attempt: base * 2^(attempts - 1), capped."""
    return min(settings.webhook_retry_base_s * 2.0 ** (attempts - 1),
               settings.webhook_retry_max_s)


class Deliverer:
    """One deliverer on one database."""

    def __init__(self, database: Database, settings: Settings, deliverer_id: str | None = None):
        self.database = database
        self.settings = settings
        self.deliverer_id = deliverer_id or runner_id()
        self.client = httpx.Client(timeout=settings.webhook_timeout_s, follow_redirects=False,
                                   trust_env=False)

    def close(self) -> None:
        self.client.close()

    def run_once(self) -> Attempt | None:
        """One attempt at the next due delivery; None when nothing is due."""
        with self.database.write() as session:
            now = utcnow()
            delivery = repository.claim_next(session, self.deliverer_id, now,
                                             self.settings.webhook_lease_s)
            if delivery is None:
                return None
            if delivery.held and self._moot(session, delivery):
                repository.finish(session, delivery.id, self.deliverer_id, "dropped", now, {})
                return Attempt(str(delivery.delivery_id), "dropped")
            hook = repository.get_webhook(session, delivery.webhook_id)
            url, secret = hook.url, hook.secret
        status_code, error = self._send(delivery, url, secret)
        return self._record(delivery, status_code, error)

    def _moot(self, session, delivery: WebhookDelivery) -> bool:
        """A held notification of a fault resolved by now: dropped, unless it is the
        resolution of a fault the receiver was told of (:mod:`app.webhooks.service`)."""
        if repository.fault_status(session, delivery.fault_id) != "resolved":
            return False
        return delivery.event != "fault.resolved" or not repository.announced_before(
            session, delivery)

    def _send(self, delivery: WebhookDelivery, url: str, secret: str
              ) -> tuple[int | None, str | None]:
        """POST the delivery: (status code, None) on a 2xx, else (code or None, why)."""
        try:
            target = targets.resolve(url, self.settings.webhook_allow_private)
        except targets.TargetRefused as exc:
            return None, f"refused target: {exc}"
        body = body_of(delivery, utcnow())
        headers = {"Content-Type": "application/json", "User-Agent": USER_AGENT,
                   "X-Ridewatch-Event": delivery.event,
                   "X-Ridewatch-Delivery": str(delivery.delivery_id),
                   "X-Ridewatch-Signature": signature(secret, body)}
        try:
            response = self.client.send(targets.pinned_request(self.client, target, body,
                                                               headers))
            response.close()
        except httpx.HTTPError as exc:
            return None, f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        if response.is_success:
            return response.status_code, None
        if response.is_redirect:
            return response.status_code, ("redirect to "
                                          f"{response.headers.get('location', '?')} not followed")
        return response.status_code, f"HTTP {response.status_code}"

    def _record(self, delivery: WebhookDelivery, status_code: int | None,
                error: str | None) -> Attempt:
        now = utcnow()
        first = delivery.first_attempt_at or now
        attempts = delivery.attempts + 1
        values = {"attempts": attempts, "first_attempt_at": first, "last_attempt_at": now,
                  "last_status_code": status_code,
                  "last_error": error[:MAX_ERROR_CHARS] if error else None}
        ident = str(delivery.delivery_id)
        with self.database.write() as session:
            if error is None:
                repository.finish(session, delivery.id, self.deliverer_id, "delivered", now,
                                  values)
                return Attempt(ident, "delivered", status_code)
            retry_at = now + dt.timedelta(seconds=retry_delay_s(attempts, self.settings))
            if (retry_at - first).total_seconds() > self.settings.webhook_retry_for_s:
                repository.finish(session, delivery.id, self.deliverer_id, "failed", now,
                                  values)
                return Attempt(ident, "failed", status_code, error)
            repository.retry_later(session, delivery.id, self.deliverer_id, retry_at, values)
        return Attempt(ident, "retry", status_code, error)

    def run_until_idle(self) -> list[Attempt]:
        """Attempts until nothing is due now."""
        attempts = []
        while (attempt := self.run_once()) is not None:
            attempts.append(attempt)
        return attempts

    def run_forever(self, stop: threading.Event) -> None:
        """Attempts until ``stop`` is set, sleeping the poll interval when nothing is due. A
        failing step is logged; its lease runs out and the delivery is tried again."""
        log.info("webhook deliverer %s started", self.deliverer_id)
        while not stop.is_set():
            try:
                attempt = self.run_once()
            except Exception:  # noqa: BLE001 - keep delivering; the lease runs out, retried
                log.exception("webhook delivery step failed")
                attempt = None
            if attempt is None:
                stop.wait(self.settings.webhook_poll_interval_s)
            elif attempt.outcome != "delivered":
                log.info("webhook delivery %s: %s %s", attempt.delivery_id, attempt.outcome,
                         attempt.error or "")


def start_thread(settings: Settings) -> tuple[threading.Thread, threading.Event]:
    """A daemon thread running a deliverer on its own engine; set the event to stop it."""
    stop = threading.Event()
    deliverer = Deliverer(Database.from_url(settings.database_url, settings.db_lock_timeout_s),
                          settings)

    def run() -> None:
        try:
            deliverer.run_forever(stop)
        finally:
            deliverer.close()
            deliverer.database.dispose()

    thread = threading.Thread(target=run, name="ridewatch-webhooks", daemon=True)
    thread.start()
    return thread, stop
