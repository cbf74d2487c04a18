"""Alarms: list and filter, one alarm with its history, acknowledge, shelve and unshelve."""

from __future__ import annotations

from datetime import timedelta
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query
from sqlalchemy import ColumnElement, func, select

from backend.api.deps import CurrentReader, SessionDep, SettingsDep, requires
from backend.api.params import ActuatorIdQuery, Offset, RowId
from backend.audit import audit
from backend.auth import Principal
from backend.errors import BODY_ERRORS, PROBLEM, require_json
from backend.services.alarm_timers import shelve, unshelve
from backend.services.alarms import acknowledge
from backend.services.lookup import with_actuator
from backend.services.public import alarm_public
from contract.api.schemas import (
    AckRequest,
    AlarmEventPublic,
    AlarmPublic,
    AlarmsPublic,
    ShelveRequest,
    UnshelveRequest,
)
from contract.errors import Conflict, Invalid
from db.models import Actuator, Alarm, AlarmEvent, utcnow

__all__ = ["router"]

router = APIRouter(tags=["alarms"])
State = Literal["active_unacknowledged", "active_acknowledged", "cleared_unacknowledged", "cleared"]


@router.get("/alarms", response_model=AlarmsPublic)
def list_alarms(
    session: SessionDep,
    _: CurrentReader,
    state: Annotated[list[State] | None, Query()] = None,
    severity: Annotated[list[Literal["watch", "alarm"]] | None, Query()] = None,
    actuator_id: ActuatorIdQuery = None,
    open: Annotated[bool | None, Query(description="only open (true) or only closed (false) alarms")] = None,
    shelved: Annotated[
        bool | None, Query(description="only shelved (true) or only unshelved (false)")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Offset = 0,
) -> AlarmsPublic:
    """Alarms, newest first, filterable by state, severity, actuator, open/closed and shelved."""
    where: list[ColumnElement[bool]] = []
    if state:
        where.append(Alarm.state.in_(state))
    if severity:
        where.append(Alarm.severity.in_(severity))
    if actuator_id:
        where.append(Actuator.actuator_id == actuator_id)
    if open is not None:
        where.append(Alarm.is_open.is_(open))
    if shelved is not None:
        where.append(Alarm.shelved_until.is_not(None) if shelved else Alarm.shelved_until.is_(None))
    base = select(Alarm, Actuator.actuator_id).join(Actuator, Actuator.id == Alarm.actuator_pk).where(*where)
    count = session.scalar(select(func.count()).select_from(base.subquery())) or 0
    rows = session.execute(base.order_by(Alarm.raised_at.desc(), Alarm.id.desc()).limit(limit).offset(offset))
    return AlarmsPublic(data=[alarm_public(alarm, aid) for alarm, aid in rows], count=count)


def _alarm(session: SessionDep, alarm_id: int) -> tuple[Alarm, str]:
    alarm, a = with_actuator(session, Alarm, Alarm.id == alarm_id, f"no alarm {alarm_id}")
    return alarm, a.actuator_id


@router.get("/alarms/{alarm_id}", response_model=AlarmPublic, responses={404: PROBLEM})
def read_alarm(alarm_id: RowId, session: SessionDep, _: CurrentReader) -> AlarmPublic:
    """One alarm."""
    alarm, aid = _alarm(session, alarm_id)
    return alarm_public(alarm, aid)


@router.get("/alarms/{alarm_id}/history", response_model=list[AlarmEventPublic], responses={404: PROBLEM})
def alarm_history(alarm_id: RowId, session: SessionDep, _: CurrentReader) -> list[AlarmEventPublic]:
    """Who did what to this alarm, and when (oldest first)."""
    alarm, _aid = _alarm(session, alarm_id)
    rows = session.scalars(select(AlarmEvent).where(AlarmEvent.alarm_pk == alarm.id).order_by(AlarmEvent.id))
    return [AlarmEventPublic(at=e.at, kind=e.kind, actor=e.actor, detail=e.detail) for e in rows]


@router.post(
    "/alarms/{alarm_id}/ack",
    response_model=AlarmPublic,
    responses={404: PROBLEM, 409: PROBLEM, **BODY_ERRORS},
    dependencies=[Depends(require_json)],
)
def ack_alarm(
    alarm_id: RowId,
    body: AckRequest,
    session: SessionDep,
    who: Annotated[Principal, Depends(requires("ack_alarm"))],
) -> AlarmPublic:
    """Acknowledge an alarm with a comment (maintainer or admin)."""
    alarm, aid = _alarm(session, alarm_id)
    if not acknowledge(session, alarm, who.name, body.comment):
        raise Conflict(
            f"alarm {alarm_id} is {alarm.state.replace('_', ' ')}: there is nothing to acknowledge"
        )
    _recount(session, alarm)
    audit(session, who, "alarm.ack", str(alarm_id), actuator_id=aid, comment=body.comment)
    session.commit()
    return alarm_public(alarm, aid)


def _recount(session: SessionDep, alarm: Alarm) -> None:
    """The actuator's ``open_alarms`` after an alarm may have closed."""
    a = session.get(Actuator, alarm.actuator_pk)
    if a is not None:
        a.open_alarms = int(
            session.scalar(
                select(func.count())
                .select_from(Alarm)
                .where(Alarm.actuator_pk == a.id, Alarm.is_open.is_(True))
            )
            or 0
        )


def _bad_until(message: str) -> Invalid:
    return Invalid(f"until: {message}", errors=[{"field": "until", "message": message}])


@router.post(
    "/alarms/{alarm_id}/shelve",
    response_model=AlarmPublic,
    responses={404: PROBLEM, 409: PROBLEM, **BODY_ERRORS},
    dependencies=[Depends(require_json)],
)
def shelve_alarm(
    alarm_id: RowId,
    body: ShelveRequest,
    session: SessionDep,
    settings: SettingsDep,
    who: Annotated[Principal, Depends(requires("shelve_alarm"))],
) -> AlarmPublic:
    """Shelve an open alarm until a time, with a reason (maintainer or admin): it notifies nobody
    until then, and is unshelved by itself at that time. Shelving a shelved alarm moves its end."""
    alarm, aid = _alarm(session, alarm_id)
    now = utcnow()
    longest = timedelta(seconds=settings.alarm_max_shelve_s)
    if body.until <= now:
        raise _bad_until(f"the shelf must end in the future (now is {now.isoformat()})")
    if body.until > now + longest:
        raise _bad_until(
            f"an alarm may be shelved for at most {longest} (EMA_ALARM_MAX_SHELVE_S), "
            f"that is until {(now + longest).isoformat()}"
        )
    if not alarm.is_open or not shelve(session, alarm, who.name, body.reason, body.until, now):
        raise Conflict(f"alarm {alarm_id} is closed (cleared and acknowledged): there is nothing to shelve")
    audit(
        session,
        who,
        "alarm.shelve",
        str(alarm_id),
        actuator_id=aid,
        reason=body.reason,
        until=body.until.isoformat(),
    )
    session.commit()
    return alarm_public(alarm, aid)


@router.post(
    "/alarms/{alarm_id}/unshelve",
    response_model=AlarmPublic,
    responses={404: PROBLEM, 409: PROBLEM, **BODY_ERRORS},
    dependencies=[Depends(require_json)],
)
def unshelve_alarm(
    alarm_id: RowId,
    session: SessionDep,
    who: Annotated[Principal, Depends(requires("shelve_alarm"))],
    body: UnshelveRequest | None = None,
) -> AlarmPublic:
    """End an alarm's shelf before its time (maintainer or admin); receivers get its state."""
    alarm, aid = _alarm(session, alarm_id)
    comment = body.comment if body is not None else ""
    if not unshelve(session, alarm, who.name, utcnow(), comment or f"unshelved by {who.name}"):
        raise Conflict(f"alarm {alarm_id} is not shelved")
    audit(session, who, "alarm.unshelve", str(alarm_id), actuator_id=aid, comment=comment)
    session.commit()
    return alarm_public(alarm, aid)
