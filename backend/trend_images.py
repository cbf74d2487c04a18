"""Trend images for the API: loaded with a short session, rendered without one, cached, bounded.

Drawing a trend takes a fraction of a second to seconds of CPU, and matplotlib draws one figure
at a time. So the route (1) reads the plot's input in a short database session and gives the
connection back, (2) answers from a cache when that same input was drawn before (the key is a
digest of the input and the format, so a new test, a new baseline, changed thresholds or a
new status all make a new image), (3) joins a render of the same input already in progress,
and (4) refuses with 503 and Retry-After when too many different renders wait already, instead
of queueing without bound.
"""

from __future__ import annotations

import asyncio
import hashlib
from collections import OrderedDict
from collections.abc import Callable

from fastapi.concurrency import run_in_threadpool
from sqlalchemy.orm import Session

from backend.errors import Problem
from backend.plots import TrendData, render_trend
from backend.services.lookup import get_actuator
from backend.services.trend import trend_plot_input

__all__ = ["RENDER_RETRY_AFTER_S", "TrendImages"]

RENDER_RETRY_AFTER_S = 2
"""Retry-After [s] when the render queue is full."""


class TrendImages:
    """Cached, bounded rendering of trend images.

    Parameters
    ----------
    max_waiting : int
        Different renders in progress or waiting at most; one more is refused with 503.
    max_cached : int
        Images kept (least recently used dropped first).
    """

    def __init__(self, max_waiting: int = 8, max_cached: int = 128) -> None:
        self.max_waiting = max_waiting
        self.max_cached = max_cached
        self.renders = 0  # images drawn so far (for tests and metrics)
        self._cache: OrderedDict[str, bytes] = OrderedDict()
        self._inflight: dict[str, asyncio.Future[bytes]] = {}

    async def image(
        self, sessions: Callable[[], Session], actuator_id: str, fmt: str, load: Callable[..., TrendData]
    ) -> bytes:
        """The trend image of an actuator in ``fmt``; ``load(session, actuator_id)`` reads its input."""

        def read() -> TrendData:
            with sessions() as session:
                return load(session, actuator_id)

        data = await run_in_threadpool(read)  # the session is closed again here
        key = hashlib.sha256(f"{fmt}\n{data!r}".encode()).hexdigest()
        if (hit := self._cache.get(key)) is not None:
            self._cache.move_to_end(key)
            return hit
        if (running := self._inflight.get(key)) is not None:
            return await asyncio.shield(running)
        if len(self._inflight) >= self.max_waiting:
            raise Problem(
                503,
                f"{len(self._inflight)} trend images are being drawn; try again shortly",
                headers={"Retry-After": str(RENDER_RETRY_AFTER_S)},
            )
        future: asyncio.Future[bytes] = asyncio.get_running_loop().create_future()
        self._inflight[key] = future
        try:
            self.renders += 1
            image = await run_in_threadpool(render_trend, data, fmt)
        except BaseException as exc:
            future.set_exception(exc)
            future.exception()  # retrieved: no "never retrieved" warning without waiters
            raise
        finally:
            del self._inflight[key]
        future.set_result(image)
        self._cache[key] = image
        while len(self._cache) > self.max_cached:
            self._cache.popitem(last=False)
        return image


def load_trend(session: Session, actuator_id: str) -> TrendData:
    """The plot input of a registered actuator (`NotFound` for an unknown one)."""
    return trend_plot_input(session, get_actuator(session, actuator_id))
