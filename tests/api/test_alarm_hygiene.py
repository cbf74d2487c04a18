"""Alarm hygiene (ISA-18.2): hysteresis, shelving and escalation, on SQLite and PostgreSQL.

The tests' estimates are written straight into the store and assessed by the real health and
alarm code (`refresh_health`), so a series of friction values is exact and fast: no analysis. The
alarm timers run on a simulated clock (`AlarmTimers.run_once`); the application's own timer task is
kept out of the way by a long poll.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from typing import Any

import orjson
import pytest
from sqlalchemy import select

from actuator.model.params import REFERENCE
from backend.config import Settings
from backend.services.alarm_timers import AlarmTimers
from backend.services.health import refresh_health
from db.models import PARAMS, Actuator, Alarm, AlarmEvent, AuditEntry, TestRun, WebhookDelivery
from tests.api.conftest import CONSTANTS, Api, ApiWith

STD = 0.004  # each test's reported std, relative: u(D) is about 0.44 % of D


class Plant:
    """One actuator whose tests are stored and assessed one by one, as uploads are."""

    def __init__(self, api: Api, settings: Settings, actuator_id: str = "EMA-0001") -> None:
        app: Any = api.client.app
        self.sessions = app.state.sessions
        self.settings = settings
        self.day = 0
        r = api.post("/api/v1/actuators", {"actuator_id": actuator_id, "constants": CONSTANTS})
        assert r.status_code == 201, r.text
        with self.sessions() as session:
            self.pk = session.scalar(select(Actuator.id).where(Actuator.actuator_id == actuator_id))
        for _ in range(5):
            self.test(0.0)  # the baseline

    def test(self, d_change_pct: float) -> None:
        """Store and assess one accepted test whose friction D is off by ``d_change_pct`` [%]."""
        self.day += 1
        values = {k: getattr(REFERENCE, k) for k in PARAMS}
        values["D"] *= 1.0 + d_change_pct / 100.0
        with self.sessions() as session:
            a = session.get(Actuator, self.pk)
            t = TestRun(
                test_uid=str(uuid.uuid4()),
                actuator_pk=self.pk,
                started_at=datetime(2026, 1, 1, tzinfo=UTC) + timedelta(days=self.day),
                digest=uuid.uuid4().hex,
                n_samples=4000,
                accepted=True,
                **{f"p_{k}": v for k, v in values.items()},
                **{f"s_{k}": STD * v for k, v in values.items()},
            )
            session.add(t)
            session.flush()
            refresh_health(session, a, self.settings, new=t)
            session.commit()

    def alarms(self) -> list[Alarm]:
        with self.sessions() as session:
            return list(session.scalars(select(Alarm).where(Alarm.actuator_pk == self.pk).order_by(Alarm.id)))

    def history(self) -> list[str]:
        with self.sessions() as session:
            return list(session.scalars(select(AlarmEvent.kind).order_by(AlarmEvent.id)))

    def notified(self) -> list[str]:
        """The event types queued for the webhook, in order."""
        with self.sessions() as session:
            return list(session.scalars(select(WebhookDelivery.event_type).order_by(WebhookDelivery.id)))

    def last_payload(self) -> dict[str, Any]:
        with self.sessions() as session:
            body = session.scalars(
                select(WebhookDelivery.payload).order_by(WebhookDelivery.id.desc())
            ).first()
        assert body is not None
        data: dict[str, Any] = orjson.loads(body)
        return data


@pytest.fixture
def hygiene(api_with: ApiWith, settings: Settings) -> Iterator[tuple[Api, Settings]]:
    quiet = {"alarm_timer_poll_s": 3600.0, "webhook_worker": False, "webhook_allow_private": True}
    changed = settings.model_copy(update=quiet)
    with api_with(**quiet) as api:
        hook = {
            "url": "http://127.0.0.1:9/hook",
            "events": ["alarm.raised", "alarm.updated", "alarm.cleared"],
        }
        assert api.post("/api/v1/webhooks", hook, role="admin").status_code == 201
        yield api, changed


# Friction hovering about its 10 % watch threshold: 13 % signals watch by itself, 8.5 % brings
# the detector back to ok but is outside the recovery margin (8 %), so the level flaps.
FLAPPING = [13.0, 8.5, 8.5, 13.0, 8.5, 13.0, 8.5, 8.5, 8.5, 8.5, 13.0, 8.5]


def test_flapping_around_the_threshold_raises_once_and_clears_once(hygiene: tuple[Api, Settings]) -> None:
    api, settings = hygiene
    plant = Plant(api, settings)
    for change in FLAPPING:
        plant.test(change)
    assert plant.history() == ["raised"], "the flapping level neither clears nor raises again"
    (alarm,) = plant.alarms()
    assert alarm.state == "active_unacknowledged" and alarm.severity == "watch"
    plant.test(0.0)
    plant.test(1.0)
    assert plant.alarms()[0].state == "active_unacknowledged", "two good tests are not enough"
    plant.test(-0.5)
    assert plant.history() == ["raised", "returned_to_normal"]
    assert plant.alarms()[0].state == "cleared_unacknowledged"
    assert plant.notified() == ["alarm.raised", "alarm.cleared"]


def test_without_hysteresis_the_same_input_flaps(api_with: ApiWith, settings: Settings) -> None:
    """The oracle above can fail: a margin of 0 and one test to clear give a clear per dip."""
    plain = settings.model_copy(update={"alarm_recovery_margin": 0.0, "alarm_clear_tests": 1})
    with api_with(alarm_recovery_margin=0.0, alarm_clear_tests=1, alarm_timer_poll_s=3600.0) as api:
        plant = Plant(api, plain)
        for change in FLAPPING:
            plant.test(change)
        assert plant.history().count("returned_to_normal") == 4
        assert plant.history().count("reactivated") == 3


def test_an_alarm_softens_to_watch_only_past_the_margin(hygiene: tuple[Api, Settings]) -> None:
    api, settings = hygiene
    plant = Plant(api, settings)
    plant.test(25.0)  # past the 20 % alarm threshold by 11 u: an alarm at once
    assert plant.alarms()[0].severity == "alarm"
    for _ in range(3):
        plant.test(19.0)  # back below the threshold but not 20 % inside it (16 %)
    assert plant.alarms()[0].severity == "alarm"
    plant.test(15.0)
    plant.test(15.0)
    assert plant.alarms()[0].severity == "alarm"
    plant.test(15.0)
    assert plant.alarms()[0].severity == "watch", "three tests inside 16 %: down to watch"
    assert plant.notified() == ["alarm.raised", "alarm.updated"]
    assert plant.last_payload()["data"]["severity"] == "watch"


class Clock:
    def __init__(self) -> None:
        self.now = datetime.now(UTC)

    def __call__(self) -> datetime:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += timedelta(seconds=seconds)


def test_an_unacknowledged_alarm_escalates_on_its_clock(api_with: ApiWith, settings: Settings) -> None:
    hour = 3600.0
    timed = settings.model_copy(update={"alarm_escalate_after_s": hour, "alarm_escalation_max": 2})
    quiet = {"alarm_timer_poll_s": 3600.0, "webhook_worker": False, "webhook_allow_private": True}
    with api_with(alarm_escalate_after_s=hour, alarm_escalation_max=2, **quiet) as api:
        hook = {"url": "http://127.0.0.1:9/hook", "events": ["alarm.updated"]}
        assert api.post("/api/v1/webhooks", hook, role="admin").status_code == 201
        plant = Plant(api, timed)
        clock = Clock()
        timers = AlarmTimers(plant.sessions, timed, clock=clock)
        plant.test(30.0)
        clock.advance(hour - 60.0)
        assert timers.run_once() == (0, 0)
        clock.advance(120.0)
        assert timers.run_once() == (0, 1)
        (alarm,) = plant.alarms()
        assert alarm.escalation_level == 1 and alarm.severity == "alarm"
        assert plant.notified() == ["alarm.updated"]
        body = plant.last_payload()
        assert body["type"] == "alarm.updated" and body["data"]["escalation_level"] == 1
        assert timers.run_once() == (0, 0), "a level per period, not per round"
        clock.advance(hour)
        assert timers.run_once() == (0, 1)
        clock.advance(10 * hour)
        assert timers.run_once() == (0, 0), "no further than the highest level"
        assert plant.alarms()[0].escalation_level == 2
        events = [e for e in plant.history() if e == "escalation"]
        assert len(events) == 2


def test_acknowledged_or_shelved_alarms_do_not_escalate(api_with: ApiWith, settings: Settings) -> None:
    hour = 3600.0
    timed = settings.model_copy(update={"alarm_escalate_after_s": hour})
    with api_with(alarm_escalate_after_s=hour, alarm_timer_poll_s=3600.0) as api:
        plant = Plant(api, timed)
        other = Plant(api, timed, "EMA-0002")
        plant.test(30.0)
        other.test(30.0)
        first, second = plant.alarms()[0], other.alarms()[0]
        assert api.post(f"/api/v1/alarms/{first.id}/ack", {"comment": "work order 42"}).status_code == 200
        clock = Clock()
        until = (clock.now + timedelta(hours=3)).isoformat()
        r = api.post(f"/api/v1/alarms/{second.id}/shelve", {"reason": "known drift", "until": until})
        assert r.status_code == 200, r.text
        clock.advance(2.5 * hour)
        assert AlarmTimers(plant.sessions, timed, clock=clock).run_once() == (0, 0)
        clock.advance(hour)  # the shelf ran out: unshelved, and its escalation clock restarts
        assert AlarmTimers(plant.sessions, timed, clock=clock).run_once() == (1, 0)
        clock.advance(hour + 1.0)
        assert AlarmTimers(plant.sessions, timed, clock=clock).run_once() == (0, 1)
        assert [a.escalation_level for a in plant.alarms() + other.alarms()] == [0, 1]


def test_shelving_silences_an_alarm_until_its_end(hygiene: tuple[Api, Settings]) -> None:
    api, settings = hygiene
    plant = Plant(api, settings)
    plant.test(13.0)
    (alarm,) = plant.alarms()
    path = f"/api/v1/alarms/{alarm.id}"
    now = datetime.now(UTC)
    until = (now + timedelta(hours=2)).isoformat()
    body = {"reason": "sensor cable replaced; drift known", "until": until}
    assert api.post(f"{path}/shelve", body, role="viewer").status_code == 403
    assert api.post(f"{path}/shelve", body, role=None).status_code == 401
    r = api.post(f"{path}/shelve", body)
    assert r.status_code == 200, r.text
    shelved = r.json()
    assert shelved["shelved"] is True and shelved["shelve_reason"] == body["reason"]
    assert shelved["shelved_by"].startswith("maintainer key")
    assert datetime.fromisoformat(shelved["shelved_until"]) == datetime.fromisoformat(until)
    listed = api.get("/api/v1/alarms", params={"shelved": "true"}).json()
    assert [a["alarm_id"] for a in listed["data"]] == [alarm.id]
    assert api.get("/api/v1/alarms", params={"shelved": "false"}).json()["count"] == 0

    plant.test(25.0)  # worse while shelved: it changes, but nobody is told
    assert plant.alarms()[0].severity == "alarm"
    assert plant.notified() == ["alarm.raised"]

    clock = Clock()
    clock.advance(2 * 3600.0 + 1.0)
    assert AlarmTimers(plant.sessions, settings, clock=clock).run_once()[0] == 1
    a = api.get(path).json()
    assert a["shelved"] is False and a["shelved_until"] is None and a["severity"] == "alarm"
    assert plant.notified() == ["alarm.raised", "alarm.updated"], "its state when the shelf ends"
    assert plant.last_payload()["data"]["severity"] == "alarm"
    kinds = plant.history()
    assert kinds[kinds.index("shelved") :] == ["shelved", "escalated", "unshelved"]
    with plant.sessions() as session:
        actions = list(session.scalars(select(AuditEntry.action).where(AuditEntry.action.like("alarm.%"))))
    assert actions == ["alarm.shelve"]


def test_unshelve_by_hand_and_bad_shelves(hygiene: tuple[Api, Settings]) -> None:
    api, settings = hygiene
    plant = Plant(api, settings)
    plant.test(13.0)
    (alarm,) = plant.alarms()
    path = f"/api/v1/alarms/{alarm.id}"
    now = datetime.now(UTC)
    assert api.post(f"{path}/unshelve", {}).status_code == 409, "not shelved"
    for until, words in (
        ((now - timedelta(minutes=1)).isoformat(), "in the future"),
        ((now + timedelta(days=31)).isoformat(), "EMA_ALARM_MAX_SHELVE_S"),
        ("next week", "until"),
    ):
        r = api.post(f"{path}/shelve", {"reason": "x", "until": until})
        assert r.status_code == 422, r.text
        assert r.json()["errors"][0]["field"] == "until" and words in r.json()["detail"], r.json()
    r = api.post(f"{path}/shelve", {"reason": "", "until": (now + timedelta(hours=1)).isoformat()})
    assert r.status_code == 422 and r.json()["errors"][0]["field"] == "reason"
    assert (
        api.post("/api/v1/alarms/999999/shelve", {"reason": "x", "until": now.isoformat()}).status_code == 404
    )
    assert api.get(path).json()["shelved"] is False, "nothing stored by a refused shelve"

    later = (now + timedelta(hours=1)).isoformat()
    assert api.post(f"{path}/shelve", {"reason": "known", "until": later}).status_code == 200
    assert api.post(f"{path}/unshelve", {}, role="viewer").status_code == 403
    r = api.post(f"{path}/unshelve", {"comment": "drift fixed"})
    assert r.status_code == 200 and r.json()["shelved"] is False
    assert plant.notified() == ["alarm.raised", "alarm.updated"]
    assert api.post(f"{path}/unshelve").status_code == 409
    assert api.post(f"{path}/ack", {"comment": "ok"}).status_code == 200
    for change in (0.0, 0.0, 0.0):
        plant.test(change)
    assert api.get(path).json()["state"] == "cleared"
    r = api.post(f"{path}/shelve", {"reason": "late", "until": later})
    assert r.status_code == 409 and "closed" in r.json()["detail"]
