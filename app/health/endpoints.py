"""GET /livez (the process answers) and /readyz (database reachable, schema at head)."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel

from app.api.deps import DatabaseDep
from app.api.errors import error_responses
from app.core import migrations
from app.core.errors import SchemaOutOfDate, Unavailable

router = APIRouter(tags=["health"])


class Health(BaseModel):
    status: str
    schema_revision: str | None = None


@router.get("/livez", response_model=Health, summary="Liveness")
async def livez() -> Health:
    return Health(status="alive")


@router.get("/readyz", response_model=Health, summary="Readiness",
            responses=error_responses(503))
def readyz(database: DatabaseDep) -> Health:
    """Ready when the database answers and its schema is at the migrations' head."""
    try:
        migrations.require_head(database.engine)
    except SchemaOutOfDate as exc:
        raise Unavailable(str(exc)) from exc
    return Health(status="ready", schema_revision=migrations.head_revision())
