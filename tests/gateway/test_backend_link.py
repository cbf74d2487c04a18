"""`gateway.service.backend_link.BackendLink`: the test requests a gateway claims must be answered.

Oracle: what the spool holds (the answers that go up) and that the service's tick does not raise
when the spool cannot be written (a full disk costs the answer, which the backend offers again).
"""

from __future__ import annotations

import random
from pathlib import Path
from typing import Any

import httpx
import pytest

from actuator.model.params import Constants as PhysicalConstants
from gateway.can import NodeIdentity
from gateway.clock import SimClock
from gateway.jobs import InlineJobs
from gateway.service.backend_link import BackendLink
from gateway.service.spool import Spool
from gateway.service.state import NodeState


class FakeBackend:
    """One pending request; every claim is won."""

    has_key = True

    def __init__(self, requests: list[dict[str, Any]]) -> None:
        self.requests = requests
        self.claims: list[int] = []

    def pending_requests(self) -> list[dict[str, Any]]:
        return [r for r in self.requests if r["request_id"] not in self.claims]

    def claim(self, request_id: int, kinds: tuple[str, ...] = ("test",)) -> httpx.Response:
        self.claims.append(request_id)
        return httpx.Response(200, json={"requested_by": "maintainer"})


def _node(node_id: int = 0, serial: int = 1) -> NodeState:
    ident = NodeIdentity(node_id, serial, PhysicalConstants(1.0, 10.0, 0.005), 24.0, 10.0, 1000.0)
    return NodeState(node_id, identity=ident, registry="known")


@pytest.mark.parametrize(
    ("kind", "aid"),
    [("loop", "EMA-0001"), ("test", "EMA-0009")],
    ids=["loop-without-live-loops", "actuator-gone"],
)
def test_a_claimed_request_the_spool_cannot_answer_is_claimed_again_later(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, kind: str, aid: str
) -> None:
    spool = Spool(tmp_path / "spool")
    backend = FakeBackend([{"request_id": 7, "actuator_id": aid, "kind": kind}])
    clock = SimClock()
    link = BackendLink(backend, spool, clock, random.Random(0), InlineJobs(), 5.0, False)  # type: ignore[arg-type]
    nodes = {0: _node()}
    if aid == "EMA-0009":  # on the bus when the poll listed it, gone when the claim came back
        nodes[1] = _node(1, 9)
        real_claim = backend.claim

        def claim_after_it_left(rid: int, kinds: tuple[str, ...] = ("test",)) -> httpx.Response:
            del nodes[1]
            return real_claim(rid, kinds)

        backend.claim = claim_after_it_left  # type: ignore[method-assign]

    def full(*args: Any) -> Any:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(spool, "put_completion", full)
    link.tick(0.0, nodes, False, None)  # must not raise: the gateway keeps running
    assert backend.claims == [7] and spool.pending() == []
    monkeypatch.undo()
    backend.claims = []  # the claim lapsed at the backend: pending again
    if aid == "EMA-0009":  # back on the bus: claimed again, for a test this time
        backend.claim = real_claim  # type: ignore[method-assign]
        nodes[1] = _node(1, 9)
        link.tick(10.0, nodes, False, None)
        assert backend.claims == [7] and nodes[1].requests == [7]
        return
    link.tick(10.0, nodes, False, None)
    assert backend.claims == [7], "the request is claimed again"
    (item,) = spool.pending()
    assert item.kind == "complete" and item.key == "7"


def test_a_closed_loop_answer_the_spool_cannot_take_is_released(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from gateway.service.loop_schedule import LoopSchedule, LoopScheduler

    spool = Spool(tmp_path / "spool")
    released: list[int] = []
    spooled: list[int] = []
    sched = LoopScheduler(
        LoopSchedule(),
        None,
        spool,
        SimClock(),
        random.Random(0),
        lambda: spooled.append(1),
        released.append,  # type: ignore[arg-type]
    )
    node = _node()
    assert node.identity is not None
    sched.request(node.identity, 7, 0.0)
    sched.request(node.identity, 8, 0.0)

    def full(*args: Any) -> Any:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(spool, "put_completion", full)
    sched.give_up(node.identity, "the loop stopped")  # must not raise
    assert released == [7, 8] and spooled == []
