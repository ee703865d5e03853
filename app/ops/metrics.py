"""Prometheus metrics at ``GET /metrics`` (reader key): requests, latency, batches, analysis lag.

* ``ridewatch_http_requests_total{method, route, status}``: requests answered, by the route's
  path template (``/api/v1/vehicles/{vehicle_id}``; ``unmatched`` for unknown paths, so a
  scanner cannot blow up the label set).
* ``ridewatch_http_request_duration_seconds{method, route}``: latency histogram.
* ``ridewatch_batches_total{outcome}``: uploads answered ``stored`` (201) or ``duplicate`` (200).
* ``ridewatch_upload_rejections_total{code}``: uploads refused, by the error body's ``code``
  (:mod:`app.core.errors`: ``unauthorized``, ``forbidden``, ``invalid``, ``conflict``,
  ``payload_too_large``, ``unsupported_media_type``, ``request_timeout``, ``rate_limited``,
  ``unavailable``; ``http_<status>`` for an answer without one).
* ``ridewatch_analysis_lag_seconds{vehicle_id}``: data time stored but not yet analysed,
  ``pending_until - analyzed_through`` (0 when nothing is pending), and
  ``ridewatch_analysis_pending_batches{vehicle_id}``: batches waiting for the analysis;
  both read from the database at scrape time, so they are the fleet's, not one process's.
* ``ridewatch_analysis_windows_total{reason}``: windows the online analysis analysed, ``ok``
  (usable) or the reason one was set aside (``stationary``, ``no_speed``, ``transient``, ...;
  :mod:`detectors.windows`), summed over the fleet from ``analysis_window_counts`` at scrape
  time (a re-analysis job counts none).
* ``ridewatch_database_up``: 1 if that read succeeded.
* ``ridewatch_open_faults{kind, position, severity}``: open and acknowledged faults of each
  vehicle's active version, every combination present (0 when none), no per-vehicle label;
* ``ridewatch_webhook_deliveries{outcome}``: the outbox by status, pending, delivered, failed
  (given up), dropped (held by a silence for a fault resolved meanwhile); whichever process
  delivered them. Both are read from the database at scrape time too.

prometheus_client's standard collectors: ``process_*`` (CPU, memory, open files, start time),
``python_gc_*`` and ``python_info``.

Several uvicorn workers: with ``PROMETHEUS_MULTIPROC_DIR`` set (``ridewatch serve`` sets it
to a fresh directory when ``--workers`` > 1), each worker writes its counters to files there
and a scrape, answered by any worker, sums them (prometheus_client's multiprocess mode). The
standard collectors then describe the worker that answered the scrape (their figures cannot be
summed over processes; prometheus_client has no multiprocess form of them).
"""

from __future__ import annotations

import collections
import datetime as dt
import os
import tempfile
import typing
from pathlib import Path

from fastapi import APIRouter, Request, Response
from prometheus_client import (
    CONTENT_TYPE_LATEST,
    GC_COLLECTOR,
    PLATFORM_COLLECTOR,
    PROCESS_COLLECTOR,
    CollectorRegistry,
    Counter,
    Histogram,
    generate_latest,
)
from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily
from prometheus_client.multiprocess import MultiProcessCollector
from sqlalchemy import func, select

from app.analysis.repository import OPEN_STATUSES
from app.analysis.severity import SEVERITIES, severity
from app.api.deps import Reader
from app.api.errors import error_responses
from app.core.db import Database
from app.core.errors import Unavailable
from app.models import AnalysisWindowCount, AnalysisWork, DetectorStateRecord, Fault, Vehicle
from app.webhooks import repository as webhook_repository
from app.webhooks.schemas import DeliveryStatus
from detectors.vocabulary import FAULT_KIND_NAMES
from model.parameters import CORNERS

