"""Settings of re-analysis jobs started through the API, from ``RIDEWATCH_REANALYSIS_*``."""

from __future__ import annotations

from pydantic import Field
from pydantic_settings import BaseSettings, SettingsConfigDict


class ReanalysisSettings(BaseSettings):
    """How the service runs a job it is asked for (the CLI takes the same as options)."""

    model_config = SettingsConfigDict(env_prefix="RIDEWATCH_REANALYSIS_", extra="ignore")

    in_process: bool = Field(
        True, description="Run a job started through the API in a thread of the service; "
                          "false: it stays queued until `ridewatch reanalyze --job ID` runs it.")
    workers: int | None = Field(
        None, ge=0, description="Processes of the local pool (default: one per CPU; 0: in the "
                                "service's own process).")
    dask_address: str | None = Field(
        None, description="A Dask scheduler (tcp://host:8786) to run the tasks on instead.")
    stale_after_s: float = Field(
        60.0, gt=0, description="A running job whose runner has not renewed its lease for this "
                                "long is taken as dead (its runner renews every quarter of it): "
                                "reported failed, and taken over by a service's analysis worker.")
