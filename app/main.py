"""The FastAPI application: ``create_app(settings)``; ``ridewatch serve`` runs it under uvicorn.

At start-up the app refuses to run on a database whose schema is not at the
migrations' head (the error says to run ``ridewatch db upgrade``).
"""

from __future__ import annotations

import contextlib

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from app.analysis.endpoints import router as analysis_router
from app import web
from app.api.body import DOCUMENTED_MODELS
from app.api.errors import install_error_handlers
from app.dashboard.endpoints import router as dashboard_router
from app.auth.endpoints import router as credentials_router
from app.auth.service import hash_token
from app.core import migrations
from app.core.config import Settings, get_settings
from app.core.db import Database
from app.core.ratelimit import TokenBucket
from app.health.endpoints import router as health_router
from app.ingest.endpoints import router as ingest_router
from app.maintenance.endpoints import router as maintenance_router
from app.jobs.endpoints import router as jobs_router
from app.ops import metrics as ops_metrics
from app.ops.middleware import RequestMiddleware
from app.schemas import ErrorBody
from app.vehicles.endpoints import router as vehicles_router
from app.webhooks.endpoints import router as webhooks_router


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    database = Database.from_url(settings.database_url, settings.db_lock_timeout_s)

    @contextlib.asynccontextmanager
    async def lifespan(_: FastAPI):
        migrations.require_head(database.engine)
        yield
        database.dispose()

    app = FastAPI(title="ridewatch", version="1",
                  summary="Condition monitoring of suspensions and tyres: gateway ingestion.",
                  lifespan=lifespan)
    app.state.settings = settings
    app.state.database = database
    app.state.admin_token_hash = (hash_token(settings.admin_token.get_secret_value())
                                  if settings.admin_token else None)
    app.state.upload_limiter = TokenBucket(settings.rate_limit_per_s, settings.rate_limit_burst)
    install_error_handlers(app, settings.retry_after_s)
    for router in (ingest_router, vehicles_router, analysis_router, health_router,
                   dashboard_router, ops_metrics.router, jobs_router, credentials_router,
                   webhooks_router, maintenance_router):
        app.include_router(router)
    web.install(app)
    app.state.metrics = ops_metrics.Metrics(database)
    app.add_middleware(RequestMiddleware, metrics=app.state.metrics,
                       admin_token=settings.admin_token)
    app.openapi = lambda: _openapi(app)
    return app


def _openapi(app: FastAPI) -> dict:
    """FastAPI's schema plus the models of bodies that routes read themselves."""
    if app.openapi_schema is None:
        schema = get_openapi(title=app.title, version=app.version, summary=app.summary,
                             routes=app.routes)
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        for model in (*DOCUMENTED_MODELS.values(), ErrorBody):
            model_schema = model.model_json_schema(ref_template="#/components/schemas/{model}")
            components.update(model_schema.pop("$defs", {}))
            components[model.__name__] = model_schema
        app.openapi_schema = schema
    return app.openapi_schema
