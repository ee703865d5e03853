"""Service settings from environment variables prefixed ``RIDEWATCH_``.

One :class:`Settings` object is built at start-up (``get_settings()``) and
handed to the app factory; tests build their own.
"""

from __future__ import annotations

from functools import lru_cache

from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

#: The contract's body limit (gateway protocol v1): 8 MiB after decompression.
CONTRACT_MAX_BODY_BYTES = 8 * 1024 * 1024
#: Shortest admin token accepted from the environment (a guessable one is refused).
MIN_ADMIN_TOKEN_CHARS = 24


class Settings(BaseSettings):
    """Everything the service reads from its environment."""

    model_config = SettingsConfigDict(env_prefix="RIDEWATCH_", extra="ignore")

    database_url: str = Field(
        "sqlite:///ridewatch.db",
        description="SQLAlchemy URL: sqlite:///path.db or postgresql+psycopg://user:pw@host/db.",
    )
    admin_token: SecretStr | None = Field(
        None, description="An admin API key accepted in addition to the keys in the database.")
    max_body_bytes: int = Field(
        CONTRACT_MAX_BODY_BYTES, gt=0,
        description="Upload limit in bytes, applied to the body as sent and after decompression.")
    body_timeout_s: float = Field(
        60.0, gt=0, description="Longest time a request body may take to arrive (and be "
                                "inflated) before 408: a client stalled in its body is cut off.")
    header_timeout_s: float = Field(
        10.0, gt=0, description="Longest time from a connection's open (or its previous "
                                "answer) to a complete request head before 408 and close.")
    max_header_bytes: int = Field(
        16 * 1024, ge=1024, description="Largest request head (request line and headers), "
                                        "in bytes, before 431 and close.")
    rate_limit_per_s: float = Field(
        20.0, gt=0, description="Sustained uploads per second allowed per device (per worker).")
    rate_limit_burst: int = Field(
        60, ge=1, description="Uploads a device may send back to back before the rate applies.")
    db_lock_timeout_s: float = Field(
        5.0, gt=0,
        description="Longest wait for a database lock or connection before answering 503.")
    retry_after_s: int = Field(
        5, ge=1, description="Retry-After seconds sent with 503 (database unavailable).")
    max_clock_ahead_s: float = Field(
        300.0, ge=0,
        description="Latest data end accepted, s ahead of the server's clock (a gateway clock "
                    "a few minutes fast is tolerated; one years ahead is refused with 422).")
    max_data_age_days: float = Field(
        30.0, gt=0,
        description="Oldest data start accepted, days behind the server's clock (gateways "
                    "buffer data while offline; older data, or a clock reset to 1970, is 422).")
    credential_check_interval_s: float = Field(
        0.5, gt=0, le=1.0,
        description="Longest time a worker acts on a revoked credential, a rotated token or a "
                    "decommissioned vehicle: how often its cache of device tokens asks the "
                    "database whether a right was withdrawn.")

    export_max_span_h: float = Field(
        24.0, gt=0, le=24 * 31,
        description="Longest data-time range one samples export may span, hours (an hour of "
                    "two 1 kHz channels is 7.2 million rows, about 0.4 GB of CSV).")
    webhook_allow_private: bool = Field(
        False, description="Let webhooks target private, loopback and link-local addresses "
                           "(refused by default: a webhook must not reach the service's own "
                           "network on an admin's say).")
    webhook_timeout_s: float = Field(
        10.0, gt=0, le=60, description="Longest a webhook receiver may take to connect and "
                                       "answer one delivery.")
    webhook_retry_base_s: float = Field(
        30.0, gt=0, description="First retry after this many seconds; each further retry "
                                "waits twice as long, up to RIDEWATCH_WEBHOOK_RETRY_MAX_S.")
    webhook_retry_max_s: float = Field(
        3600.0, gt=0, description="Longest wait between two attempts of one delivery.")
    webhook_retry_for_s: float = Field(
        86400.0, gt=0, description="A delivery still failing this long after its first "
                                   "attempt is given up (status failed).")
    webhook_lease_s: float = Field(
        60.0, gt=0, description="A deliverer holds a claimed delivery this long; a lease run "
                                "out (its deliverer died) is taken over. Must exceed the "
                                "timeout.")
    webhook_poll_interval_s: float = Field(
        1.0, gt=0, description="Sleep of a deliverer when nothing is due.")
    webhook_in_process: bool = Field(
        True, description="Run a webhook deliverer inside `ridewatch serve` "
                          "(false when `ridewatch webhooks deliver` runs apart).")

    @field_validator("admin_token")
    @classmethod
    def _admin_token_strong(cls, value: SecretStr | None) -> SecretStr | None:
        if value is not None and len(value.get_secret_value()) < MIN_ADMIN_TOKEN_CHARS:
            raise ValueError(f"must be at least {MIN_ADMIN_TOKEN_CHARS} characters "
                             "(generate one with `ridewatch keys create --role admin`)")
        return value


@lru_cache
def get_settings() -> Settings:
    """The process's settings, read once from the environment."""
    return Settings()
