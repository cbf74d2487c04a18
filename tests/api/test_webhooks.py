"""Webhooks: admin-only registration, input and SSRF rules, signed at-least-once delivery in order
per actuator, retries on a backoff with the same webhook-id, restart, replay; SQLite and PostgreSQL.

The delivery worker runs on a simulated clock (``run_once``) except where the application's own
worker is the point (restart, a slow receiver); receivers are threaded HTTP servers on loopback.
"""

from __future__ import annotations

import asyncio
import itertools
import random
import socket
from collections.abc import Iterator
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from standardwebhooks import Webhook as Verifier
from standardwebhooks.webhooks import WebhookVerificationError

from actuator.model.params import REFERENCE
from backend.config import Settings
from backend.webhooks.worker import RETRY_SCHEDULE_S, DeliveryWorker, next_delay
from db.migrate import upgrade
from db.session import make_engine
from tests.api.conftest import Api, ApiWith, make_record
from tests.api.receiver import receiver


class Clock:
    """Simulated time for the worker."""

    def __init__(self) -> None:
        # An hour ahead of the wall clock that stamps new deliveries: what is queued is due.
        self.now = datetime.now(UTC) + timedelta(hours=1)

    def __call__(self) -> datetime:
        return self.now

    def advance(self, seconds: float) -> None:
        self.now += timedelta(seconds=seconds)


def make_worker(api: Api, clock: Clock, **kw: Any) -> DeliveryWorker:
    app: Any = api.client.app
    return DeliveryWorker(app.state.sessions, clock=clock, rng=random.Random(1), allow_private=True, **kw)


def run(worker: DeliveryWorker) -> int:
    """One round of the worker; the number of tries made."""
    return asyncio.run(_round(worker))


async def _round(worker: DeliveryWorker) -> int:
    try:
        return await worker.run_once()
    finally:
        await worker.aclose()


def drain(worker: DeliveryWorker) -> int:
    total = 0
    while n := run(worker):
        total += n
    return total


def register(api: Api, url: str, events: list[str] | None = None) -> dict[str, Any]:
    r = api.post(
        "/api/v1/webhooks",
        {"url": url, "events": events or ["alarm.raised", "alarm.acknowledged", "test.refused"]},
        role="admin",
    )
    assert r.status_code == 201, r.text
    body: dict[str, Any] = r.json()
    return body


def verify(hook: dict[str, Any], got: Any) -> dict[str, Any]:
    """The body, once standardwebhooks accepts its signature (raises otherwise)."""
    data: dict[str, Any] = Verifier(hook["secret"]).verify(got.body, got.headers)
    return data


def refused_record(seed: int, actuator_id: str = "EMA-0001") -> dict[str, Any]:
    rec = make_record(seed, actuator_id=actuator_id)
    rec["signals"]["w"] = [0.0] * len(rec["signals"]["w"])  # a dead speed sensor: refused
    return rec


@pytest.fixture
def hooks_api(api_with: ApiWith) -> Iterator[Api]:
    """The application with private receivers allowed and its own worker off (tests drive one)."""
    with api_with(webhook_allow_private=True, webhook_worker=False) as api:
        yield api


def test_only_admin_keys_manage_webhooks(hooks_api: Api) -> None:
    api = hooks_api
    body = {"url": "http://127.0.0.1:9/x", "events": ["alarm.raised"]}
    assert api.post("/api/v1/webhooks", body, role=None).status_code == 401
    for role in ("viewer", "gateway", "maintainer"):
        assert api.post("/api/v1/webhooks", body, role=role).status_code == 403, role
        assert api.get("/api/v1/webhooks", role=role).status_code == 403, role
    r = api.post("/api/v1/webhooks", {**body, "description": "CMMS"}, role="admin")
    assert r.status_code == 201, r.text
    hook = r.json()
    assert hook["secret"].startswith("whsec_") and hook["events"] == ["alarm.raised"]
    listed = api.get("/api/v1/webhooks", role="admin").json()
    assert listed["count"] == 1 and [h["id"] for h in listed["data"]] == [hook["id"]]
    assert "secret" not in listed["data"][0], "shown once"
    assert "secret" not in api.get(f"/api/v1/webhooks/{hook['id']}", role="admin").json()
    path = f"/api/v1/webhooks/{hook['id']}"
    assert api.client.patch(path, json={"enabled": False}, headers=api.h("maintainer")).status_code == 403
    r = api.client.patch(path, json={"events": ["alarm.cleared"]}, headers=api.h("admin"))
    assert r.status_code == 200 and r.json()["events"] == ["alarm.cleared"]
    assert api.client.delete(path, headers=api.h("maintainer")).status_code == 403
    assert api.client.delete(path, headers=api.h("admin")).status_code == 204
    assert api.get(path, role="admin").status_code == 404


