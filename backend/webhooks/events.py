"""Writing events into the outbox, in the caller's transaction (the outbox pattern).

Each event becomes one delivery row per enabled webhook subscribed to its type, with one
``webhook-id`` (``msg_...``) shared by those rows and kept on every retry and replay. The body is
fixed here, ``{"type", "timestamp", "data"}`` with ``data`` the resource as the REST API gives it,
so what is signed and sent later is exactly what was true when the change committed.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from datetime import datetime
from typing import Any

import orjson
from sqlalchemy import select
from sqlalchemy.orm import Session

from db.models import Webhook, WebhookDelivery, utcnow

__all__ = [
    "EVENT_TYPES",
    "emit",
    "history_rewrite",
    "payload",
    "quiet",
]

EVENT_TYPES = (
    "alarm.raised",
    "alarm.updated",
    "alarm.acknowledged",
    "alarm.cleared",
    "actuator.status_changed",
    "test.refused",
)
TEST_EVENT = "webhook.test"  # sent by POST /webhooks/{id}/test only

_QUIET: ContextVar[bool] = ContextVar("ema_webhooks_quiet", default=False)


@contextmanager
def history_rewrite() -> Iterator[None]:
    """Queue no events inside: the history is being recomputed (``ema reanalyze --confirm``).

    Alarms and statuses that a re-analysis changes are facts about the past, already told (or
    not) when they happened; the alarm events in the database still record the change.
    """
    token = _QUIET.set(True)
    try:
        yield
    finally:
        _QUIET.reset(token)


def quiet() -> bool:
    """Whether events are held back now (inside `history_rewrite`)."""
    return _QUIET.get()


def new_msg_id() -> str:
    """A Standard Webhooks message id."""
    return f"msg_{uuid.uuid4().hex}"


def payload(event_type: str, data: dict[str, Any], at: datetime) -> str:
    """The JSON body of a delivery."""
    body = {"type": event_type, "timestamp": at.isoformat().replace("+00:00", "Z"), "data": data}
    return orjson.dumps(body).decode()


def emit(
    session: Session,
    event_type: str,
    data: dict[str, Any],
    lane: str,
    *,
    only: Webhook | None = None,
    at: datetime | None = None,
) -> list[WebhookDelivery]:
    """Queue an event for every enabled webhook that subscribed to it (or for ``only``).

    ``lane`` orders the deliveries to one webhook (the actuator id): they are sent one after the
    other. Nothing is sent here: the rows commit, or roll back, with the caller's change. Inside
    `history_rewrite` nothing is queued.
    """
    if _QUIET.get():
        return []
    hooks = (
        [only]
        if only is not None
        else [
            h
            for h in session.scalars(select(Webhook).where(Webhook.enabled.is_(True)))
            if event_type in h.events
        ]
    )
    if not hooks:
        return []
    at = at or utcnow()
    body = payload(event_type, data, at)
    msg_id = new_msg_id()
    rows = [
        WebhookDelivery(
            webhook_id=h.id,
            msg_id=msg_id,
            event_type=event_type,
            lane=lane[:64],
            payload=body,
            state="pending",
            attempts=0,
            created_at=at,
            next_attempt_at=at,
        )
        for h in hooks
    ]
    session.add_all(rows)
    return rows
