"""Which actuators a gateway runs closed loop: the gateway reports them, the dashboard asks.

``ema gateway --closed-loop`` says every half minute which actuators' position loops it runs
(``PUT /live-loops``); a report holds for its ``ttl_s`` and replaces the gateway's previous one, so
a gateway that stops reporting drops out by itself. The dashboard offers the live view of an
actuator only while a gateway runs its loop (``GET /live-loops?actuator_id=``).
"""

from __future__ import annotations

from datetime import datetime, timedelta
from typing import Annotated

from fastapi import APIRouter, Depends
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import delete, select

from backend.api.deps import CurrentReader, SessionDep, requires
from backend.api.params import ActuatorIdQuery
from backend.auth import Principal
from backend.errors import BODY_ERRORS, require_json
from contract.vocabulary import ActuatorId
from db.models import LiveLoop, utcnow

__all__ = ["router"]

router = APIRouter(tags=["live-loops"])

#: How long a report holds when the gateway gives no ``ttl_s`` [s]: three of its reports.
DEFAULT_TTL_S = 90.0
MAX_LOOPS = 4096


class LiveLoopsReport(BaseModel):
    """A gateway's closed loops, as it runs them now (an empty list: none)."""

    model_config = ConfigDict(extra="forbid")
    actuator_ids: list[ActuatorId] = Field(
        max_length=MAX_LOOPS, description="the actuators it runs closed loop"
    )
    ttl_s: float = Field(
        default=DEFAULT_TTL_S,
        ge=5.0,
        le=86_400.0,
        strict=True,
        description="how long the report holds without a new one [s]",
    )


class LiveLoopPublic(BaseModel):
    """One actuator's live loop: which gateway runs it (its key's name), when it said so, until
    when that holds."""

    actuator_id: str
    gateway: str
    reported_at: datetime
    expires_at: datetime


class LiveLoopsPublic(BaseModel):
    data: list[LiveLoopPublic]
    count: int


def _public(r: LiveLoop) -> LiveLoopPublic:
    return LiveLoopPublic(
        actuator_id=r.actuator_id, gateway=r.gateway, reported_at=r.reported_at, expires_at=r.expires_at
    )


@router.put(
    "/live-loops",
    response_model=LiveLoopsPublic,
    responses=BODY_ERRORS,
    dependencies=[Depends(require_json)],
)
def report_live_loops(
    body: LiveLoopsReport,
    session: SessionDep,
    who: Annotated[Principal, Depends(requires("report_live_loops"))],
) -> LiveLoopsPublic:
    """Say which actuators this gateway runs closed loop now: replaces the previous report made
    with the same key, and holds for ``ttl_s``."""
    assert who.key_id is not None  # a key's principal (public readers may not report)
    now = utcnow()
    until = now + timedelta(seconds=body.ttl_s)
    name = who.name or f"key {who.key_id}"
    session.execute(delete(LiveLoop).where(LiveLoop.key_id == who.key_id))
    rows = [
        LiveLoop(key_id=who.key_id, gateway=name, actuator_id=a, reported_at=now, expires_at=until)
        for a in dict.fromkeys(body.actuator_ids)  # each once, in the gateway's order
    ]
    session.add_all(rows)
    session.commit()
    return LiveLoopsPublic(data=[_public(r) for r in rows], count=len(rows))


@router.get("/live-loops", response_model=LiveLoopsPublic)
def list_live_loops(
    session: SessionDep,
    _: CurrentReader,
    actuator_id: ActuatorIdQuery = None,
) -> LiveLoopsPublic:
    """The actuators some gateway runs closed loop now (reports not yet expired), by actuator id."""
    q = select(LiveLoop).where(LiveLoop.expires_at > utcnow())
    if actuator_id:
        q = q.where(LiveLoop.actuator_id == actuator_id)
    rows = list(session.scalars(q.order_by(LiveLoop.actuator_id, LiveLoop.gateway).limit(MAX_LOOPS)))
    return LiveLoopsPublic(data=[_public(r) for r in rows], count=len(rows))