MULTIPROCESS_ENV = "PROMETHEUS_MULTIPROC_DIR"
#: Latency buckets, s: an upload takes milliseconds; a re-analysis request may take seconds.
LATENCY_BUCKETS_S = (0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5, 5.0, 10.0)
UPLOAD_ROUTE = "/api/v1/ingest/batches"
_UPLOAD_OUTCOMES = {201: "stored", 200: "duplicate"}


def prepare_multiprocess(workers: int) -> None:
    """Before uvicorn starts ``workers`` processes: give them one metrics directory, emptied of a
    previous run's files (a fresh temporary one unless ``PROMETHEUS_MULTIPROC_DIR`` is set)."""
    directory = os.environ.get(MULTIPROCESS_ENV)
    if directory:
        for stale in Path(directory).glob("*.db"):
            stale.unlink()
    elif workers > 1:
        os.environ[MULTIPROCESS_ENV] = tempfile.mkdtemp(prefix="ridewatch-metrics-")


class Metrics:
    """The app's metrics. Counters live in a registry of the app's own (one process), or in
    prometheus_client's multiprocess files when ``PROMETHEUS_MULTIPROC_DIR`` is set."""

    def __init__(self, database: Database):
        self.multiprocess = bool(os.environ.get(MULTIPROCESS_ENV))
        self.registry = None if self.multiprocess else CollectorRegistry()
        self.requests = Counter("ridewatch_http_requests", "HTTP requests answered.",
                                ["method", "route", "status"], registry=self.registry)
        self.latency_s = Histogram("ridewatch_http_request_duration_seconds",
                                   "Time from request to the end of the response, s.",
                                   ["method", "route"], buckets=LATENCY_BUCKETS_S,
                                   registry=self.registry)
        self.batches = Counter("ridewatch_batches", "Uploaded batches by outcome.",
                               ["outcome"], registry=self.registry)
        self.upload_rejections = Counter("ridewatch_upload_rejections",
                                         "Uploads refused, by the error body's code.",
                                         ["code"], registry=self.registry)
        self.analysis = AnalysisLagCollector(database)
        self.alerts = AlertsCollector(database)

    def observe(self, method: str, route: str, status: int, duration_s: float,
                error_code: str | None = None) -> None:
        """Count one answered request; ``error_code``: its error body's code, if it has one."""
        self.requests.labels(method, route, str(status)).inc()
        self.latency_s.labels(method, route).observe(duration_s)
        if route == UPLOAD_ROUTE and method == "POST":
            if status in _UPLOAD_OUTCOMES:
                self.batches.labels(_UPLOAD_OUTCOMES[status]).inc()
            elif status >= 400:
                self.upload_rejections.labels(error_code or f"http_{status}").inc()

    def exposition(self) -> bytes:
        """The text exposition format: this app's (or all workers') counters and the DB gauges."""
        registry = self.registry
        if self.multiprocess:
            registry = CollectorRegistry()
            MultiProcessCollector(registry)
        scraped = CollectorRegistry()
        for collector in (self.analysis, self.alerts, PROCESS_COLLECTOR, PLATFORM_COLLECTOR,
                          GC_COLLECTOR):
            scraped.register(collector)
        return generate_latest(registry) + generate_latest(scraped)


