"""Settings of the analysis worker, from environment variables prefixed ``RIDEWATCH_WORKER_``."""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class WorkerSettings(BaseSettings):
    """How the analysis worker runs (the database is the service's ``RIDEWATCH_DATABASE_URL``)."""

    model_config = SettingsConfigDict(env_prefix="RIDEWATCH_WORKER_", extra="ignore")

    in_process: bool = Field(
        True, description="Run a worker thread inside `ridewatch serve` "
                          "(RIDEWATCH_WORKER_IN_PROCESS=false when `ridewatch worker` runs apart).")
    poll_interval_s: float = Field(1.0, gt=0, description="Sleep when no vehicle has pending data.")
    stale_after_s: float = Field(
        600.0, gt=0, description="A claim older than this is taken over (its worker died); "
                                 "must exceed the longest analysis step.")
    max_windows_per_claim: int = Field(
        30, ge=1, description="Analysis windows per claim at most (bounds memory and claim time); "
                              "the rest is claimed again at once.")
