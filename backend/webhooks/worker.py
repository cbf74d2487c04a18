"""The delivery worker: sends the outbox off the request path, in order per actuator, with retries.

One asyncio task in the application's lifespan. It claims the deliveries that are due and at the
head of their lane (a webhook and an actuator) by a lease written in the database, so several
server processes never send one delivery at once and a crash only delays it until the lease
runs out; everything it knows is in the database, so a restart resumes where it stopped. A
failure (non-2xx, a redirect, a timeout, a refused connection, a refused address) is retried
with the same ``webhook-id`` after the next delay of the schedule, with jitter; after the last
try the delivery is marked failed and no longer holds its lane.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import random
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from datetime import datetime, timedelta
from typing import Any

import httpx
from sqlalchemy import and_, exists, insert, or_, select, update
from sqlalchemy.exc import InterfaceError, OperationalError
from sqlalchemy.orm import Session, aliased, sessionmaker
from standardwebhooks import Webhook as Signer

from backend.config import Settings
from backend.webhooks.urls import UrlRefused, check_address
from db.models import Webhook, WebhookAttempt, WebhookDelivery, utcnow

__all__ = ["RETRY_SCHEDULE_S", "DeliveryWorker", "next_delay", "worker_for"]

log = logging.getLogger("ema.webhooks")

# Delays before the 2nd, 3rd, ... try [s]: the first retry within 5 s, the last a day later.
RETRY_SCHEDULE_S: tuple[float, ...] = (3.0, 15.0, 60.0, 300.0, 1800.0, 7200.0, 21600.0, 43200.0, 86400.0)
JITTER = 0.2  # each delay is drawn uniformly within +-20 % of the schedule's


def next_delay(schedule: Sequence[float], failures: int, rng: random.Random) -> float | None:
    """The delay after the ``failures``-th failed try [s], jittered; None when none is left."""
    if failures > len(schedule):
        return None
    base = schedule[failures - 1]
    return base * rng.uniform(1.0 - JITTER, 1.0 + JITTER)


# One try's outcome: (status code, error, duration [ms]).
_Outcome = tuple[int | None, str | None, float]


@dataclass(frozen=True)
class _Job:
    delivery_id: int
    msg_id: str
    payload: str
    url: str
    secret: str
    enabled: bool


class DeliveryWorker:
    """Sends due deliveries; `run` is the lifespan task, `run_once` one deterministic round.

    Parameters
    ----------
    sessions
        The application's session factory.
    clock
        Now, timezone-aware (tests inject a simulated clock).
    schedule
        Retry delays [s]; a delivery gets ``len(schedule) + 1`` tries.
    timeout_s
        Time a receiver has to answer [s].
    allow_private
        Skip the address rule (``EMA_WEBHOOK_ALLOW_PRIVATE``).
    """

    def __init__(
        self,
        sessions: sessionmaker[Session],
        *,
        clock: Callable[[], datetime] = utcnow,
        rng: random.Random | None = None,
        schedule: Sequence[float] = RETRY_SCHEDULE_S,
        timeout_s: float = 10.0,
        allow_private: bool = False,
        max_in_flight: int = 32,
        poll_s: float = 0.2,
        transport: httpx.AsyncBaseTransport | None = None,
    ) -> None:
        self.sessions = sessions
        self.clock = clock
        self.rng = rng or random.Random()
        self.schedule = tuple(schedule)
        self.timeout_s = timeout_s
        self.allow_private = allow_private
        self.max_in_flight = max_in_flight
        self.poll_s = poll_s
        self.lease = timedelta(seconds=timeout_s + 30.0)
        self._transport = transport
        self._client: httpx.AsyncClient | None = None

    def _http(self) -> httpx.AsyncClient:
        if self._client is None:
            self._client = httpx.AsyncClient(
                timeout=self.timeout_s,
                follow_redirects=False,  # a redirect is a failure: it could lead anywhere
                transport=self._transport,
                headers={"User-Agent": "ema-fleet-health-webhooks/1"},
            )
        return self._client

    async def aclose(self) -> None:
        if self._client is not None:
            await self._client.aclose()
            self._client = None

    # --- claiming -------------------------------------------------------------------------

    def _claim(self, limit: int) -> list[_Job]:
        """Lease up to ``limit`` due deliveries that head their lane (one transaction)."""
        return self._settle([], limit)[1]

    def _claim_in(self, session: Session, limit: int, now: datetime) -> list[_Job]:
        d, e = WebhookDelivery, aliased(WebhookDelivery)
        free = or_(d.leased_until.is_(None), d.leased_until < now)
        earlier = exists().where(
            and_(e.webhook_id == d.webhook_id, e.lane == d.lane, e.state == "pending", e.id < d.id)
        )
        rows = session.execute(
            select(d.id, d.msg_id, d.payload, Webhook.url, Webhook.secret, Webhook.enabled)
            .join(Webhook, Webhook.id == d.webhook_id)
            .where(d.state == "pending", d.next_attempt_at <= now, free, ~earlier)
            .order_by(d.next_attempt_at, d.id)
            .limit(limit)
        ).all()
        if not rows:
            return []
        # One conditional update for all: only one process wins a delivery whose lease is free,
        # and RETURNING says which ones this one won.
        won = set(
            session.scalars(
                update(d)
                .where(d.id.in_([r[0] for r in rows]), d.state == "pending", free)
                .values(leased_until=now + self.lease)
                .returning(d.id)
                .execution_options(synchronize_session=False)
            )
        )
        return [_Job(*r) for r in rows if r[0] in won]

    # --- sending --------------------------------------------------------------------------

    async def _send(self, job: _Job) -> tuple[int | None, str | None, float]:
        """POST one delivery; (status, error, duration [ms])."""
        started = time.perf_counter()
        if not job.enabled:
            return None, "the webhook is disabled", 0.0
        try:
            await asyncio.to_thread(check_address, job.url, self.allow_private)
        except UrlRefused as exc:
            return None, f"refused: {exc}", 0.0
        at = utcnow()  # the signature's time is the wall clock's: receivers check it against theirs
        signature = Signer(job.secret).sign(job.msg_id, at, job.payload)
        headers = {
            "webhook-id": job.msg_id,
            "webhook-timestamp": str(int(at.timestamp())),
            "webhook-signature": signature,
            "content-type": "application/json",
        }
        try:
            response = await self._http().post(job.url, content=job.payload.encode(), headers=headers)
        except httpx.TimeoutException:
            return None, f"timeout after {self.timeout_s:g} s", _ms(started)
        except httpx.HTTPError as exc:
            return None, f"{type(exc).__name__}: {exc}"[:500], _ms(started)
        error = None
        if not 200 <= response.status_code < 300:
            error = f"HTTP {response.status_code}"
            if 300 <= response.status_code < 400:
                error += " (redirects are not followed)"
        return response.status_code, error, _ms(started)

    def _settle(self, outcomes: Sequence[tuple[_Job, _Outcome]], room: int) -> tuple[list[str], list[_Job]]:
        """Record finished tries and claim up to ``room`` more, all in one transaction.

        One write transaction a round, with set-based statements, rather than two transactions and
        a dozen ORM statements a delivery: the worker shares the database (on SQLite its one write
        lock) with the uploads, and, run as a task of the server, its process too; the uploads lost
        30 % of their throughput to it with 4 webhooks registered.
        Returns the new state of each outcome's delivery and the jobs claimed.
        """
        now = self.clock()
        with self.sessions() as session:
            states = self._apply(session, outcomes, now) if outcomes else []
            jobs = self._claim_in(session, room, now) if room > 0 else []
            session.commit()
        for (job, (_, error, _)), state in zip(outcomes, states, strict=True):
            if state == "failed":
                log.warning("webhook delivery %s failed after its last try: %s", job.msg_id, error)
        return states, jobs

    def _apply(self, session: Session, outcomes: Sequence[tuple[_Job, _Outcome]], now: datetime) -> list[str]:
        """Write the tries and their deliveries' new states (one insert, one update a kind)."""
        d = WebhookDelivery
        ids = [job.delivery_id for job, _ in outcomes]
        attempts: dict[int, int] = {
            i: n for i, n in session.execute(select(d.id, d.attempts).where(d.id.in_(ids)))
        }
        tries: list[dict[str, Any]] = []
        changes: list[dict[str, Any]] = []
        states: list[str] = []
        for job, (status, error, ms) in outcomes:
            if job.delivery_id not in attempts:  # the webhook was deleted meanwhile
                states.append("gone")
                continue
            n = attempts[job.delivery_id] + 1
            tries.append(
                {
                    "delivery_id": job.delivery_id,
                    "at": now,
                    "status_code": status,
                    "error": error,
                    "duration_ms": ms,
                }
            )
            change: dict[str, Any] = {"id": job.delivery_id, "attempts": n, "leased_until": None}
            if error is None:
                change |= {"state": "delivered", "delivered_at": now, "last_error": None}
            else:
                delay = next_delay(self.schedule, n, self.rng)
                change |= {"last_error": error, "state": "failed" if delay is None else "pending"}
                if delay is not None:
                    change["next_attempt_at"] = now + timedelta(seconds=delay)
            changes.append(change)
            states.append(change["state"])
        if tries:
            session.execute(insert(WebhookAttempt), tries)
            session.execute(update(d), changes)  # by primary key, grouped by the columns set
        return states

    # --- loops ----------------------------------------------------------------------------

    async def run_once(self) -> int:
        """Claim what is due now, send it and record the outcome; returns the number of tries."""
        jobs = await asyncio.to_thread(self._claim, self.max_in_flight)
        outcomes = await asyncio.gather(*(self._send(j) for j in jobs))
        await asyncio.to_thread(self._settle, list(zip(jobs, outcomes, strict=True)), 0)
        return len(jobs)

    async def run(self, stop: asyncio.Event) -> None:
        """Until ``stop``: claim due deliveries as lanes free up; a slow receiver holds only its lanes.

        Tries that finished are recorded in the transaction of the next claim, once a round."""
        in_flight: set[asyncio.Task[None]] = set()
        finished: list[tuple[_Job, _Outcome]] = []
        wake = asyncio.Event()  # a try finished: its lane's next delivery may be due now

        async def send(job: _Job) -> None:
            try:
                finished.append((job, await self._send(job)))
            except Exception:  # not recorded: its lease runs out and a later round tries again
                log.exception("webhook worker: delivery %s", job.msg_id)

        def done(task: asyncio.Task[None]) -> None:
            in_flight.discard(task)
            wake.set()

        try:
            while not stop.is_set():
                outcomes, finished[:] = list(finished), []
                room = self.max_in_flight - len(in_flight)
                jobs: list[_Job] = []
                try:
                    jobs = (await asyncio.to_thread(self._settle, outcomes, room))[1]
                except (OperationalError, InterfaceError):
                    # the database is away for a moment: write the tries in a later round (their
                    # leases keep them from being sent again meanwhile)
                    log.exception("webhook worker: recording or claiming deliveries failed")
                    finished[:0] = outcomes
                except Exception:  # the leases run out and those deliveries are tried again
                    log.exception("webhook worker: recording or claiming deliveries failed")
                for job in jobs:
                    task = asyncio.create_task(send(job))
                    in_flight.add(task)
                    task.add_done_callback(done)
                if not jobs:
                    try:
                        await asyncio.wait_for(wake.wait(), self.poll_s)
                    except TimeoutError:
                        pass
                    wake.clear()
        finally:
            for task in in_flight:
                task.cancel()  # their leases run out and another round sends them again
            await asyncio.gather(*in_flight, return_exceptions=True)
            if finished:  # sent but not yet written down: write them now rather than send them twice
                with contextlib.suppress(Exception):
                    await asyncio.to_thread(self._settle, list(finished), 0)
            await self.aclose()


def _ms(started: float) -> float:
    return round((time.perf_counter() - started) * 1000.0, 3)


def worker_for(sessions: sessionmaker[Session], settings: Settings) -> DeliveryWorker:
    """The delivery worker the settings describe."""
    return DeliveryWorker(
        sessions,
        schedule=settings.webhook_retry_s or RETRY_SCHEDULE_S,
        timeout_s=settings.webhook_timeout_s,
        allow_private=settings.webhook_allow_private,
    )
