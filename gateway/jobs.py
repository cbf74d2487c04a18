"""Where the gateway runs what must not hold up its loop: backend calls, loop designs.

A `Jobs` executor takes a function and returns a future: `ThreadJobs` runs them one at a time on
a worker thread (a live bus: an upload being analysed, or a 20 ms loop design, must not stall the
CAN reading), `InlineJobs` at once in the caller's thread (simulated time: deterministic).
"""

from __future__ import annotations

from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from typing import Protocol, TypeVar

__all__ = ["InlineJobs", "Jobs", "ThreadJobs"]

T = TypeVar("T")


class Jobs(Protocol):
    """Where the gateway runs what must not hold up its loop."""

    def submit(self, fn: Callable[[], T]) -> Future[T]:
        """Run ``fn``; its result (or exception) arrives in the future."""
        ...


class InlineJobs:
    """Run jobs at once, in the caller's thread (simulated time, tests)."""

    def submit(self, fn: Callable[[], T]) -> Future[T]:
        """Run ``fn`` now; the returned future is already done."""
        fut: Future[T] = Future()
        try:
            fut.set_result(fn())
        except Exception as exc:
            fut.set_exception(exc)
        return fut


class ThreadJobs:
    """Run jobs one at a time on a worker thread (a live bus)."""

    def __init__(self) -> None:
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gateway-backend")

    def submit(self, fn: Callable[[], T]) -> Future[T]:
        """Queue ``fn`` for the worker."""
        return self._pool.submit(fn)

    def shutdown(self) -> None:
        """Finish the queued jobs and stop the worker."""
        self._pool.shutdown(wait=True)