@pytest.mark.parametrize(
    ("body", "field", "words"),
    [
        ({"url": "ftp://example.com/x", "events": ["alarm.raised"]}, "url", "http or https"),
        ({"url": "example.com/x", "events": ["alarm.raised"]}, "url", "http or https"),
        ({"url": "http://127.0.0.1:9/x", "events": ["alarm.exploded"]}, "events", "alarm.raised"),
        ({"url": "http://127.0.0.1:9/x", "events": []}, "events", "at least 1"),
        ({"url": "http://127.0.0.1:9/x"}, "events", "required"),
    ],
)
def test_bad_input_is_422_naming_the_field(
    hooks_api: Api, body: dict[str, Any], field: str, words: str
) -> None:
    r = hooks_api.post("/api/v1/webhooks", body, role="admin")
    assert r.status_code == 422
    problem = r.json()
    assert problem["errors"][0]["field"].split(".")[0] == field
    assert words in problem["detail"], problem["detail"]


@pytest.mark.parametrize(
    ("url", "rule"),
    [
        ("http://127.0.0.1:8000/x", "loopback"),
        ("http://localhost/x", "loopback"),
        ("http://[::1]/x", "loopback"),
        ("http://169.254.169.254/latest/meta-data", "link-local"),
        ("https://10.1.2.3/x", "private"),
        ("http://192.168.0.7:8080/x", "private"),
        ("http://[::ffff:10.0.0.1]/x", "private"),
    ],
)
def test_private_addresses_are_refused(api: Api, url: str, rule: str) -> None:
    r = api.post("/api/v1/webhooks", {"url": url, "events": ["alarm.raised"]}, role="admin")
    assert r.status_code == 422, r.text
    assert r.json()["errors"][0]["field"] == "url"
    assert f"a {rule} address" in r.json()["detail"] and "EMA_WEBHOOK_ALLOW_PRIVATE" in r.json()["detail"]
    assert api.get("/api/v1/webhooks", role="admin").json() == {"data": [], "count": 0}


def test_the_retry_schedule() -> None:
    rng = random.Random(7)
    delays = [next_delay(RETRY_SCHEDULE_S, k, rng) for k in range(1, len(RETRY_SCHEDULE_S) + 1)]
    assert all(d is not None for d in delays)
    d = [float(x or 0) for x in delays]
    assert d[0] <= 5.0, "the first retry within 5 s"
    assert all(b > a for a, b in itertools.pairwise(d)), "growing"
    assert 0.8 * 86400 <= d[-1] <= 1.2 * 86400, "up to a day"
    assert next_delay(RETRY_SCHEDULE_S, len(RETRY_SCHEDULE_S) + 1, rng) is None
    jittered = {round(next_delay(RETRY_SCHEDULE_S, 1, rng) or 0, 6) for _ in range(20)}
    assert len(jittered) == 20, "jitter spreads retries"


