"""Service settings from the environment (``EMA_*``), one `Settings` for the backend."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings", "get_settings"]


class Settings(BaseSettings):
    """Backend configuration. Every field can be set as ``EMA_<NAME>`` (e.g. ``EMA_DATABASE_URL``).

    The embedded default is a SQLite file under ``data_dir``; production sets ``database_url`` to
    a PostgreSQL URL (``postgresql://user@host/db``, driven by psycopg 3). No field is a secret:
    API keys live (hashed) in the database and are made with ``ema keys create``.
    """

    model_config = SettingsConfigDict(env_prefix="EMA_", extra="ignore")

    data_dir: Path = Field(default=Path("data"), description="where the embedded SQLite file lives")
    database_url: str | None = Field(
        default=None, description="SQLAlchemy URL; default sqlite:///<data_dir>/ema.db"
    )
    public_read: bool = Field(default=False, description="allow reads without a key (the demo does)")
    max_body_bytes: int = Field(default=32 * 1024 * 1024, gt=0, description="larger request bodies get 413")
    analysis_workers: int = Field(
        default=2, ge=0, description="processes that analyse tests; 0 runs in threads"
    )
    gateway_may_register: bool = Field(
        default=True, description="gateway keys may register unknown actuators"
    )
    db_pool_size: int = Field(default=10, ge=1, description="database connections kept open per process")
    db_max_overflow: int = Field(default=10, ge=0, description="extra connections under load")
    db_pool_timeout_s: float = Field(
        default=30.0, gt=0, description="wait for a free connection before 503 [s]"
    )
    trend_render_queue: int = Field(
        default=8, ge=1, description="different trend images drawn or waiting at most before 503"
    )
    auth_fail_limit: int = Field(
        default=20, ge=1, description="failed authentications per minute and client address before 429"
    )
    ssl_certfile: Path | None = Field(
        default=None, description="PEM certificate (chain): ema serve speaks HTTPS with it"
    )
    ssl_keyfile: Path | None = Field(default=None, description="the certificate's PEM private key")
    retention_days: float | None = Field(default=None, gt=0, description="drop raw signals older than this")
    retention_last_n: int | None = Field(
        default=None, ge=1, description="keep raw signals of the last N tests"
    )
    clock_rate: float = Field(
        default=1.0,
        gt=0,
        description="service time per wall-clock time of the tests' timestamps; the demo's "
        "simulated actuators age a day a minute (1440)",
    )

    seeding_total: int | None = Field(
        default=None,
        ge=1,
        description="tests a history load will store (the demo sets it): until that many are stored, "
        "the fleet summary reports the progress",
    )

    alarm_recovery_margin: float = Field(
        default=0.2,
        ge=0.0,
        lt=1.0,
        description="hysteresis: an alarm clears (or drops from alarm to watch) only once its parameters' "
        "change is back inside the threshold by this fraction of it (0.2: inside 80 % of it)",
    )
    alarm_clear_tests: int = Field(
        default=3,
        ge=1,
        le=50,
        description="consecutive accepted tests past the recovery margin that an alarm needs to clear",
    )
    alarm_escalate_after_s: float = Field(
        default=8 * 3600.0,
        ge=0.0,
        description="an active alarm nobody acknowledged escalates one level after this long, and again "
        "after as long again [s]; 0 turns escalation off",
    )
    alarm_escalation_max: int = Field(
        default=3, ge=1, le=10, description="highest escalation level of an unacknowledged alarm"
    )
    alarm_max_shelve_s: float = Field(
        default=30 * 86400.0, gt=0, description="longest an alarm may be shelved for [s]"
    )
    alarm_timer_poll_s: float = Field(
        default=5.0, gt=0, description="how often shelves that ran out and overdue alarms are looked for [s]"
    )

    webhook_allow_private: bool = Field(
        default=False, description="webhooks may target loopback, link-local and private addresses"
    )
    webhook_worker: bool = Field(default=True, description="run the webhook delivery worker in this process")
    webhook_process: bool = Field(
        default=True,
        description="deliver webhooks from a process of its own (off: a task in the server's process)",
    )
    webhook_timeout_s: float = Field(default=10.0, gt=0, description="time a webhook receiver has to answer")
    webhook_retry_s: list[float] | None = Field(
        default=None, description="delays between webhook tries [s]; default 3 s ... 1 day"
    )

    @model_validator(mode="after")
    def _tls_pair(self) -> Settings:
        if (self.ssl_certfile is None) != (self.ssl_keyfile is None):
            raise ValueError("EMA_SSL_CERTFILE and EMA_SSL_KEYFILE go together: give both or neither")
        for path in (self.ssl_certfile, self.ssl_keyfile):
            if path is not None and not path.is_file():
                raise ValueError(f"TLS file {path} does not exist")
        return self

    @model_validator(mode="after")
    def _default_url(self) -> Settings:
        if not self.database_url:
            self.database_url = f"sqlite:///{(self.data_dir / 'ema.db').resolve()}"
        return self

    @property
    def url(self) -> str:
        """The database URL (always set after validation)."""
        assert self.database_url is not None
        return self.database_url


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings, read once from the environment."""
    return Settings()
