"""Request and response models of the re-analysis API."""

from __future__ import annotations

import datetime as dt
from typing import Literal

from pydantic import BaseModel, Field, field_validator, model_validator

from app.schemas import StrictModel, VehicleId, in_utc

JobStatus = Literal["queued", "running", "done", "failed"]


class ReanalysisIn(StrictModel):
    """What to analyse again: vehicles (default all with data) over data times [since, until)."""

    vehicles: list[VehicleId] | None = Field(
        None, min_length=1, description="Vehicle ids; omitted: every vehicle with stored data.")
    since: dt.datetime | None = Field(None, description="Data time to start from (default: the "
                                                        "first stored data).")
    until: dt.datetime | None = Field(None, description="Data time to stop at: batches ending "
                                                        "by then (default: all stored data).")
    rebaseline: bool = Field(False, description="Learn the baseline again from `since` (without "
                                                "it the baseline in use is kept from `since` on).")

    @field_validator("since", "until")
    @classmethod
    def _aware(cls, value: dt.datetime | None) -> dt.datetime | None:
        if value is None:
            return None
        if value.tzinfo is None:
            raise ValueError("give a time zone (e.g. 2026-12-12T10:00:00Z)")
        return in_utc(value)

    @model_validator(mode="after")
    def _ordered(self) -> ReanalysisIn:
        if self.since and self.until and self.until <= self.since:
            raise ValueError("until must be after since")
        return self


class JobProgress(BaseModel):
    """How far a job is: vehicles done of total, 60-s analysis windows done of planned."""

    vehicles_done: int
    vehicles_total: int
    windows_done: int
    windows_total: int


class JobSummary(BaseModel):
    """What a finished job did; faults counted per vehicle and kind over the whole span."""

    version: str
    vehicles: int = Field(description="Vehicles analysed.")
    switched: int = Field(description="Vehicles switched to the new version (those with data).")
    windows: int = Field(description="60-s analysis windows analysed.")
    faults_opened: int
    faults_resolved: int
    cpu_s: float = Field(description="CPU seconds of the tasks, all workers together.")
    wall_s: float = Field(description="Wall-clock seconds of the last run of the job.")


class JobOut(BaseModel):
    """A re-analysis job: ``progress`` while running, ``summary`` when done, ``error`` if failed."""

    job_id: int
    status: JobStatus
    version: str = Field(description="The version its windows and faults are stored under.")
    vehicles: list[str] | None
    since: dt.datetime | None
    until: dt.datetime | None
    rebaseline: bool
    created_at: dt.datetime
    started_at: dt.datetime | None
    finished_at: dt.datetime | None
    progress: JobProgress | None = None
    summary: JobSummary | None = None
    error: str | None = None


class JobAccepted(BaseModel):
    job_id: int
    status: JobStatus
    location: str = Field(description="Where to read the job's status.")
