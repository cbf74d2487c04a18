"""Starting the delivery worker: in a process of its own, or as a task of the server's loop."""

from __future__ import annotations

import asyncio
from collections.abc import Awaitable, Callable

from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session, sessionmaker

from backend.config import Settings
from backend.webhooks.process import start_worker_process
from backend.webhooks.worker import worker_for
from db.session import sqlite_path

__all__ = ["start_worker"]


def _shared_database(url: str) -> bool:
    """Whether another process can open this database (not an in-memory SQLite one)."""
    return make_url(url).get_backend_name() != "sqlite" or sqlite_path(url) is not None


def start_worker(sessions: sessionmaker[Session], settings: Settings) -> Callable[[], Awaitable[None]]:
    """Start the delivery worker; returns the coroutine that stops it.

    In a process of its own (`backend.webhooks.process`) by default, so that sending takes no
    time from the uploads; with ``EMA_WEBHOOK_PROCESS=0``, or an in-memory database another
    process cannot open, as a task of the running loop. With ``EMA_WEBHOOK_WORKER=0`` nothing
    starts (another server process delivers)."""
    if not settings.webhook_worker:

        async def nothing() -> None:
            return None

        return nothing
    if settings.webhook_process and _shared_database(settings.url):
        return start_worker_process(settings)
    worker = worker_for(sessions, settings)
    stop = asyncio.Event()
    task = asyncio.create_task(worker.run(stop), name="webhook-delivery")

    async def stopper() -> None:
        stop.set()
        await task

    return stopper
