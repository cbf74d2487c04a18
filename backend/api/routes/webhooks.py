"""Webhooks (admin): register endpoints, see their deliveries and attempts, test and replay."""

from __future__ import annotations

import base64
import secrets
from datetime import datetime
from typing import Annotated, Literal

from fastapi import APIRouter, Depends, Query
from fastapi.concurrency import run_in_threadpool
from pydantic import BaseModel, ConfigDict, Field, field_validator
from sqlalchemy import func, select

from backend.api.deps import SessionDep, SettingsDep, requires
from backend.api.params import Offset, RowId
from backend.audit import audit
from backend.auth import Principal
from backend.errors import BODY_ERRORS, PROBLEM, require_json
from backend.webhooks.events import EVENT_TYPES, TEST_EVENT, emit
from backend.webhooks.urls import UrlRefused, check_address, check_syntax
from contract.errors import Conflict, Invalid, NotFound
from db.models import Webhook, WebhookAttempt, WebhookDelivery, utcnow

__all__ = ["router"]

router = APIRouter(tags=["webhooks"])
Admin = Annotated[Principal, Depends(requires("manage_webhooks"))]
EventType = Literal[
    "alarm.raised",
    "alarm.updated",
    "alarm.acknowledged",
    "alarm.cleared",
    "actuator.status_changed",
    "test.refused",
]
assert set(EventType.__args__) == set(EVENT_TYPES)  # type: ignore[attr-defined]


def _url(v: str) -> str:
    try:
        return check_syntax(v)
    except UrlRefused as exc:
        raise ValueError(str(exc)) from None


class WebhookCreate(BaseModel):
    """Register an endpoint for some event types."""

    model_config = ConfigDict(extra="forbid")
    url: str = Field(max_length=2000, examples=["https://cmms.example.com/hooks/ema"])
    events: list[EventType] = Field(min_length=1, examples=[["alarm.raised", "alarm.cleared"]])
    description: str = Field(default="", max_length=500)

    _check_url = field_validator("url")(_url)


class WebhookUpdate(BaseModel):
    """Change an endpoint's URL, events, description, or switch it off."""

    model_config = ConfigDict(extra="forbid")
    url: str | None = Field(default=None, max_length=2000)
    events: list[EventType] | None = Field(default=None, min_length=1)
    description: str | None = Field(default=None, max_length=500)
    enabled: bool | None = None

    @field_validator("url")
    @classmethod
    def _check_url(cls, v: str | None) -> str | None:
        return None if v is None else _url(v)


class WebhookPublic(BaseModel):
    id: int
    url: str
    events: list[str]
    description: str
    enabled: bool
    created_by: str
    created_at: datetime
    updated_at: datetime


class WebhooksPublic(BaseModel):
    data: list[WebhookPublic]
    count: int


class WebhookCreated(WebhookPublic):
    secret: str = Field(description="the signing secret (whsec_...): shown this once, keep it")


class AttemptPublic(BaseModel):
    at: datetime
    status_code: int | None
    error: str | None
    duration_ms: float


class DeliveryPublic(BaseModel):
    id: int
    webhook_id: int
    msg_id: str = Field(description="the webhook-id header, the same on every retry and replay")
    event_type: str
    lane: str
    state: Literal["pending", "delivered", "failed"]
    created_at: datetime
    next_attempt_at: datetime | None
    delivered_at: datetime | None
    last_error: str | None
    attempts: list[AttemptPublic]


class DeliveriesPublic(BaseModel):
    data: list[DeliveryPublic]
    count: int


def _public(h: Webhook) -> WebhookPublic:
    return WebhookPublic(
        id=h.id,
        url=h.url,
        events=list(h.events),
        description=h.description,
        enabled=h.enabled,
        created_by=h.created_by,
        created_at=h.created_at,
        updated_at=h.updated_at,
    )


def _delivery(d: WebhookDelivery, attempts: list[WebhookAttempt]) -> DeliveryPublic:
    return DeliveryPublic(
        id=d.id,
        webhook_id=d.webhook_id,
        msg_id=d.msg_id,
        event_type=d.event_type,
        lane=d.lane,
        state=d.state,
        created_at=d.created_at,
        next_attempt_at=d.next_attempt_at if d.state == "pending" else None,
        delivered_at=d.delivered_at,
        last_error=d.last_error,
        attempts=[
            AttemptPublic(at=a.at, status_code=a.status_code, error=a.error, duration_ms=a.duration_ms)
            for a in attempts
        ],
    )


async def _check_reachable(url: str, allow_private: bool) -> None:
    try:
        await run_in_threadpool(check_address, url, allow_private)
    except UrlRefused as exc:
        raise Invalid(f"url: {exc}", errors=[{"field": "url", "message": str(exc)}]) from None


def _load(session: SessionDep, webhook_id: int) -> Webhook:
    h = session.get(Webhook, webhook_id)
    if h is None:
        raise NotFound(f"no webhook {webhook_id}")
    return h


def _new_secret() -> str:
    return "whsec_" + base64.b64encode(secrets.token_bytes(32)).decode()


@router.post(
    "/webhooks",
    status_code=201,
    response_model=WebhookCreated,
    responses={**BODY_ERRORS, 422: PROBLEM},
    dependencies=[Depends(require_json)],
)
async def create_webhook(
    body: WebhookCreate, session: SessionDep, settings: SettingsDep, who: Admin
) -> WebhookCreated:
    """Register an endpoint (admin). The answer carries the signing secret, shown only this once."""
    await _check_reachable(body.url, settings.webhook_allow_private)
    h = Webhook(
        url=body.url,
        events=list(dict.fromkeys(body.events)),
        description=body.description,
        secret=_new_secret(),
        enabled=True,
        created_by=who.name,
    )
    session.add(h)
    session.flush()
    audit(session, who, "webhook.create", str(h.id), url=h.url, events=h.events)
    session.commit()
    return WebhookCreated(**_public(h).model_dump(), secret=h.secret)


