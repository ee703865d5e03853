"""POST /api/v1/reanalysis (start a job) and GET /api/v1/reanalysis/{job_id} (its status); admin."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, BackgroundTasks, Path

from app.api.body import json_body, request_body
from app.api.deps import Admin, ReadSession, SettingsDep, WriteSession, admin
from app.api.errors import error_responses
from app.jobs import service
from app.jobs.config import ReanalysisSettings
from app.jobs.schemas import JobAccepted, JobOut, ReanalysisIn

router = APIRouter(prefix="/api/v1/reanalysis", tags=["reanalysis"])
#: A job names at most every vehicle: 1 MiB holds some 15 000 vehicle ids.
REANALYSIS_MAX_BODY_BYTES = 1024 * 1024


@router.post("", status_code=202, response_model=JobAccepted, summary="Start a re-analysis",
             responses=error_responses(401, 403, 408, 413, 415, 422, 503),
             openapi_extra=request_body(ReanalysisIn, REANALYSIS_MAX_BODY_BYTES))
def start_reanalysis(body: Annotated[ReanalysisIn, json_body(ReanalysisIn,
                                                             REANALYSIS_MAX_BODY_BYTES, admin)],
                     caller: Admin, session: WriteSession,
                     settings: SettingsDep, background: BackgroundTasks) -> JobAccepted:
    """Queue a job re-analysing the vehicles' stored data under a new version; the vehicles
    switch to it when it is done. It runs in the service (unless
    RIDEWATCH_REANALYSIS_IN_PROCESS=false: then `ridewatch reanalyze --job ID` runs it)."""
    job = service.create_job(session, body, requested_by=caller.key)
    job_settings = ReanalysisSettings()
    if job_settings.in_process:  # after the response, so after the job's row is committed
        background.add_task(service.start_in_thread, settings.database_url, job.job_id,
                            job_settings)
    return JobAccepted(job_id=job.job_id, status="queued",
                       location=f"/api/v1/reanalysis/{job.job_id}")


@router.get("/{job_id}", response_model=JobOut, summary="A re-analysis job's status",
            responses=error_responses(401, 403, 404, 422, 503))
def get_reanalysis(job_id: Annotated[int, Path(ge=1, le=2**63 - 1)], _: Admin,
                   session: ReadSession) -> JobOut:
    """`queued`, `running` with progress, `done` with the summary, or `failed` with the reason."""
    return service.job_status(session, job_id)

