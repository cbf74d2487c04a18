"""The gateway tells the backend which actuators it runs closed loop (the dashboard's live view)."""

from __future__ import annotations

from typing import Any

import httpx

from gateway.control import LoopConfig
from gateway.jobs import InlineJobs
from gateway.service import ServiceConfig
from gateway.service.live_report import LiveLoopReporter
from gateway.service.uploader import BackendUnavailableError
from tests.gateway.conftest import LiveBackend
from tests.gateway.test_live_loop import node, rigs  # noqa: F401 - the fixture


class FakeBackend:
    """Records each report; answers with the status it is given (or raises when down)."""

    def __init__(self) -> None:
        self.reports: list[tuple[list[str], float]] = []
        self.status = 200
        self.down = False

    def report_live_loops(self, actuator_ids: list[str], ttl_s: float) -> httpx.Response:
        if self.down:
            raise BackendUnavailableError("connection refused")
        self.reports.append((actuator_ids, ttl_s))
        return httpx.Response(self.status)


def test_reports_on_a_change_and_every_period_and_backs_off_when_refused() -> None:
    b = FakeBackend()
    r = LiveLoopReporter(b, InlineJobs(), period_s=30.0)  # type: ignore[arg-type]
    r.tick(0.0, ["EMA-0002", "EMA-0001"])
    assert b.reports == [(["EMA-0001", "EMA-0002"], 90.0)], "at once, sorted, for three periods"
    r.tick(10.0, ["EMA-0001", "EMA-0002"])
    assert len(b.reports) == 1, "nothing new: nothing said"
    r.tick(12.0, ["EMA-0001"])
    assert b.reports[-1][0] == ["EMA-0001"], "a change is said at once"
    r.tick(41.9, ["EMA-0001"])
    assert len(b.reports) == 2
    r.tick(42.0, ["EMA-0001"])
    assert len(b.reports) == 3, "again after a period"
    # the backend down: one try per period, not one per tick
    b.down = True
    r.tick(72.0, ["EMA-0001"])
    r.tick(72.5, ["EMA-0001"])
    r.tick(80.0, ["EMA-0001", "EMA-0003"])
    b.down = False
    r.tick(90.0, ["EMA-0001", "EMA-0003"])
    assert len(b.reports) == 3, "no retry before the period is out"
    r.tick(102.0, ["EMA-0001", "EMA-0003"])
    assert b.reports[-1][0] == ["EMA-0001", "EMA-0003"]


def test_the_backend_lists_the_actuators_the_gateway_runs_closed_loop(
    rigs: Any,  # noqa: F811
    backend: LiveBackend,
) -> None:
    gw = backend.gateway()
    rig = rigs(
        [node(0), node(1)],
        service=ServiceConfig(test_every_s=None),
        backend=gw,
        config=LoopConfig(select=("EMA-0001",)),
    )
    rig.run(3.0, until=lambda: 0 in rig.loops.loops and rig.loops.holds(0))
    rig.run(0.5)
    gw.close()
    with backend.client("viewer") as c:
        live = c.get("/live-loops").json()
    assert [(x["actuator_id"], x["gateway"]) for x in live["data"]] == [("EMA-0001", _key_name(backend))]
    assert "EMA-0002" not in {x["actuator_id"] for x in live["data"]}, "its node runs no loop"


def _key_name(backend: LiveBackend) -> str:
    """The gateway key's name: who the backend says runs the loop."""
    with backend.client("admin") as c:
        keys = c.get("/keys").json()["data"]
    return str(next(k["name"] for k in keys if k["role"] == "gateway"))
