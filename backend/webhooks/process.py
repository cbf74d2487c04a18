"""The delivery worker in a process of its own, beside the server's.

Sending a webhook costs the sender a few milliseconds of Python (httpx, the signature, recording
the try), and in the server's process that time is taken from the uploads under the one GIL: with
4 webhooks on every event, the uploads lost a quarter of their throughput. In its own process the
worker runs on the other core. Nothing else changes: it is the same `DeliveryWorker`, and its
leases in the database already let several processes deliver side by side, so a worker that dies
(or a server SIGKILLed with it) only delays what it had claimed until the leases run out.

The server starts it in its lifespan (``EMA_WEBHOOK_PROCESS=1``, the default), restarts it if it
dies, and stops it on shutdown; the child also ends by itself when its parent is gone.
"""

from __future__ import annotations

import asyncio
import logging
import multiprocessing
import os
import signal
import threading
from collections.abc import Awaitable, Callable
from multiprocessing.synchronize import Event as ProcessEvent
from typing import Any

from backend.config import Settings

__all__ = ["start_worker_process"]

log = logging.getLogger("ema.webhooks")

RESTART_DELAY_S = 5.0  # a worker that died is started again after this long [s]
_PARENT_CHECK_S = 1.0  # how often the child looks whether its parent is still there [s]


def _child(settings: Settings, stop: ProcessEvent, parent: int) -> None:
    """The worker process: deliver until ``stop`` is set or the parent is gone."""
    from backend.webhooks.worker import worker_for
    from db.session import make_engine, make_sessionmaker

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the server, which stops us
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(name)s %(levelname)s %(message)s")
    engine = make_engine(settings.url, pool_size=2, max_overflow=2)
    worker = worker_for(make_sessionmaker(engine), settings)

    async def main() -> None:
        done = asyncio.Event()
        loop = asyncio.get_running_loop()

        def watch() -> None:
            while not stop.wait(_PARENT_CHECK_S):
                if os.getppid() != parent:  # the server was killed: nobody will stop us
                    break
            loop.call_soon_threadsafe(done.set)

        threading.Thread(target=watch, name="stop-watch", daemon=True).start()
        await worker.run(done)

    try:
        asyncio.run(main())
    finally:
        engine.dispose()


def start_worker_process(settings: Settings) -> Callable[[], Awaitable[None]]:
    """Start the delivery worker process (and its supervisor task); returns the coroutine that stops it."""
    ctx = multiprocessing.get_context("spawn")  # the server has threads: never fork it
    stop = ctx.Event()
    state: dict[str, Any] = {"proc": None}

    def launch() -> None:
        proc = ctx.Process(
            target=_child, args=(settings, stop, os.getpid()), name="ema-webhooks", daemon=True
        )
        proc.start()
        state["proc"] = proc

    async def supervise() -> None:
        while not stop.is_set():
            await asyncio.sleep(RESTART_DELAY_S)
            proc = state["proc"]
            if proc is not None and not proc.is_alive() and not stop.is_set():
                log.error("the webhook delivery process ended (exit %s); starting it again", proc.exitcode)
                launch()

    launch()
    supervisor = asyncio.create_task(supervise(), name="webhook-process-supervisor")

    async def stopper() -> None:
        stop.set()
        supervisor.cancel()
        proc = state["proc"]
        # it cancels its sends at once (their leases run out) and records what it had sent
        await asyncio.to_thread(proc.join, 5.0)
        if proc.is_alive():
            proc.terminate()
            await asyncio.to_thread(proc.join, 5.0)

    return stopper
