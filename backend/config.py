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
    retention_days: float | None = Field(default=None, gt=0, description="drop raw signals older than this")
    retention_last_n: int | None = Field(
        default=None, ge=1, description="keep raw signals of the last N tests"
    )
    webhook_allow_private: bool = Field(
        default=False, description="webhooks may target loopback, link-local and private addresses"
    )
    webhook_worker: bool = Field(default=True, description="run the webhook delivery worker in this process")
    webhook_timeout_s: float = Field(default=10.0, gt=0, description="time a webhook receiver has to answer")
    webhook_retry_s: list[float] | None = Field(
        default=None, description="delays between webhook tries [s]; default 3 s ... 1 day"
    )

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
