"""The uploader against a fake backend (httpx.MockTransport): order, answers, backoff with jitter.

Oracles: the sequence of requests the fake server saw, what is left in the spool, and the
backoff's closed form (``min(cap, base 2^(n-1))`` times a jitter factor in [1/2, 1]).
"""

from __future__ import annotations

import json
import random
from pathlib import Path
from typing import Any

import httpx
import pytest

from gateway.clock import SimClock
from gateway.service.spool import Spool
from gateway.service.uploader import Backend, Backoff, Uploader
from tests.gateway.test_spool import make_records


class FakeBackend:
    """Answers like the real API; can be down, or refuse particular tests."""

    def __init__(self) -> None:
        self.down = False
        self.stored: dict[str, dict[str, Any]] = {}
        self.order: list[str] = []
        self.answers: dict[str, tuple[int, str]] = {}  # test_uid -> (status, detail)
        self.completed: list[tuple[int, dict[str, Any]]] = []
        self.calls = 0

    def __call__(self, request: httpx.Request) -> httpx.Response:
        self.calls += 1
        if self.down:
            raise httpx.ConnectError("connection refused", request=request)
        if request.url.path == "/api/v1/tests":
            rec = json.loads(request.content)
            uid = rec["test_uid"]
            if uid in self.answers:
                status, detail = self.answers[uid]
                return httpx.Response(status, json={"status": status, "detail": detail})
            if uid in self.stored:
                return httpx.Response(200, json={"test_uid": uid, "analysis": {"accepted": True}})
            self.stored[uid] = rec
            self.order.append(uid)
            return httpx.Response(201, json={"test_uid": uid, "analysis": {"accepted": True}})
        if request.url.path.endswith("/complete"):
            rid = int(request.url.path.split("/")[-2])
            self.completed.append((rid, json.loads(request.content)))
            return httpx.Response(200, json={"request_id": rid, "state": "done"})
        return httpx.Response(404, json={"detail": "no such route"})


def _uploader(tmp_path: Path, fake: FakeBackend, key: str | None = "k") -> tuple[Uploader, SimClock]:
    clock = SimClock()
    backend = Backend("http://backend.test", key, transport=httpx.MockTransport(fake))
    return Uploader(Spool(tmp_path), backend, clock, random.Random(1)), clock


def test_backoff_doubles_up_to_the_cap_with_jitter_in_the_upper_half() -> None:
    b = Backoff(base_s=1.0, factor=2.0, cap_s=60.0)
    rng = random.Random(3)
    for n in range(1, 12):
        nominal = min(60.0, 2.0 ** (n - 1))
        draws = [b.delay(n, rng) for _ in range(200)]
        assert all(nominal / 2 <= d <= nominal for d in draws)
        assert max(draws) - min(draws) > 0.4 * nominal  # really spread: gateways do not return in step
    assert Backoff().delay(1, random.Random(5)) == Backoff().delay(1, random.Random(5))


def test_backend_down_then_back_everything_goes_up_in_order(tmp_path: Path) -> None:
    fake = FakeBackend()
    up, clock = _uploader(tmp_path, fake)
    recs = make_records(5)
    for r in recs[:3]:
        up.spool.put_test(r)
    fake.down = True
    waits = []
    for _ in range(4):
        report = up.drain()
        assert report.error is not None and "unreachable" in report.error and report.waiting == 3
        waits.append(up.next_try - clock.monotonic())
        assert up.drain().uploaded == [] and fake.calls == len(waits)  # waiting: no request at all
        clock.advance(waits[-1])
    assert [round(w, 6) for w in waits] == sorted(round(w, 6) for w in waits)  # it backs off
    for r in recs[3:]:
        up.spool.put_test(r)  # more tests while the backend is away
    fake.down = False
    report = up.drain()
    assert report.error is None and report.waiting == 0
    assert fake.order == [r["test_uid"] for r in recs]  # oldest first, none skipped
    assert up.failures == 0