def test_alarm_and_refusal_events_are_signed_and_carry_the_resource(hooks_api: Api) -> None:
    api, clock = hooks_api, Clock()
    with receiver() as rec:
        hook = register(api, rec.url)
        for seed in range(5):
            assert api.upload(make_record(seed)).status_code == 201
        worker = make_worker(api, clock)
        assert drain(worker) == 0, "healthy tests raise none of the subscribed events"
        worn = REFERENCE.scaled(D=1.3)
        assert api.upload(make_record(6, params=worn)).status_code == 201
        refused = api.upload(refused_record(7)).json()
        assert refused["analysis"]["accepted"] is False
        assert drain(worker) == 2
        raised, refusal = (verify(hook, g) for g in rec.got)
        assert [raised["type"], refusal["type"]] == ["alarm.raised", "test.refused"], "in order"
        alarm = api.get("/api/v1/alarms", params={"actuator_id": "EMA-0001"}).json()["data"][0]
        # The alarm as the REST API gave it when raised (the later refused test touched updated_at).
        assert raised["data"] == {**alarm, "updated_at": raised["data"]["updated_at"]}
        assert refusal["data"]["test_uid"] == refused["test_uid"]
        assert refusal["data"]["analysis"]["reasons"] == refused["analysis"]["reasons"]
        assert set(rec.got[0].headers) >= {"webhook-id", "webhook-timestamp", "webhook-signature"}
        assert rec.got[0].headers["webhook-id"].startswith("msg_")
        # A body changed in transit fails verification.
        with pytest.raises(WebhookVerificationError):
            Verifier(hook["secret"]).verify(rec.got[0].body + b" ", rec.got[0].headers)

        r = api.post(f"/api/v1/alarms/{alarm['alarm_id']}/ack", {"comment": "work order 4711"})
        assert r.status_code == 200
        assert drain(worker) == 1
        acked = verify(hook, rec.got[2])
        assert acked["type"] == "alarm.acknowledged" and acked["data"] == r.json()
        deliveries = api.get(f"/api/v1/webhooks/{hook['id']}/deliveries", role="admin").json()
        assert deliveries["count"] == 3
        assert {d["state"] for d in deliveries["data"]} == {"delivered"}
        assert all(
            len(d["attempts"]) == 1 and d["attempts"][0]["status_code"] == 200 for d in deliveries["data"]
        )


def test_status_change_event(hooks_api: Api) -> None:
    api, clock = hooks_api, Clock()
    with receiver() as rec:
        hook = register(api, rec.url, ["actuator.status_changed"])
        for seed in range(5):
            api.upload(make_record(seed))
        assert drain(make_worker(api, clock)) == 1, "unknown -> ok when the baseline forms"
        event = verify(hook, rec.got[0])
        assert event["data"]["status"] == "ok" and event["data"]["previous_status"] == "unknown"
        actuator = api.get("/api/v1/actuators/EMA-0001").json()
        assert {k: event["data"][k] for k in actuator if k != "updated_at"} == {
            k: v for k, v in actuator.items() if k != "updated_at"
        }


def test_failures_are_retried_with_the_same_id_then_marked_failed_and_replayable(hooks_api: Api) -> None:
    api, clock = hooks_api, Clock()
    schedule = (2.0, 4.0, 8.0)
    with receiver() as rec:
        rec.respond = lambda _: (503, {})
        hook = register(api, rec.url)
        api.upload(refused_record(1))
        worker = make_worker(api, clock, schedule=schedule)
        assert run(worker) == 1
        for k, delay in enumerate(schedule):
            clock.advance(0.79 * delay)
            assert run(worker) == 0, "not before the (jittered) delay"
            clock.advance(0.42 * delay)
            assert run(worker) == 1, f"retry {k + 1}"
        clock.advance(10 * 86400)
        assert run(worker) == 0, "four tries, then failed"
        ids = {g.headers["webhook-id"] for g in rec.got}
        assert len(rec.got) == 4 and len(ids) == 1, "every retry carries the same webhook-id"
        assert all(verify(hook, g)["type"] == "test.refused" for g in rec.got)
        page = api.get(f"/api/v1/webhooks/{hook['id']}/deliveries", role="admin").json()
        (d,) = page["data"]
        assert d["state"] == "failed" and d["msg_id"] in ids
        assert [a["status_code"] for a in d["attempts"]] == [503] * 4
        assert d["last_error"] == "HTTP 503"
        failed = api.get(
            f"/api/v1/webhooks/{hook['id']}/deliveries", role="admin", params={"state": "failed"}
        )
        assert failed.json()["count"] == 1

        rec.respond = lambda _: (204, {})
        path = f"/api/v1/webhooks/{hook['id']}/deliveries/{d['id']}/replay"
        assert api.post(path, role="maintainer").status_code == 403
        r = api.post(path, role="admin")
        assert r.status_code == 202 and r.json()["state"] == "pending"
        assert api.post(path, role="admin").status_code == 409, "already pending"
        assert run(worker) == 1
        assert rec.got[-1].headers["webhook-id"] == d["msg_id"], "a replay keeps the webhook-id"
        d = api.get(f"/api/v1/webhooks/{hook['id']}/deliveries", role="admin").json()["data"][0]
        assert d["state"] == "delivered" and len(d["attempts"]) == 5


