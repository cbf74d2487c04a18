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

from db.models import Actuator, Alarm, TestRun, Webhook, WebhookDelivery, utcnow

__all__ = [
    "EVENT_TYPES",
    "alarm_changed",
    "emit",
    "history_rewrite",
    "payload",
    "status_changed",
    "upload_refused",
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


def _actuator_id(session: Session, alarm: Alarm) -> str:
    a = session.get(Actuator, alarm.actuator_pk)
    return a.actuator_id if a is not None else ""


def alarm_changed(session: Session, alarm: Alarm, kind: str) -> None:
    """``alarm.<kind>`` (raised, updated, acknowledged, cleared) with the alarm as the API gives it.

    A shelved alarm notifies nobody; its unshelving sends ``alarm.updated`` with its state then."""
    from backend.api.presenters import alarm_public  # it imports the health service, which imports us

    if alarm.shelved_until is not None:
        return

    aid = _actuator_id(session, alarm)
    emit(session, f"alarm.{kind}", alarm_public(alarm, aid).model_dump(mode="json"), aid)


def status_changed(session: Session, a: Actuator, previous: str) -> None:
    """``actuator.status_changed`` with the actuator as the API gives it and its previous status."""
    from backend.api.presenters import actuator_public

    if _QUIET.get() or not session.scalar(select(Webhook.id).where(Webhook.enabled.is_(True)).limit(1)):
        return  # building the actuator's view costs two queries: skip it when nobody listens
    session.flush()
    data = actuator_public(session, a).model_dump(mode="json")
    data["previous_status"] = previous
    emit(session, "actuator.status_changed", data, a.actuator_id)


def upload_refused(session: Session, t: TestRun, a: Actuator) -> None:
    """``test.refused`` with the test as the API gives it (its reasons in ``analysis.reasons``)."""
    from backend.api.presenters import test_public

    if t.accepted:
        return
    emit(
        session,
        "test.refused",
        test_public(t, a.actuator_id, t.health).model_dump(mode="json"),
        a.actuator_id,
    )