class AnalysisLagCollector:
    """Per-vehicle analysis lag and backlog, and the fleet's windows analysed by reason, read
    from the database at each scrape."""

    def __init__(self, database: Database):
        self.database = database

    def collect(self):
        up = GaugeMetricFamily("ridewatch_database_up",
                               "1 if the database answered the metrics query.")
        lag = GaugeMetricFamily("ridewatch_analysis_lag_seconds",
                                "Data time stored but not yet analysed (pending_until - "
                                "analyzed_through), s.", labels=["vehicle_id"])
        pending = GaugeMetricFamily("ridewatch_analysis_pending_batches",
                                    "Batches waiting for the analysis.", labels=["vehicle_id"])
        windows = CounterMetricFamily("ridewatch_analysis_windows",
                                      "Windows analysed: ok, or the reason one was set aside.",
                                      labels=["reason"])
        try:
            with self.database.read() as session:
                rows = session.execute(
                    select(Vehicle.vehicle_id, AnalysisWork.pending_from,
                           AnalysisWork.pending_until, AnalysisWork.pending_batches,
                           DetectorStateRecord.analyzed_through)
                    .outerjoin(AnalysisWork, AnalysisWork.vehicle_id == Vehicle.vehicle_id)
                    .outerjoin(DetectorStateRecord,
                               DetectorStateRecord.vehicle_id == Vehicle.vehicle_id)
                    .order_by(Vehicle.vehicle_id)).all()
                by_reason = session.execute(
                    select(AnalysisWindowCount.reason, func.sum(AnalysisWindowCount.windows))
                    .group_by(AnalysisWindowCount.reason)
                    .order_by(AnalysisWindowCount.reason)).all()
        except Unavailable:
            up.add_metric([], 0.0)
            yield up
            return
        up.add_metric([], 1.0)
        for vehicle_id, pending_from, pending_until, batches, analyzed_through in rows:
            lag.add_metric([vehicle_id], analysis_lag_s(pending_from, pending_until,
                                                        analyzed_through))
            pending.add_metric([vehicle_id], float(batches or 0))
        for reason, count in by_reason:
            windows.add_metric([reason], float(count))
        yield from (up, lag, pending, windows)


class AlertsCollector:
    """Open faults by kind, position and severity, and webhook deliveries by outcome, read
    from the database at each scrape (a failed read leaves them out; ``database_up`` tells)."""

    def __init__(self, database: Database):
        self.database = database

    def collect(self):
        faults = GaugeMetricFamily("ridewatch_open_faults",
                                   "Open and acknowledged faults (active versions).",
                                   labels=["kind", "position", "severity"])
        deliveries = GaugeMetricFamily("ridewatch_webhook_deliveries",
                                       "Webhook deliveries in the outbox by outcome.",
                                       labels=["outcome"])
        try:
            with self.database.read() as session:
                open_rows = session.execute(
                    select(Fault.kind, Fault.position, Fault.estimate)
                    .where(Fault.status.in_(OPEN_STATUSES),
                           Fault.detector_version == select(DetectorStateRecord.detector_version)
                           .where(DetectorStateRecord.vehicle_id == Fault.vehicle_id)
                           .scalar_subquery())).all()
                outcomes = webhook_repository.status_counts(session)
        except Unavailable:
            return
        counts = collections.Counter((kind, position, severity(kind, estimate))
                                     for kind, position, estimate in open_rows)
        for kind in FAULT_KIND_NAMES:
            for position in CORNERS:
                for level in SEVERITIES:
                    faults.add_metric([kind, position, level], counts[kind, position, level])
        for outcome in typing.get_args(DeliveryStatus):
            deliveries.add_metric([outcome], outcomes.get(outcome, 0))
        yield from (faults, deliveries)


def analysis_lag_s(pending_from: dt.datetime | None, pending_until: dt.datetime | None,
                   analyzed_through: dt.datetime | None) -> float:
    """Seconds of data time stored and not analysed: pending_until - max(analyzed_through,
    pending_from) when work is pending (from pending_from if never analysed), else 0."""
    if pending_until is None:
        return 0.0
    start = pending_from if analyzed_through is None else max(analyzed_through, pending_from)
    return max(0.0, (pending_until - start).total_seconds())


router = APIRouter(tags=["operations"])


@router.get("/metrics", summary="Prometheus metrics", response_class=Response,
            responses={200: {"content": {"text/plain": {"schema": {"type": "string"}}},
                             "description": "Prometheus text exposition format."},
                       **error_responses(401, 403, 503)})
def metrics(request: Request, _: Reader) -> Response:
    """Requests, latencies, batches stored and duplicated, analysis lag per vehicle, open
    faults by kind, position and severity, webhook deliveries by outcome."""
    return Response(request.app.state.metrics.exposition(), media_type=CONTENT_TYPE_LATEST)
