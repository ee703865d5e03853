"""The analysis worker loop: claim a vehicle's pending data, analyse it, repeat.

It runs as a thread inside ``ridewatch serve`` (unless RIDEWATCH_WORKER_IN_PROCESS=false) and as
``ridewatch worker`` processes; any number may run against one database, the claims keep them
off each other's vehicles (:mod:`app.analysis.step`). The thread inside ``serve`` also takes
over re-analysis jobs whose runner died (a killed ``serve``), when jobs run in the service
(RIDEWATCH_REANALYSIS_IN_PROCESS), as the claims of dead workers are taken over.
"""

from __future__ import annotations

import logging
import threading
import time

from app.analysis.config import WorkerSettings
from app.analysis.step import StepOutcome, analyse_next
from app.core.db import Database
from app.jobs import service as jobs
from app.jobs.config import ReanalysisSettings
from app.work.repository import runner_id as new_worker_id

log = logging.getLogger(__name__)




class AnalysisWorker:
    """One worker on one database."""

    def __init__(self, database: Database, settings: WorkerSettings | None = None,
                 worker_id: str | None = None):
        self.database = database
        self.settings = settings or WorkerSettings()
        self.worker_id = worker_id or new_worker_id()

    def run_once(self) -> StepOutcome | None:
        """One step on the vehicle waiting longest; None when nothing is pending."""
        return analyse_next(self.database, self.worker_id, self.settings.stale_after_s,
                            self.settings.max_windows_per_claim)

    def run_until_idle(self) -> list[StepOutcome]:
        """Steps until no vehicle has pending data (or all pending ones are claimed by others)."""
        outcomes = []
        while (outcome := self.run_once()) is not None:
            outcomes.append(outcome)
        return outcomes

    def run_forever(self, stop: threading.Event,
                    reanalysis: ReanalysisSettings | None = None) -> None:
        """Steps until ``stop`` is set, sleeping ``poll_interval_s`` when idle. A step that fails
        is logged; its claim goes stale and is retried. With ``reanalysis`` (jobs run in this
        process), re-analysis jobs whose runner died are taken over every quarter of their
        stale limit."""
        log.info("analysis worker %s started", self.worker_id)
        swept = -float("inf")
        while not stop.is_set():
            if reanalysis is not None and (
                    time.monotonic() - swept >= reanalysis.stale_after_s / 4):
                swept = time.monotonic()
                try:
                    for job_id in jobs.take_over_orphaned_jobs(self.database, reanalysis):
                        log.info("taking over re-analysis job %d (its runner died)", job_id)
                except Exception:  # noqa: BLE001 - keep the worker alive; swept again later
                    log.exception("taking over re-analysis jobs failed")
            try:
                outcome = self.run_once()
            except Exception:  # noqa: BLE001 - keep the worker alive; the claim is retried
                log.exception("analysis step failed")
                outcome = None
            if outcome is None:
                stop.wait(self.settings.poll_interval_s)
            elif outcome.stored and outcome.windows:
                log.info("%s analysed %d windows through %s", outcome.vehicle_id,
                         outcome.windows, outcome.analyzed_through)


def start_thread(database_url: str, settings: WorkerSettings | None = None
                 ) -> tuple[threading.Thread, threading.Event]:
    """A daemon thread running a worker on its own engine; set the event to stop it."""
    stop = threading.Event()
    worker = AnalysisWorker(Database.from_url(database_url), settings)

    reanalysis = ReanalysisSettings()

    def run() -> None:
        try:
            worker.run_forever(stop, reanalysis if reanalysis.in_process else None)
        finally:
            worker.database.dispose()

    thread = threading.Thread(target=run, name="ridewatch-analysis", daemon=True)
    thread.start()
    return thread, stop
