"""Alarm lifecycle in the style of ISA-18.2: raised, acknowledged, returned to normal, cleared.

States: ``active_unacknowledged`` -> (ack) ``active_acknowledged`` -> (normal) ``cleared``;
``active_unacknowledged`` -> (normal) ``cleared_unacknowledged`` -> (ack) ``cleared``. One open
alarm per actuator and cause: a worsening (watch -> alarm) updates it instead of adding another.
An alarm is open until it is both cleared and acknowledged.

Hysteresis (`backend.services.alarm_hysteresis`): an alarm rises at once, but clears, or softens from alarm
to watch, only once its condition has been back past the recovery margin for a few tests.
Shelved alarms (`backend.services.alarm_timers`) change as usual but notify nobody.
"""

from __future__ import annotations

from dataclasses import dataclass

from sqlalchemy import select, update
from sqlalchemy.orm import Session

from actuator.health import FAULT_FAMILIES, LOOP_FAULT_FAMILIES
from backend.services.alarm_hysteresis import Hysteresis
from backend.services.notify import alarm_changed
from db.models import Actuator, Alarm, AlarmEvent, utcnow

__all__ = ["Condition", "acknowledge", "alarm_scope", "sync_alarms"]

SEVERITY_RANK = {"watch": 1, "alarm": 2}


@dataclass(frozen=True)
class Condition:
    """An abnormal condition the health assessment found: a cause with its severity."""

    cause: str
    severity: str
    parameters: tuple[str, ...]
    message: str


def alarm_scope(cause: str) -> str:
    """Which assessment owns an alarm: ``loop`` (closed-loop tests, causes ``loop_*``) or ``test``."""
    return "loop" if cause.startswith("loop_") else "test"


def sync_alarms(
    session: Session,
    actuator: Actuator,
    conditions: list[Condition],
    actor: str = "system",
    hysteresis: Hysteresis | None = None,
    scope: str = "test",
) -> None:
    """Bring the actuator's alarms of one ``scope`` in line with the current conditions (one per cause).

    With ``hysteresis`` an open alarm whose condition is gone or milder keeps its severity until
    it has recovered past the margin; without (no baseline in force, e.g. after a re-baseline)
    it follows the conditions at once. ``scope`` is the assessment the conditions come from
    (`alarm_scope`): the condition monitoring of the perturbation tests, or the closed-loop tests;
    the other's alarms are left alone.
    """
    if not conditions and actuator.open_alarms == 0:
        return  # the usual healthy test: nothing to raise, nothing open to clear
    now = utcnow()
    # FOR UPDATE (PostgreSQL): an acknowledgement in flight finishes first, and is seen
    every_open = session.scalars(
        select(Alarm).where(Alarm.actuator_pk == actuator.id, Alarm.is_open.is_(True)).with_for_update()
    ).all()
    open_alarms = {a.cause: a for a in every_open if alarm_scope(a.cause) == scope}
    others = sum(1 for a in every_open if alarm_scope(a.cause) != scope)
    current = {c.cause: c for c in conditions}
    for cause, cond in current.items():
        alarm = open_alarms.get(cause)
        if alarm is None:
            alarm = Alarm(
                actuator_pk=actuator.id,
                cause=cause,
                severity=cond.severity,
                state="active_unacknowledged",
                parameters=list(cond.parameters),
                message=cond.message,
                raised_at=now,
                updated_at=now,
                escalation_since=now,
            )
            session.add(alarm)
            session.flush()
            _event(session, alarm, "raised", actor, severity=cond.severity, parameters=list(cond.parameters))
            alarm_changed(session, alarm, "raised")
            continue
        before = (alarm.state, alarm.severity)
        severity = cond.severity
        if hysteresis is not None and SEVERITY_RANK[severity] < SEVERITY_RANK[alarm.severity]:
            severity = hysteresis.hold(_family(alarm), alarm.severity) or severity
        if alarm.state == "cleared_unacknowledged":  # back before anyone acknowledged it: same alarm
            alarm.state = "active_unacknowledged"
            alarm.cleared_at = None
            alarm.escalation_since = now
            _event(session, alarm, "reactivated", actor, severity=severity)
        if severity != alarm.severity or list(cond.parameters) != alarm.parameters:
            worse = SEVERITY_RANK[severity] > SEVERITY_RANK[alarm.severity]
            if worse and alarm.state == "active_acknowledged":
                alarm.state = "active_unacknowledged"  # a worse condition needs a new acknowledgement
                alarm.escalation_since, alarm.escalation_level = now, 0
            _event(
                session,
                alarm,
                "escalated" if worse else "updated",
                actor,
                severity=severity,
                parameters=list(cond.parameters),
            )
        alarm.severity = severity
        alarm.parameters = list(cond.parameters)
        alarm.message = cond.message
        alarm.updated_at = now
        if (alarm.state, alarm.severity) != before:
            alarm_changed(session, alarm, "updated")
    for cause, alarm in open_alarms.items():
        if cause in current or alarm.state.startswith("cleared"):
            continue
        kept = hysteresis.hold(_family(alarm), alarm.severity) if hysteresis is not None else None
        if kept is not None:  # not recovered past the margin yet: the alarm stays active
            if kept != alarm.severity:
                _event(session, alarm, "updated", actor, severity=kept, parameters=alarm.parameters)
                alarm.severity, alarm.updated_at = kept, now
                alarm_changed(session, alarm, "updated")
            continue
        alarm.state = "cleared" if alarm.state == "active_acknowledged" else "cleared_unacknowledged"
        alarm.is_open = alarm.state != "cleared"
        alarm.cleared_at = now
        alarm.updated_at = now
        _event(session, alarm, "returned_to_normal", actor)
        alarm_changed(session, alarm, "cleared")
    still_open = [a for a in open_alarms.values() if a.is_open]
    raised = [c for c in current if c not in open_alarms]
    actuator.open_alarms = len(still_open) + len(raised) + others