def test_refused_connections_timeouts_and_redirects_are_failures(hooks_api: Api) -> None:
    api, clock = hooks_api, Clock()
    with socket.socket() as s:  # a loopback port that nothing listens on
        s.bind(("127.0.0.1", 0))
        closed = f"http://127.0.0.1:{s.getsockname()[1]}/hook"
    with receiver() as target, receiver() as redirecting:
        redirecting.respond = lambda _: (307, {"Location": target.url})
        down = register(api, closed)
        moved = register(api, redirecting.url)
        api.upload(refused_record(1))
        worker = make_worker(api, clock)
        assert run(worker) == 2
        assert target.got == [], "the redirect was not followed"
        d_down = api.get(f"/api/v1/webhooks/{down['id']}/deliveries", role="admin").json()["data"][0]
        d_moved = api.get(f"/api/v1/webhooks/{moved['id']}/deliveries", role="admin").json()["data"][0]
        assert d_down["state"] == "pending" and "Connect" in d_down["attempts"][0]["error"]
        assert d_moved["state"] == "pending" and "redirects are not followed" in d_moved["last_error"]


def test_order_per_actuator_while_other_lanes_flow(hooks_api: Api) -> None:
    api, clock = hooks_api, Clock()
    with receiver() as rec:
        failing = {"first": True}

        def respond(got: Any) -> tuple[int, dict[str, str]]:
            if got.json["data"]["actuator_id"] == "EMA-A" and failing["first"]:
                failing["first"] = False
                return 500, {}
            return 200, {}

        rec.respond = respond
        register(api, rec.url)
        uids = []
        for seed, aid in ((1, "EMA-A"), (2, "EMA-A"), (3, "EMA-B"), (4, "EMA-A"), (5, "EMA-B")):
            uids.append((aid, api.upload(refused_record(seed, aid)).json()["test_uid"]))
        worker = make_worker(api, clock)
        assert run(worker) == 2, "the head of each lane"
        assert run(worker) == 1, "B's second; A waits for its first to be retried"
        assert run(worker) == 0
        clock.advance(10)
        assert drain(worker) == 3
        sent = [(g.json["data"]["actuator_id"], g.json["data"]["test_uid"]) for g in rec.got]
        for aid in ("EMA-A", "EMA-B"):
            delivered = [u for a, u in sent if a == aid]
            expected = [u for a, u in uids if a == aid]
            # A's first was tried twice; after dropping the failed try the order is the upload order.
            assert list(dict.fromkeys(delivered)) == expected, aid
        assert len(sent) == 6


def test_a_lease_held_by_a_crashed_worker_runs_out(hooks_api: Api) -> None:
    api, clock = hooks_api, Clock()
    with receiver() as rec:
        register(api, rec.url)
        api.upload(refused_record(1))
        crashed = make_worker(api, clock)
        assert len(crashed._claim(10)) == 1  # claimed, then the process died before sending
        other = make_worker(api, clock)
        assert run(other) == 0, "leased"
        clock.advance(crashed.lease.total_seconds() + 1)
        assert run(other) == 1 and len(rec.got) == 1