@router.get("/webhooks", response_model=WebhooksPublic)
def list_webhooks(
    session: SessionDep,
    _: Admin,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Offset = 0,
) -> WebhooksPublic:
    """The registered endpoints, oldest first (admin); secrets are never shown again."""
    count = session.scalar(select(func.count()).select_from(Webhook)) or 0
    rows = session.scalars(select(Webhook).order_by(Webhook.id).limit(limit).offset(offset))
    return WebhooksPublic(data=[_public(h) for h in rows], count=count)


@router.get("/webhooks/{webhook_id}", response_model=WebhookPublic, responses={404: PROBLEM})
def read_webhook(webhook_id: RowId, session: SessionDep, _: Admin) -> WebhookPublic:
    """One endpoint (admin)."""
    return _public(_load(session, webhook_id))


@router.patch(
    "/webhooks/{webhook_id}",
    response_model=WebhookPublic,
    responses={**BODY_ERRORS, 404: PROBLEM, 422: PROBLEM},
    dependencies=[Depends(require_json)],
)
async def update_webhook(
    webhook_id: RowId, body: WebhookUpdate, session: SessionDep, settings: SettingsDep, who: Admin
) -> WebhookPublic:
    """Change an endpoint (admin); a new URL is checked as on creation."""
    h = _load(session, webhook_id)
    changes = body.model_dump(exclude_unset=True)
    if changes.get("url") is not None:
        await _check_reachable(changes["url"], settings.webhook_allow_private)
    for key in ("url", "description", "enabled"):
        if changes.get(key) is not None:
            setattr(h, key, changes[key])
    if changes.get("events") is not None:
        h.events = list(dict.fromkeys(changes["events"]))
    h.updated_at = utcnow()
    audit(session, who, "webhook.update", str(h.id), **{k: v for k, v in changes.items() if v is not None})
    session.commit()
    return _public(h)


@router.delete("/webhooks/{webhook_id}", status_code=204, responses={404: PROBLEM})
def delete_webhook(webhook_id: RowId, session: SessionDep, who: Admin) -> None:
    """Remove an endpoint and its pending deliveries (admin)."""
    h = _load(session, webhook_id)
    audit(session, who, "webhook.delete", str(h.id), url=h.url)
    session.delete(h)
    session.commit()


@router.post(
    "/webhooks/{webhook_id}/test", status_code=202, response_model=DeliveryPublic, responses={404: PROBLEM}
)
def test_webhook(webhook_id: RowId, session: SessionDep, who: Admin) -> DeliveryPublic:
    """Queue a ``webhook.test`` event for this endpoint only; follow it in its deliveries."""
    h = _load(session, webhook_id)
    data = {"webhook_id": h.id, "message": "a test event from EMA fleet health", "requested_by": who.name}
    (row,) = emit(session, TEST_EVENT, data, "test", only=h)
    audit(session, who, "webhook.test", str(h.id))
    session.commit()
    return _delivery(row, [])


@router.get("/webhooks/{webhook_id}/deliveries", response_model=DeliveriesPublic, responses={404: PROBLEM})
def list_deliveries(
    webhook_id: RowId,
    session: SessionDep,
    _: Admin,
    state: Annotated[list[Literal["pending", "delivered", "failed"]] | None, Query()] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 50,
    offset: Annotated[int, Query(ge=0)] = 0,
) -> DeliveriesPublic:
    """The endpoint's deliveries, newest first, each with its attempts (admin)."""
    _load(session, webhook_id)
    where = [WebhookDelivery.webhook_id == webhook_id]
    if state:
        where.append(WebhookDelivery.state.in_(state))
    count = session.scalar(select(func.count()).select_from(WebhookDelivery).where(*where)) or 0
    rows = list(
        session.scalars(
            select(WebhookDelivery)
            .where(*where)
            .order_by(WebhookDelivery.id.desc())
            .limit(limit)
            .offset(offset)
        )
    )
    attempts: dict[int, list[WebhookAttempt]] = {d.id: [] for d in rows}
    if rows:
        for a in session.scalars(
            select(WebhookAttempt)
            .where(WebhookAttempt.delivery_id.in_(list(attempts)))
            .order_by(WebhookAttempt.id)
        ):
            attempts[a.delivery_id].append(a)
    return DeliveriesPublic(data=[_delivery(d, attempts[d.id]) for d in rows], count=count)


@router.post(
    "/webhooks/{webhook_id}/deliveries/{delivery_id}/replay",
    status_code=202,
    response_model=DeliveryPublic,
    responses={404: PROBLEM, 409: PROBLEM},
)
def replay_delivery(webhook_id: RowId, delivery_id: RowId, session: SessionDep, who: Admin) -> DeliveryPublic:
    """Send a delivery again, with the same ``webhook-id`` and body (admin); its tries start over."""
    d = session.get(WebhookDelivery, delivery_id)
    if d is None or d.webhook_id != webhook_id:
        raise NotFound(f"webhook {webhook_id} has no delivery {delivery_id}")
    if d.state == "pending":
        raise Conflict(f"delivery {delivery_id} is still pending: it will be sent without a replay")
    d.state, d.attempts, d.next_attempt_at, d.leased_until = "pending", 0, utcnow(), None
    audit(session, who, "webhook.replay", str(d.id), msg_id=d.msg_id)
    session.commit()
    attempts = list(
        session.scalars(
            select(WebhookAttempt).where(WebhookAttempt.delivery_id == d.id).order_by(WebhookAttempt.id)
        )
    )
    return _delivery(d, attempts)
