"""Clocks injected into the gateway and the simulated nodes: the system's, or a simulated one.

Everything that waits, times out or schedules asks a `Clock`, never ``time`` directly, so tests
(and ``ema gateway --sim-time``) run on simulated time as fast as the CPU allows.
"""

from __future__ import annotations

import time
from datetime import UTC, datetime, timedelta
from typing import Protocol

__all__ = ["Clock", "SimClock", "SystemClock"]


class Clock(Protocol):
    """A monotonic time [s] for intervals and a UTC wall time for records."""

    def monotonic(self) -> float:
        """Seconds since an arbitrary origin; never goes back."""
        ...

    def utcnow(self) -> datetime:
        """The present UTC time (timezone-aware)."""
        ...


class SystemClock:
    """The real clocks of the host."""

    def monotonic(self) -> float:
        """`time.monotonic` [s]."""
        return time.monotonic()

    def utcnow(self) -> datetime:
        """The host's UTC time."""
        return datetime.now(UTC)


class SimClock:
    """Simulated time: stands still until `advance` moves it.

    Parameters
    ----------
    start : datetime, optional
        UTC wall time at ``monotonic() == 0`` (default 2026-01-01T00:00:00Z).

    Examples
    --------
    >>> clock = SimClock()
    >>> clock.advance(1.5)
    >>> clock.monotonic(), clock.utcnow().isoformat()
    (1.5, '2026-01-01T00:00:01.500000+00:00')
    """

    def __init__(self, start: datetime | None = None) -> None:
        self.start = start or datetime(2026, 1, 1, tzinfo=UTC)
        self._t = 0.0

    def monotonic(self) -> float:
        """Simulated seconds since the start."""
        return self._t

    def utcnow(self) -> datetime:
        """The start plus the simulated seconds."""
        return self.start + timedelta(seconds=self._t)

    def advance(self, seconds: float) -> None:
        """Move time forward by ``seconds`` (>= 0) [s]."""
        if seconds < 0:
            raise ValueError(f"simulated time cannot go back ({seconds} s)")
        self._t += seconds
