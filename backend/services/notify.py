"""The webhook events of the backend's changes: an alarm's, an actuator's status, a refused upload.

Each carries the resource as the REST API gives it (`backend.services.public`) and goes into the
outbox in the caller's transaction (`backend.webhooks.events.emit`).
"""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.services.public import actuator_public, alarm_public, test_public
from backend.webhooks.events import emit, quiet
from db.models import Actuator, Alarm, TestRun, Webhook

__all__ = ["alarm_changed", "status_changed", "upload_refused"]


def _actuator_id(session: Session, alarm: Alarm) -> str:
    a = session.get(Actuator, alarm.actuator_pk)
    return a.actuator_id if a is not None else ""


def alarm_changed(session: Session, alarm: Alarm, kind: str) -> None:
    """``alarm.<kind>`` (raised, updated, acknowledged, cleared) with the alarm as the API gives it.

    A shelved alarm notifies nobody; its unshelving sends ``alarm.updated`` with its state then."""
    if alarm.shelved_until is not None:
        return

    aid = _actuator_id(session, alarm)
    emit(session, f"alarm.{kind}", alarm_public(alarm, aid).model_dump(mode="json"), aid)


def status_changed(session: Session, a: Actuator, previous: str) -> None:
    """``actuator.status_changed`` with the actuator as the API gives it and its previous status."""
    if quiet() or not session.scalar(select(Webhook.id).where(Webhook.enabled.is_(True)).limit(1)):
        return  # building the actuator's view costs two queries: skip it when nobody listens
    session.flush()
    data = actuator_public(session, a).model_dump(mode="json")
    data["previous_status"] = previous
    emit(session, "actuator.status_changed", data, a.actuator_id)


def upload_refused(session: Session, t: TestRun, a: Actuator) -> None:
    """``test.refused`` with the test as the API gives it (its reasons in ``analysis.reasons``)."""
    if t.accepted:
        return
    emit(
        session,
        "test.refused",
        test_public(t, a.actuator_id, t.health).model_dump(mode="json"),
        a.actuator_id,
    )
