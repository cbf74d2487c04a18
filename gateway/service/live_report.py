"""Telling the backend which actuators this gateway runs closed loop (for the live view).

The dashboard offers an actuator's live view only while a gateway runs its position loop; the
gateway says which those are with ``PUT /api/v1/live-loops`` when the set changes and every
`LiveLoopReporter.period_s` besides. Each report holds for three periods, so a gateway that stops
(or loses the backend) drops out of the list by itself.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from concurrent.futures import Future
from functools import partial

from gateway.jobs import Jobs
from gateway.service.uploader import Backend, BackendUnavailableError

__all__ = ["LiveLoopReporter"]

log = logging.getLogger("gateway")


class LiveLoopReporter:
    """Reports the gateway's closed-loop actuators to the backend, off the loop's thread.

    Parameters
    ----------
    backend : Backend
        The backend client.
    jobs : Jobs
        Where the HTTP call runs (a thread in the gateway, inline in tests).
    period_s : float
        A report at least this often [s] (each holds for three of them).
    """

    def __init__(self, backend: Backend, jobs: Jobs, period_s: float = 30.0) -> None:
        self.backend = backend
        self.jobs = jobs
        self.period_s = period_s
        self._job: Future[int] | None = None
        self._said: tuple[str, ...] | None = None
        self._next = -1e300
        self._failed = False

    def tick(self, now: float, actuator_ids: Iterable[str]) -> None:
        """Report ``actuator_ids`` if they changed or a period has passed (``now`` in seconds)."""
        if self._job is not None:
            if not self._job.done():
                return
            job, self._job = self._job, None
            try:
                status = job.result()
            except BackendUnavailableError as exc:
                status, detail = 0, str(exc)
            else:
                detail = f"HTTP {status}"
            self._failed = status != 200
            if self._failed:  # said again at the next period, not at every tick
                log.debug("cannot report the live loops to the backend: %s", detail)
        ids = tuple(sorted(set(actuator_ids)))
        if now < self._next and (ids == self._said or self._failed):
            return
        self._said = ids
        self._next = now + self.period_s
        self._job = self.jobs.submit(partial(self._report, list(ids)))

    def _report(self, ids: list[str]) -> int:
        return self.backend.report_live_loops(ids, ttl_s=3 * self.period_s).status_code
