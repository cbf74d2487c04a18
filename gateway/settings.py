"""Gateway settings from the environment (``EMA_*``), overridden by ``ema gateway`` options.

There is no default API key: a gateway without one captures and spools, and says that it cannot
upload until it is given one (``--api-key`` or ``EMA_API_KEY``, a key of role ``gateway``).
"""

from __future__ import annotations

from pathlib import Path

import httpx
from pydantic import Field, SecretStr, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["GatewaySettings"]


class GatewaySettings(BaseSettings):
    """Every field can be set as ``EMA_<NAME>``, e.g. ``EMA_CAN_INTERFACE=socketcan``."""

    model_config = SettingsConfigDict(env_prefix="EMA_", extra="ignore")

    can_interface: str = Field(default="virtual", description="python-can interface: virtual, socketcan, ...")
    can_channel: str = Field(default="ema", description="channel: a name for virtual, can0 for socketcan")
    can_bitrate: int | None = Field(default=None, gt=0, description="bit/s, for interfaces that set it")
    backend_url: str = Field(default="http://127.0.0.1:8000", description="the backend's base URL")
    api_key: SecretStr | None = Field(default=None, description="a gateway key; no default")
    spool_dir: Path = Field(default=Path("data/spool"), description="store-and-forward directory")

    @field_validator("backend_url")
    @classmethod
    def _http(cls, v: str) -> str:
        if not v.startswith(("http://", "https://")):
            raise ValueError(f"{v!r} is not an http:// or https:// URL")
        try:
            httpx.URL(v)  # what the backend client will be made with
        except httpx.InvalidURL as exc:
            raise ValueError(f"{v!r} is not a usable URL: {exc}") from None
        return v.rstrip("/")
