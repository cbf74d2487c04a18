"""Shelving and escalation of alarms: the parts of the alarm lifecycle that run on a clock.

* **Shelving** (ISA-18.2): a maintainer shelves an alarm with a reason and an end time; while
  shelved it changes as usual (raised, cleared, acknowledged) but notifies nobody. It is unshelved
  by hand or, at the end time, by the timers; then one ``alarm.updated`` tells the receivers its
  state as it is then. The shelf belongs to that alarm: once it has closed, a new alarm of the
  same cause notifies as usual.
* **Escalation**: an active alarm that nobody acknowledged for ``EMA_ALARM_ESCALATE_AFTER_S``
  (8 h by default) goes up one escalation level, and again after as long again, up to
  ``EMA_ALARM_ESCALATION_MAX``; each step is an ``alarm.updated`` event. Acknowledging stops it;
  a shelf pauses it (the clock restarts when the shelf ends).

Every change is a compare-and-set on the row (``UPDATE ... WHERE`` the state seen), so several
server processes running the timers at once change an alarm, and write its event, exactly once.
The clock is injected: tests run `AlarmTimers.run_once` on simulated time.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Awaitable, Callable
from datetime import datetime, timedelta
from typing import Any, cast

from sqlalchemy import CursorResult, select, update
from sqlalchemy.orm import Session, sessionmaker

from backend.config import Settings
from backend.services.notify import alarm_changed
from db.models import Alarm, AlarmEvent, utcnow

__all__ = ["AlarmTimers", "escalate_due", "shelve", "start_timers", "unshelve", "unshelve_due"]

log = logging.getLogger("ema.alarms")


def _changed(session: Session, alarm: Alarm, where: list[Any], values: dict[str, Any]) -> bool:
    """Compare-and-set one alarm row; refreshes ``alarm``; True when this call changed it."""
    result = session.execute(
        update(Alarm)
        .where(Alarm.id == alarm.id, *where)
        .values(**values)
        .execution_options(synchronize_session=False)
    )
    session.refresh(alarm)
    return cast("CursorResult[Any]", result).rowcount == 1


def _event(session: Session, alarm: Alarm, kind: str, actor: str, at: datetime, **detail: object) -> None:
    session.add(AlarmEvent(alarm_pk=alarm.id, at=at, kind=kind, actor=actor, detail=dict(detail)))


def shelve(session: Session, alarm: Alarm, actor: str, reason: str, until: datetime, now: datetime) -> bool:
    """Shelve (or re-shelve, with a new end time and reason) an open alarm until ``until``.

    False when the alarm has closed meanwhile (nothing changed)."""
    if not _changed(
        session,
        alarm,
        [Alarm.is_open.is_(True)],
        {
            "shelved_until": until,
            "shelved_at": now,
            "shelved_by": actor,
            "shelve_reason": reason,
            "updated_at": now,
        },
    ):
        return False
    _event(session, alarm, "shelved", actor, now, reason=reason, until=until.isoformat())
    return True


def unshelve(session: Session, alarm: Alarm, actor: str, now: datetime, comment: str = "") -> bool:
    """End a shelf; False when it is not shelved (any more). Notifies the alarm's state."""
    seen = alarm.shelved_until
    if seen is None:
        return False
    values: dict[str, Any] = {"shelved_until": None, "updated_at": now}
    if alarm.state == "active_unacknowledged":
        values["escalation_since"] = now  # the shelf paused the escalation clock
    if not _changed(session, alarm, [Alarm.shelved_until == seen], values):
        return False
    detail: dict[str, object] = {"comment": comment} if comment else {"reason": "the shelf ran out"}
    _event(session, alarm, "unshelved", actor, now, **detail)
    alarm_changed(session, alarm, "updated")
    return True


def unshelve_due(session: Session, now: datetime) -> int:
    """Unshelve every alarm whose shelf ended by ``now``; returns how many."""
    due = session.scalars(select(Alarm).where(Alarm.shelved_until.is_not(None), Alarm.shelved_until <= now))
    return sum(unshelve(session, alarm, "system", now) for alarm in list(due))


def escalate_due(session: Session, now: datetime, after_s: float, max_level: int) -> int:
    """Escalate every active, unacknowledged, unshelved alarm overdue by ``after_s``; how many.

    Parameters
    ----------
    now : datetime
        The time to judge by.
    after_s : float
        Time an alarm may stay unacknowledged at one level [s]; 0 turns escalation off.
    max_level : int
        Highest level.
    """
    if after_s <= 0:
        return 0
    limit = now - timedelta(seconds=after_s)
    due = session.scalars(
        select(Alarm).where(
            Alarm.state == "active_unacknowledged",
            Alarm.shelved_until.is_(None),
            Alarm.escalation_level < max_level,
            Alarm.escalation_since.is_not(None),
            Alarm.escalation_since <= limit,
        )
    )
    n = 0
    for alarm in list(due):
        level = alarm.escalation_level
        won = _changed(
            session,
            alarm,
            [Alarm.escalation_level == level, Alarm.state == "active_unacknowledged"],
            {"escalation_level": level + 1, "escalation_since": now, "escalated_at": now, "updated_at": now},
        )
        if won:
            hours = after_s / 3600.0
            _event(
                session,
                alarm,
                "escalation",
                "system",
                now,
                level=level + 1,
                severity=alarm.severity,
                reason=f"not acknowledged for {hours:g} h",
            )
            alarm_changed(session, alarm, "updated")
            n += 1
    return n


class AlarmTimers:
    """Unshelves and escalates on a clock; `run` is the lifespan task, `run_once` one round.

    Parameters
    ----------
    sessions
        The application's session factory.
    settings
        ``alarm_escalate_after_s``, ``alarm_escalation_max``, ``alarm_timer_poll_s``.
    clock
        Now, timezone-aware (tests inject a simulated clock).
    """

    def __init__(
        self, sessions: sessionmaker[Session], settings: Settings, clock: Callable[[], datetime] = utcnow
    ) -> None:
        self.sessions = sessions
        self.settings = settings
        self.clock = clock

    def run_once(self) -> tuple[int, int]:
        """One round, in one transaction: (alarms unshelved, alarms escalated)."""
        now = self.clock()
        with self.sessions() as session:
            unshelved = unshelve_due(session, now)
            escalated = escalate_due(
                session, now, self.settings.alarm_escalate_after_s, self.settings.alarm_escalation_max
            )
            session.commit()
        return unshelved, escalated

    async def run(self, stop: asyncio.Event) -> None:
        """Until ``stop``: a round every ``alarm_timer_poll_s``."""
        while not stop.is_set():
            try:
                await asyncio.to_thread(self.run_once)
            except Exception:  # the database is away for a moment: the next round catches up
                log.exception("alarm timers: a round failed")
            try:
                await asyncio.wait_for(stop.wait(), self.settings.alarm_timer_poll_s)
            except TimeoutError:
                pass


def start_timers(sessions: sessionmaker[Session], settings: Settings) -> Callable[[], Awaitable[None]]:
    """Start `AlarmTimers` as a task of the running loop; returns the coroutine that stops it."""
    stop = asyncio.Event()
    task = asyncio.create_task(AlarmTimers(sessions, settings).run(stop))

    async def stopper() -> None:
        stop.set()
        await task

    return stopper
