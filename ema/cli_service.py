"""Sub-commands of ``ema`` for the service commands: serve, keys, gateway."""

from __future__ import annotations

from typing import Any

__all__ = ["register"]


def register(sub: Any) -> None:
    """Add this module's sub-commands to the ``ema`` parser (``sub`` from ``add_subparsers``)."""
    del sub  # no commands yet
