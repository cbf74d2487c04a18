"""Fleet-level views and settings: summary, fleet thresholds, audit log."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Depends, Query
from sqlalchemy import func, select

from backend.api.deps import CurrentReader, SessionDep, SettingsDep, requires
from backend.api.params import Offset
from backend.audit import audit
from backend.auth import Principal
from backend.errors import BODY_ERRORS, require_json
from backend.services.health import clock_json, fleet_thresholds, refresh_health, set_fleet_thresholds
from backend.services.public import actuator_public
from contract.api.health import AuditPublic, ThresholdsPublic
from contract.api.schemas import ClockPublic, FleetSummary, SeedingProgress, ThresholdsOverride
from contract.errors import Forbidden
from db.models import Actuator, Alarm, AuditEntry

__all__ = ["router"]

router = APIRouter(tags=["fleet"])


@router.get("/fleet/summary", response_model=FleetSummary)
def summary(
    session: SessionDep,
    settings: SettingsDep,
    _: CurrentReader,
    worst: Annotated[int, Query(ge=0, le=100)] = 10,
) -> FleetSummary:
    """Counts by status and by alarm state, and the actuators to look at first; while a history
    load is under way (``EMA_SEEDING_TOTAL``, as in the demo), how far it got."""
    by_status = {"ok": 0, "watch": 0, "alarm": 0, "unknown": 0}
    for status, n in session.execute(select(Actuator.status, func.count()).group_by(Actuator.status)):
        by_status[status] = n
    open_alarms = dict(
        session.execute(
            select(Alarm.state, func.count()).where(Alarm.is_open.is_(True)).group_by(Alarm.state)
        ).all()
    )
    rows = session.scalars(
        select(Actuator)
        .where(Actuator.status.in_(("alarm", "watch")))
        .order_by((Actuator.status == "alarm").desc(), Actuator.worst_change_pct.desc().nulls_last())
        .limit(worst)
    )
    return FleetSummary(
        count=sum(by_status.values()),
        by_status=by_status,
        open_alarms={str(k): int(v) for k, v in open_alarms.items()},
        worst=[actuator_public(session, a) for a in rows],
        clock=ClockPublic(**clock_json(settings)),
        seeding=_seeding(session, settings.seeding_total),
    )


@router.get("/fleet/clock", response_model=ClockPublic)
def clock(settings: SettingsDep, _: CurrentReader) -> ClockPublic:
    """The clock of the tests' timestamps, and so of every time to alarm: ``rate`` 1 on a plant;
    the demo (``EMA_CLOCK_RATE=1440``) ages its simulated actuators a day a minute."""
    return ClockPublic(**clock_json(settings))


def _seeding(session: SessionDep, total: int | None) -> SeedingProgress | None:
    """The history load's progress, None once its ``total`` tests are stored (or without one)."""
    if total is None:
        return None
    done = session.scalar(select(func.coalesce(func.sum(Actuator.tests_count), 0))) or 0
    return SeedingProgress(done=int(done), total=total) if done < total else None


@router.get("/fleet/thresholds", response_model=ThresholdsPublic)
def read_fleet_thresholds(session: SessionDep, _: CurrentReader) -> dict[str, Any]:
    """The fleet's health thresholds (defaults merged with the fleet overrides)."""
    return fleet_thresholds(session)


@router.put(
    "/fleet/thresholds",
    response_model=ThresholdsPublic,
    responses=BODY_ERRORS,
    dependencies=[Depends(require_json)],
)
def write_fleet_thresholds(
    session: SessionDep,
    settings: SettingsDep,
    who: Annotated[Principal, Depends(requires("fleet_settings"))],
    body: ThresholdsOverride,
) -> dict[str, Any]:
    """Set fleet-wide threshold overrides (admin); every actuator is re-assessed with them."""
    override = body.to_override()
    result = set_fleet_thresholds(session, override)
    for a in session.scalars(select(Actuator)):
        refresh_health(session, a, settings)
    audit(session, who, "fleet.thresholds", "fleet", **override)
    session.commit()
    return result


@router.get("/audit", response_model=AuditPublic)
def read_audit(
    session: SessionDep,
    who: CurrentReader,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    offset: Offset = 0,
) -> dict[str, Any]:
    """The audit log, newest first (admin and maintainer keys)."""
    if who.role not in ("admin", "maintainer"):
        raise Forbidden("the audit log is for maintainer and admin keys")
    count = session.scalar(select(func.count()).select_from(AuditEntry)) or 0
    rows = session.scalars(select(AuditEntry).order_by(AuditEntry.id.desc()).limit(limit).offset(offset))
    data = [
        {
            "at": e.at.isoformat(),
            "actor": e.actor,
            "role": e.role,
            "action": e.action,
            "target": e.target,
            "detail": e.detail,
        }
        for e in rows
    ]
    return {"data": data, "count": count}