def test_each_answer_does_what_it_should(tmp_path: Path) -> None:
    fake = FakeBackend()
    up, _ = _uploader(tmp_path, fake)
    recs = make_records(4)
    for r in recs:
        up.spool.put_test(r)
    up.spool.put_completion(9, True, recs[1]["test_uid"], "captured")
    fake.answers[recs[0]["test_uid"]] = (404, "actuator 'EMA-0001' is not registered")
    fake.answers[recs[1]["test_uid"]] = (409, "test_uid was already used for a different record")
    fake.stored[recs[2]["test_uid"]] = recs[2]  # uploaded before a crash: a repeat
    report = up.drain()
    assert report.uploaded == [recs[2]["test_uid"], recs[3]["test_uid"]]
    assert report.repeats == [recs[2]["test_uid"]]
    assert report.quarantined == [f"0000000002-test-{recs[1]['test_uid']}.json"]
    assert [i.key for i in up.spool.pending()] == [recs[0]["test_uid"]]  # 404 waits in the spool
    reason = (tmp_path / "quarantine" / (report.quarantined[0] + ".reason")).read_text()
    assert reason.startswith("the backend refused test") and "already used" in reason
    # the request that test answered is told the truth: no test
    (rid, body), *_ = fake.completed
    assert rid == 9 and body["ok"] is False and "already used" in body["detail"] and "test_uid" not in body


def test_without_a_key_nothing_is_sent_and_everything_waits(tmp_path: Path) -> None:
    fake = FakeBackend()
    up, _ = _uploader(tmp_path, fake, key=None)
    up.spool.put_test(make_records(1)[0])
    report = up.drain()
    assert fake.calls == 0 and report.waiting == 1
    assert report.error is not None and "EMA_API_KEY" in report.error


def test_a_refused_key_stops_the_pass(tmp_path: Path) -> None:
    def refuse(request: httpx.Request) -> httpx.Response:
        return httpx.Response(401, json={"detail": "the API key is unknown or revoked"})

    clock = SimClock()
    up = Uploader(
        Spool(tmp_path), Backend("http://b.test", "bad", transport=httpx.MockTransport(refuse)), clock
    )
    for r in make_records(2):
        up.spool.put_test(r)
    report = up.drain()
    assert report.error == "the backend refuses the API key: the API key is unknown or revoked"
    assert report.waiting == 2 and up.next_try > clock.monotonic()


@pytest.mark.parametrize("status", [500, 503, 429])
def test_server_errors_are_transient(tmp_path: Path, status: int) -> None:
    def busy(request: httpx.Request) -> httpx.Response:
        return httpx.Response(status, json={"detail": "busy"})

    up = Uploader(
        Spool(tmp_path), Backend("http://b.test", "k", transport=httpx.MockTransport(busy)), SimClock()
    )
    up.spool.put_test(make_records(1)[0])
    report = up.drain()
    assert report.error == f"backend at http://b.test answered {status}: busy" and report.waiting == 1


@pytest.mark.parametrize("header", ["7", "HTTP-DATE"])
def test_retry_after_sets_the_wait(tmp_path: Path, header: str) -> None:
    from email.utils import format_datetime

    answers = iter([503, 503, 201])

    def restarting(request: httpx.Request) -> httpx.Response:
        status = next(answers)
        if status == 201:
            return httpx.Response(201, json={"analysis": {"accepted": True}})
        value = header
        if header == "HTTP-DATE":  # 7 s from now, at the second: 6 < wait <= 7
            from datetime import UTC, datetime, timedelta

            value = format_datetime(
                datetime.now(UTC).replace(microsecond=0) + timedelta(seconds=7), usegmt=True
            )
        return httpx.Response(503, headers={"Retry-After": value}, json={"detail": "database restarting"})

    clock = SimClock()
    backend = Backend("http://b.test", "k", transport=httpx.MockTransport(restarting))
    up = Uploader(Spool(tmp_path), backend, clock, random.Random(2), Backoff(base_s=1000.0, cap_s=3600.0))
    up.spool.put_test(make_records(1)[0])
    for _ in range(2):
        report = up.drain()
        assert report.retry_after_s is not None and report.waiting == 1
        wait = up.next_try - clock.monotonic()
        assert report.retry_after_s <= wait <= 1.25 * report.retry_after_s, "never sooner than asked"
        assert 5.5 < report.retry_after_s <= 7.0  # not the 1000 s exponential backoff
        clock.advance(wait)
    assert up.drain().waiting == 0


@pytest.mark.parametrize("failures", [1025, 10**6])
def test_a_long_outage_waits_the_cap_instead_of_overflowing(failures: int) -> None:
    # thousands of failed drains (a backend down for days) once overflowed 2.0 ** n and stopped the gateway
    d = Backoff(base_s=1.0, factor=2.0, cap_s=300.0).delay(failures, random.Random(1))
    assert 150.0 <= d <= 300.0
