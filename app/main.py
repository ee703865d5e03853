"""The FastAPI application: ``create_app(settings)``; ``ridewatch serve`` runs it under uvicorn.

At start-up the app refuses to run on a database whose schema is not at the
migrations' head (the error says to run ``ridewatch db upgrade``).
"""

from __future__ import annotations

import contextlib

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from app import web
from app.analysis.endpoints import router as analysis_router
from app.api.body import DOCUMENTED_MODELS
from app.api.errors import install_error_handlers
from app.auth.endpoints import router as credentials_router
from app.auth.service import hash_token
from app.core import migrations
from app.core.config import Settings, get_settings
from app.core.db import Database
from app.core.ratelimit import TokenBucket
from app.dashboard.endpoints import router as dashboard_router
from app.export.endpoints import router as export_router
from app.health.endpoints import router as health_router
from app.ingest.endpoints import router as ingest_router
from app.jobs.endpoints import router as jobs_router
from app.maintenance.endpoints import router as maintenance_router
from app.ops import metrics as ops_metrics
from app.ops.middleware import RequestMiddleware
from app.schemas import ErrorBody
from app.vehicles.endpoints import router as vehicles_router
from app.web import docs
from app.webhooks.endpoints import router as webhooks_router

#: What the API is, shown at the top of /docs and /redoc.
DESCRIPTION = """\
Gateways upload their cars' sensor streams (**ingest**, with a device token); the service
analyses them against a 7-DOF ride model and keeps each corner's health, faults and trends.
Operators read them with a **reader** API key and act with an **admin** key
(`Authorization: Bearer <key>`).

Errors are `{"error": {"code", "message", "field"}}`, `field` naming the bad input.
"""
#: One entry per tag the routes use: /docs groups the operations under these.
TAGS = [{"name": name, "description": description} for name, description in {
    "ingest": "Gateways upload batches of samples (device token; the gateway protocol v1, "
              "fixed).",
    "vehicles": "Register vehicles and their sensor nodes, change calibrations, issue device "
                "tokens, decommission (admin).",
    "analysis": "A vehicle's health (per corner ratios, peaks, prognosis) and faults; baseline "
                "reset (admin).",
    "dashboard": "Fleet overview, faults across the fleet with their evidence, acknowledge and "
                 "resolve (admin), trends and data coverage.",
    "export": "A vehicle's stored samples, analysis windows and faults over a data-time range, "
              "streamed as CSV or Parquet.",
    "reanalysis": "Re-analysis of stored data under a new detector version (admin).",
    "credentials": "API keys and device tokens: list, create, revoke, rotate (admin).",
    "webhooks": "Notifications of fault changes to HTTP receivers, signed, retried, in order per "
                "vehicle (admin).",
    "maintenance": "Maintenance events (a tyre inflated, a damper replaced): they resolve the "
                   "matching faults and relearn the corner's baseline (admin).",
    "operations": "Prometheus metrics (reader).",
    "health": "Liveness and readiness probes (no credential).",
}.items()]


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    database = Database.from_url(settings.database_url, settings.db_lock_timeout_s)

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI):
        migrations.require_head(database.engine)
        yield
        database.dispose()

    app = FastAPI(title="ridewatch", version="1",
                  summary="Condition monitoring of suspensions and tyres: ingestion, analysis, "
                          "fleet dashboard, export and administration.",
                  description=DESCRIPTION, openapi_tags=TAGS, docs_url=None, redoc_url=None,
                  lifespan=lifespan)
    app.state.settings = settings
    app.state.database = database
    app.state.admin_token_hash = (hash_token(settings.admin_token.get_secret_value())
                                  if settings.admin_token else None)
    app.state.upload_limiter = TokenBucket(settings.rate_limit_per_s, settings.rate_limit_burst)
    install_error_handlers(app, settings.retry_after_s)
    for router in (ingest_router, vehicles_router, analysis_router, health_router,
                   dashboard_router, export_router, ops_metrics.router, jobs_router,
                   credentials_router, webhooks_router, maintenance_router):
        app.include_router(router)
    web.install(app)
    docs.install(app)
    app.state.metrics = ops_metrics.Metrics(database)
    app.add_middleware(RequestMiddleware, metrics=app.state.metrics,
                       admin_token=settings.admin_token)
    app.openapi = lambda: _openapi(app)
    return app


def _openapi(app: FastAPI) -> dict:
    """FastAPI's schema plus the models of bodies that routes read themselves."""
    if app.openapi_schema is None:
        schema = get_openapi(title=app.title, version=app.version, summary=app.summary,
                             description=app.description, tags=app.openapi_tags,
                             routes=app.routes)
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        for model in (*DOCUMENTED_MODELS.values(), ErrorBody):
            model_schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
            components.update(model_schema.pop("$defs", {}))
            components[model.__name__] = model_schema
        app.openapi_schema = schema
    return app.openapi_schema
