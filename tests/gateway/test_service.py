"""The gateway service with the real backend: registry, schedule, parallelism, test requests.

Oracles: the backend's state through its API (actuators, tests, test requests) after the gateway
ran on simulated time, and the rig's own counts (tests started, at most so many at once).
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable
from pathlib import Path

import pytest

from actuator.model.params import Constants
from gateway.can import TestPlan
from gateway.can import protocol as wire
from gateway.service import ServiceConfig
from tests.gateway.conftest import LiveBackend, Rig, quiet_node, unique_channel
from tests.gateway.test_capture import StreamTamper

PLAN = TestPlan(duration_s=1.0)
CONSTANTS = {"amplifier_gain": 1.0, "gear_ratio": 10.0, "screw_lead_m": 0.005}


def test_discovery_and_a_node_that_goes_silent_and_comes_back(rig_factory: Callable[..., Rig]) -> None:
    rig = rig_factory(
        [quiet_node(0), quiet_node(5, serial=42)], config=ServiceConfig(plan=PLAN, test_every_s=None)
    )
    rig.run(0.5)
    found = {n: st.identity.actuator_id for n, st in rig.service.nodes.items() if st.identity}
    assert found == {0: "EMA-0001", 5: "EMA-0042"}
    rig.nodes[5].go_silent(until=rig.clock.monotonic() + 2.0)
    rig.run(0.85)
    assert not rig.service.nodes[5].silent  # under 1 s without a heartbeat is not yet silence
    rig.run(0.4)
    assert rig.service.nodes[5].silent and not rig.service.nodes[0].silent
    rig.run(1.0)
    assert not rig.service.nodes[5].silent
    assert rig.service.records == []  # test_every_s=None: only on request


def test_scheduled_tests_per_actuator_never_more_than_max_parallel(rig_factory: Callable[..., Rig]) -> None:
    cfg = ServiceConfig(plan=PLAN, test_every_s=20.0, max_parallel=2)
    rig = rig_factory([quiet_node(k) for k in range(3)], config=cfg)
    rig.run(65.0, dt=0.005)
    per = {k: st.tests_done for k, st in rig.service.nodes.items()}
    assert per == {0: 4, 1: 4, 2: 4}  # due at 0, 20, 40 and 60 s; node 2 waits for a free slot at 0
    assert rig.max_running == 2
    assert len(rig.spool) == 12 and rig.service.attempt_failures == []


def test_a_new_actuator_is_registered_when_found_and_a_registered_one_is_never_changed(
    rig_factory: Callable[..., Rig], backend: LiveBackend, caplog: pytest.LogCaptureFixture
) -> None:
    with backend.client("maintainer") as m:
        wrong = {**CONSTANTS, "gear_ratio": 12.0}
        assert m.post("/actuators", json={"actuator_id": "EMA-0002", "constants": wrong}).status_code == 201
    cfg = ServiceConfig(plan=PLAN, test_every_s=3600.0)
    rig = rig_factory([quiet_node(0), quiet_node(1)], config=cfg, backend=backend.gateway())
    with caplog.at_level(logging.INFO, logger="gateway"):
        rig.run(5.0, until=lambda: len(rig.service.uploaded) == 1 and len(rig.spool) == 0)
    # A gateway key may register a new actuator (POST /actuators), never change one.
    assert "registered EMA-0001 (node 0) at the backend" in caplog.text
    assert (
        "EMA-0002 (node 1) is registered with other constants (gear_ratio 10 on the node, 12 registered)"
        in (caplog.text)
    )
    with backend.client("viewer") as v:
        a1 = v.get("/actuators/EMA-0001").json()
        a2 = v.get("/actuators/EMA-0002").json()
    assert a1["constants"] == CONSTANTS and a1["tests_count"] == 1
    assert a2["constants"]["gear_ratio"] == 12.0 and a2["tests_count"] == 0  # unchanged, test refused
    quarantined = [p.name for p in rig.spool.quarantine_dir.glob("*.reason")]
    assert len(quarantined) == 1
    text = (rig.spool.quarantine_dir / quarantined[0]).read_text()
    assert "gear_ratio is 10 in the record but 12 in the registry" in text


def test_a_requested_test_is_claimed_run_uploaded_and_answered(
    rig_factory: Callable[..., Rig], backend: LiveBackend
) -> None:
    with backend.client("maintainer") as m:
        for aid in ("EMA-0001", "EMA-0009"):
            m.post("/actuators", json={"actuator_id": aid, "constants": CONSTANTS})
        rid = m.post("/actuators/EMA-0001/test-requests").json()["request_id"]
        other = m.post("/actuators/EMA-0009/test-requests").json()["request_id"]  # not on this bus
    cfg = ServiceConfig(plan=PLAN, test_every_s=None, request_poll_s=2.0)
    rig = rig_factory([quiet_node(0)], config=cfg, backend=backend.gateway())

    rig.run(10.0, until=lambda: len(rig.spool) == 0 and bool(rig.service.uploaded))
    with backend.client("maintainer") as m:
        done = m.get("/test-requests", params={"state": "done"}).json()["data"]
        pending = m.get("/test-requests", params={"state": "pending"}).json()["data"]
        tests = m.get("/actuators/EMA-0001/tests").json()["data"]
    assert [d["request_id"] for d in done] == [rid] and [p["request_id"] for p in pending] == [other]
    assert done[0]["test_uid"] == tests[0]["test_uid"] == rig.service.uploaded[0]
    assert tests[0]["analysis"]["accepted"] is True
    assert len(rig.service.records) == 1  # one test for the request, none scheduled


def test_a_request_another_gateway_claimed_first_is_left_to_it(
    rig_factory: Callable[..., Rig], backend: LiveBackend
) -> None:
    with backend.client("maintainer") as m:
        m.post("/actuators", json={"actuator_id": "EMA-0001", "constants": CONSTANTS})
        rid = m.post("/actuators/EMA-0001/test-requests").json()["request_id"]
    rig = rig_factory(
        [quiet_node(0)], config=ServiceConfig(plan=PLAN, test_every_s=None), backend=backend.gateway()
    )
    real_claim = rig.service.backend.claim  # type: ignore[union-attr]

    def someone_was_faster(request_id: int):  # type: ignore[no-untyped-def]
        with backend.client("gateway") as g:
            assert g.post(f"/test-requests/{request_id}/claim").status_code == 200
        return real_claim(request_id)

    rig.service.backend.claim = someone_was_faster  # type: ignore[union-attr,method-assign]
    rig.run(4.0)
    assert rig.service.records == [] and rig.service.nodes[0].requests == []
    with backend.client("maintainer") as m:
        assert m.get("/test-requests", params={"state": "running"}).json()["data"][0]["request_id"] == rid


def _requested_test_that_fails(rig_factory: Callable[..., Rig], backend: LiveBackend) -> tuple[Rig, int]:
    """A requested test of EMA-0001 whose every attempt fails (a sample out of order)."""
    with backend.client("maintainer") as m:
        m.post("/actuators", json={"actuator_id": "EMA-0001", "constants": CONSTANTS})
        rid = m.post("/actuators/EMA-0001/test-requests").json()["request_id"]
    rig = rig_factory(
        [quiet_node(0)], config=ServiceConfig(plan=PLAN, test_every_s=None), backend=backend.gateway()
    )
    rig.bridge.up = StreamTamper("swap", at=100)
    return rig, rid


def test_a_requested_test_that_keeps_failing_is_answered_with_the_reason(
    rig_factory: Callable[..., Rig], backend: LiveBackend
) -> None:
    rig, rid = _requested_test_that_fails(rig_factory, backend)

    def failed() -> list[dict[str, object]]:
        with backend.client("maintainer") as m:
            data: list[dict[str, object]] = m.get("/test-requests", params={"state": "failed"}).json()["data"]
            return data

    rig.run(20.0, until=lambda: bool(rig.spool.failures()) and len(rig.spool) == 0)
    (f,) = failed()
    assert f["request_id"] == rid and f["test_uid"] is None
    assert f["detail"] == (
        "the test failed after 3 attempt(s): sample 100 arrived out of order, after sample 101"
    )
    assert rig.spool.failures()[0]["requests"] == [rid]


def test_a_failed_answer_the_spool_cannot_take_releases_the_claim_for_a_later_claim(
    rig_factory: Callable[..., Rig], backend: LiveBackend, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the claim lapses at the backend, which offers the request again; kept as claimed here,
    # this gateway would never take it again in this run
    rig, rid = _requested_test_that_fails(rig_factory, backend)
    released: list[int] = []
    real_release = rig.service.link.release
    monkeypatch.setattr(rig.service.link, "release", lambda r: (released.append(r), real_release(r)))

    def full(*args: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rig.spool, "put_completion", full)
    rig.run(20.0, until=lambda: bool(rig.spool.failures()))
    assert rig.spool.failures()[0]["requests"] == [rid]
    assert released == [rid]


def test_node_constants_reach_the_record(rig_factory: Callable[..., Rig]) -> None:
    node = quiet_node(3, constants=Constants(2.0, 8.0, 0.004), known_ke=0.05)
    rig = rig_factory([node], config=ServiceConfig(plan=PLAN))
    rig.run(3.0, until=lambda: bool(rig.service.records))
    (rec,) = rig.service.records
    assert rec["constants"] == {"amplifier_gain": 2.0, "gear_ratio": 8.0, "screw_lead_m": 0.004}
    assert rec["known"] == {"Ke": 0.05}
    assert rec["excitation"]["node_id"] == 3
    assert wire.TestCommand in {type(rig.proto.decode(m).payload) for m in rig.sent}  # type: ignore[union-attr]


def test_a_full_disk_is_a_recorded_failure_and_the_gateway_keeps_running(
    rig_factory: Callable[..., Rig], monkeypatch: pytest.MonkeyPatch, caplog: pytest.LogCaptureFixture
) -> None:
    rig = rig_factory([quiet_node(0)], config=ServiceConfig(plan=PLAN, test_every_s=5.0))

    def full(record: object) -> None:
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(rig.spool, "put_test", full)
    with caplog.at_level(logging.ERROR, logger="gateway"):
        rig.run(
            3.0, until=lambda: rig.service.nodes.get(0) is not None and rig.service.nodes[0].failures == 1
        )
    assert "cannot write the record to the spool: [Errno 28] No space left on device" in caplog.text
    assert rig.spool.failures()[0]["reason"].startswith("cannot write the record to the spool")
    monkeypatch.undo()  # space again: the next scheduled test is spooled
    rig.run(8.0, until=lambda: bool(rig.service.records))
    assert len(rig.spool) == 1


def test_an_unexpected_error_in_an_upload_pass_backs_off(
    rig_factory: Callable[..., Rig], backend: LiveBackend, caplog: pytest.LogCaptureFixture
) -> None:
    rig = rig_factory([quiet_node(0)], config=ServiceConfig(plan=PLAN), backend=backend.gateway())
    uploader = rig.service.uploader
    assert uploader is not None
    calls = []

    def broken(force: bool = False) -> object:
        calls.append(rig.clock.monotonic())
        raise RuntimeError("the spool directory was unmounted")

    uploader.drain = broken  # type: ignore[method-assign]
    with caplog.at_level(logging.ERROR, logger="gateway"):
        rig.run(5.0)
    assert "upload pass failed: the spool directory was unmounted; next try in" in caplog.text
    assert 2 <= len(calls) <= 4  # about 1, 2 and 4 s apart, not once per tick
    assert all(b - a >= 0.5 for a, b in itertools.pairwise(calls))


def test_a_bus_that_refuses_frames_does_not_stop_the_gateway(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    import can

    from gateway.app import Gateway, GatewayPlan
    from gateway.clock import SimClock
    from gateway.settings import GatewaySettings

    def refuse(msg: can.Message) -> None:
        raise can.CanOperationError("Transmit buffer full")  # nothing acknowledges on an empty bus

    clock = SimClock()
    bus = can.Bus(interface="virtual", channel=unique_channel())
    gw = Gateway(
        GatewaySettings(spool_dir=tmp_path),
        GatewayPlan(service=ServiceConfig(plan=PLAN), sim_time=True),
        clock=clock,
        backend=None,
        buses=(bus, None),
        tap=refuse,  # called before every frame goes on the bus: the bus refuses them all
    )
    svc = gw.service
    with caplog.at_level(logging.WARNING, logger="gateway"):
        for _ in range(300):  # 30 s of heartbeats
            clock.advance(0.1)
            svc.tick()
    gw.close()
    bus.shutdown()
    warnings = [r for r in caplog.records if "cannot send on the bus" in r.getMessage()]
    assert len(warnings) == 1  # said once a minute, not ten times a second


def test_a_request_for_a_refused_node_is_answered_with_the_reason(
    rig_factory: Callable[..., Rig], backend: LiveBackend
) -> None:
    from tests.gateway.test_bad_nodes import rewrite

    with backend.client("maintainer") as m:
        m.post("/actuators", json={"actuator_id": "EMA-0001", "constants": CONSTANTS})
        rid = m.post("/actuators/EMA-0001/test-requests").json()["request_id"]
    rig = rig_factory(
        [quiet_node(0)], config=ServiceConfig(plan=PLAN, test_every_s=None), backend=backend.gateway()
    )
    rig.bridge.up = rewrite("Constants", 0, screw_lead=0.0)
    reason = "the Constants frame of node 0 is out of range: ScrewLead 0 (the DBC allows 1e-06 to 0.065535)"

    def failed() -> list[dict[str, object]]:
        with backend.client("maintainer") as m:
            data: list[dict[str, object]] = m.get("/test-requests", params={"state": "failed"}).json()["data"]
            return data

    rig.run(20.0, until=lambda: len(rig.spool.failures()) == 2 and len(rig.spool) == 0)
    (f,) = failed()
    assert f["request_id"] == rid and f["detail"] == f"EMA-0001 is not tested: {reason}"
    assert [x["reason"] for x in rig.spool.failures()] == [reason, reason]  # found, then the request
    assert not any(m.arbitration_id == rig.proto.frame_id("TestCommand", 0) for m in rig.sent)
