"""The cia402 profile's registry checks and request answers when the backend or the spool fails.

Oracles: the DBC profile's rules (`gateway.service.registry.registry_result` and the service's 30 s
wait): a check the backend cannot answer (unreachable, 429/5xx, a refused lookup) is asked again,
30 s later, not on every 20 ms tick; and an answer the spool cannot take costs that answer only
(the request, offered again by the backend, is claimed again).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import can
import httpx

from actuator.model.params import Constants
from gateway.cia402.identity import DriveIdentity
from gateway.cia402.scaling import Scaling
from gateway.cia402.service import Cia402Config, Cia402Service, DriveState
from gateway.cia402.vendors import load_vendors
from gateway.clock import SimClock
from gateway.service.spool import Spool
from gateway.service.uploader import BackendUnavailableError
from tests.gateway.conftest import unique_channel


class FlakyBackend:
    """Lookups fail (``down``: unreachable; else 401); counts them."""

    has_key = True

    def __init__(self) -> None:
        self.lookups = 0
        self.down = True
        self.status = 401

    def get_actuator(self, actuator_id: str) -> httpx.Response:
        self.lookups += 1
        if self.down:
            raise BackendUnavailableError("backend at x answered 503: overloaded")
        return httpx.Response(self.status, json={"title": "no"})

    def pending_requests(self) -> list[dict[str, Any]]:
        return []


def _ident() -> DriveIdentity:
    scaling = Scaling(10000, 1000, 50000, 1, 1e-7, 5000, 250, 2000)
    return replace(
        DriveIdentity(1, 1, 1, 0, 1, load_vendors()[0], scaling, Constants(), 24.0, 10.0, 0x10200, 100),
        mode="voltage",
    )


def test_a_registry_check_the_backend_cannot_answer_waits_30_s_and_is_asked_again(tmp_path: Path) -> None:
    backend = FlakyBackend()
    clock = SimClock()
    bus = can.Bus(interface="virtual", channel=unique_channel("cia-reg"))
    svc = Cia402Service(bus, Spool(tmp_path / "spool"), backend, Cia402Config(), clock=clock)  # type: ignore[arg-type]
    try:
        svc.drives[1] = d = DriveState(1, ident=_ident())
        for _ in range(100):  # 2 s of 20 ms ticks
            svc._backend_jobs(clock.monotonic())
            clock.advance(0.02)
        assert backend.lookups == 1, "one lookup, then a wait: not one per tick"
        assert d.registry == "unchecked"
        backend.down = False  # reachable, but the lookup is refused (401): still not known
        clock.advance(30.0)
        svc._backend_jobs(clock.monotonic())
        assert backend.lookups == 2 and d.registry == "unchecked"
        svc._backend_jobs(clock.monotonic() + 1.0)
        assert backend.lookups == 2
    finally:
        svc.close()


class RequestBackend:
    """One pending request of kind test; every claim is won."""

    has_key = True

    def __init__(self) -> None:
        self.claims: list[int] = []

    def pending_requests(self) -> list[dict[str, Any]]:
        return [{"request_id": 5, "actuator_id": "EMA-0001", "kind": "test"}]

    def claim(self, request_id: int, kinds: tuple[str, ...] = ("test",)) -> httpx.Response:
        self.claims.append(request_id)
        return httpx.Response(200, json={"requested_by": "maintainer"})


def test_an_answer_the_spool_cannot_take_does_not_stop_the_gateway_and_the_request_comes_again(
    tmp_path: Path, monkeypatch: Any
) -> None:
    from gateway.cia402.requests import TestRequests
    from gateway.jobs import InlineJobs

    spool = Spool(tmp_path / "spool")
    backend = RequestBackend()
    reqs = TestRequests(backend, InlineJobs(), spool, poll_s=5.0)  # type: ignore[arg-type]
    reqs.tick(0.0, lambda aid: aid == "EMA-0001")
    assert reqs.take("EMA-0001") == [5]

    def full(*args: Any) -> Any:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(spool, "put_completion", full)
    assert reqs.answer([5], "uid", "test uid captured") == 0  # logged, not raised out of the tick
    monkeypatch.undo()
    reqs.tick(5.0, lambda aid: aid == "EMA-0001")  # the claim lapsed: offered again, claimed again
    assert backend.claims == [5, 5] and reqs.take("EMA-0001") == [5]