@pytest.mark.parametrize("process", [False, True], ids=["worker-task", "worker-process"])
def test_deliveries_survive_a_restart_and_a_slow_receiver_never_slows_uploads(
    api_with: ApiWith, process: bool
) -> None:
    """The restarted backend's own worker delivers: a task of its loop, or its own process."""
    import multiprocessing
    import threading

    release = threading.Event()
    with receiver() as rec:
        rec.respond = lambda _: (release.wait(60), (200, {}))[1]
        with api_with(webhook_allow_private=True, webhook_worker=False) as api:
            hook = register(api, rec.url)
            api.upload(refused_record(1))  # queued while no worker runs: "the backend was down"
        with api_with(webhook_allow_private=True, webhook_process=process) as api:  # its own worker
            assert rec.wait_for(1), "the queued event is sent after the restart"
            # The receiver is still holding the first delivery; an upload does not wait for it.
            r = api.upload(refused_record(2))
            assert r.status_code == 201 and not release.is_set()
            release.set()
            assert rec.wait_for(2)
            assert [verify(hook, g)["data"]["test_uid"] for g in rec.got][1] == r.json()["test_uid"]
        # the server's shutdown stopped the delivery process too
        assert not [p for p in multiprocessing.active_children() if p.name == "ema-webhooks"]


def test_the_delivery_process_ends_by_itself_when_its_server_is_gone(tmp_path: Path) -> None:
    """A server SIGKILLed cannot stop its delivery process: the process sees its parent gone."""
    import multiprocessing

    from backend.webhooks.process import _child

    url = f"sqlite:///{tmp_path / 'ema.db'}"
    engine = make_engine(url)
    upgrade(engine)
    engine.dispose()
    settings = Settings(data_dir=tmp_path, database_url=url)
    ctx = multiprocessing.get_context("spawn")
    stop = ctx.Event()  # never set: only the parent check can end it
    proc = ctx.Process(target=_child, args=(settings, stop, -1))  # -1: not the parent it has
    proc.start()
    proc.join(60.0)  # a bound against hanging: it checks once a second
    assert proc.exitcode == 0, "the delivery process ended by itself, cleanly"


def test_test_endpoint_queues_a_test_event(hooks_api: Api) -> None:
    api, clock = hooks_api, Clock()
    with receiver() as rec:
        hook = register(api, rec.url, ["alarm.raised"])
        assert api.post(f"/api/v1/webhooks/{hook['id']}/test", role="maintainer").status_code == 403
        r = api.post(f"/api/v1/webhooks/{hook['id']}/test", role="admin")
        assert r.status_code == 202 and r.json()["event_type"] == "webhook.test"
        assert run(make_worker(api, clock)) == 1
        event = verify(hook, rec.got[0])
        assert event["type"] == "webhook.test" and event["data"]["webhook_id"] == hook["id"]
        assert api.post("/api/v1/webhooks/999/test", role="admin").status_code == 404


def test_a_try_sent_while_the_database_is_away_is_recorded_once_it_is_back(hooks_api: Api) -> None:
    """The worker records a round's tries with its next claim; when that write fails (the database
    restarts), the tries are written in a later round, not lost: else their deliveries stay
    pending, leased, and are sent a second time once the lease runs out."""
    import threading

    from sqlalchemy import select
    from sqlalchemy.exc import OperationalError

    from db.models import WebhookAttempt, WebhookDelivery

    api, clock = hooks_api, Clock()
    app: Any = api.client.app
    with receiver() as rec:
        register(api, rec.url)
        api.upload(refused_record(1))
        worker = make_worker(api, clock, poll_s=0.01)
        real_apply, failures, recorded = worker._apply, [], threading.Event()

        def apply_once_away(session: Any, outcomes: Any, now: datetime) -> list[str]:
            if not failures:
                failures.append(len(outcomes))
                raise OperationalError("INSERT", {}, Exception("the database is away"))
            states = real_apply(session, outcomes, now)
            recorded.set()
            return states

        worker._apply = apply_once_away  # type: ignore[method-assign]

        def delivered() -> bool:
            with app.state.sessions() as s:
                return s.scalar(select(WebhookDelivery.state)) == "delivered"

        async def until_delivered() -> None:
            stop = asyncio.Event()
            task = asyncio.create_task(worker.run(stop))
            # the round after the failure writes the try (a bound, not a timing: 20 s at worst)
            await asyncio.to_thread(recorded.wait, 20.0)
            stop.set()
            await task

        asyncio.run(until_delivered())
        assert failures == [1]  # the one try's record failed once
        assert delivered(), "the try was lost: the delivery is still pending"
        with app.state.sessions() as s:
            assert len(list(s.scalars(select(WebhookAttempt)))) == 1
        assert len(rec.got) == 1