_ACK = {"active_unacknowledged": "active_acknowledged", "cleared_unacknowledged": "cleared"}
"""The state an acknowledgement leads to, from each state that can be acknowledged."""


def acknowledge(session: Session, alarm: Alarm, actor: str, comment: str) -> bool:
    """Acknowledge an alarm; False when there is nothing to acknowledge (already acknowledged).

    The change is a compare-and-set on the state this session read (``UPDATE ... WHERE state =
    <seen>``): of concurrent acknowledgements of one alarm exactly one changes the row and
    writes the event; the others find the row changed and get False, on SQLite and PostgreSQL
    alike. ``alarm`` is refreshed from the database either way.
    """
    seen = alarm.state
    if seen not in _ACK:
        return False
    now = utcnow()
    done = session.execute(
        update(Alarm)
        .where(Alarm.id == alarm.id, Alarm.state == seen)
        .values(
            state=_ACK[seen],
            is_open=_ACK[seen] != "cleared",
            acknowledged_by=actor,
            acknowledged_at=now,
            comment=comment,
            updated_at=now,
        )
        .execution_options(synchronize_session=False)
    )
    session.refresh(alarm)
    if done.rowcount != 1:  # type: ignore[attr-defined]
        return False
    _event(session, alarm, "acknowledged", actor, comment=comment)
    alarm_changed(session, alarm, "acknowledged")
    return True


def _family(alarm: Alarm) -> tuple[str, ...]:
    """The parameters whose recovery clears an alarm: its cause's family (or those it blamed)."""
    return FAULT_FAMILIES.get(alarm.cause) or LOOP_FAULT_FAMILIES.get(alarm.cause) or tuple(alarm.parameters)


def _event(session: Session, alarm: Alarm, kind: str, actor: str, **detail: object) -> None:
    session.add(AlarmEvent(alarm_pk=alarm.id, at=utcnow(), kind=kind, actor=actor, detail=dict(detail)))
