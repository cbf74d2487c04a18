"""Capture integrity: frames lost, repeated, reordered or spoiled between the nodes and the gateway.

Oracle: the node's own trace of each test (`SimulatedNode.last_test`, before any CAN rounding):
a record the gateway spools must equal it sample for sample within the protocol's half-step, with
exactly the planned number of samples. A lost TestData frame is a null in i, w and x at exactly
its sample, with u from the plan (equal to what the node applied); every other fault must end as
a retry or as a recorded failure with its reason, never as a shifted or doubled sample.
"""

from __future__ import annotations

import copy
from collections.abc import Callable

import can
import numpy as np
import pytest

from gateway.can import TestPlan
from gateway.can import protocol as wire
from gateway.can.protocol import Protocol
from gateway.service import ServiceConfig
from tests.gateway.conftest import Rig, quiet_node

PROTO = Protocol.load()
PLAN = TestPlan(duration_s=1.0, rate_hz=1000.0)


class StreamTamper:
    """Acts on the ``at``-th TestData frame of the chosen attempts (1-based) of one node's tests."""

    def __init__(self, action: str, at: int = 300, attempts: set[int] | None = None) -> None:
        self.action = action
        self.at = at
        self.attempts = attempts
        self.attempt = 1
        self.k = 0
        self.held: can.Message | None = None
        self.applied = 0

    def __call__(self, msg: can.Message, d: wire.Decoded | None) -> list[can.Message]:
        if d is not None and isinstance(d.payload, wire.TestEnd):
            self.attempt += 1
            self.k = 0
            return [msg]
        if d is None or not isinstance(d.payload, wire.TestData):
            return [msg]
        k, self.k = self.k, self.k + 1
        if self.held is not None:
            held, self.held = self.held, None
            return [msg, held]
        if k != self.at or (self.attempts is not None and self.attempt not in self.attempts):
            return [msg]
        self.applied += 1
        if self.action == "drop":
            return []
        if self.action == "duplicate":
            return [msg, copy.deepcopy(msg)]
        if self.action == "swap":
            self.held = msg
            return []
        if self.action == "corrupt-repeat":
            p = d.payload
            other = wire.TestData(p.sequence, p.voltage, p.current + 0.5, p.speed, p.position)
            return [msg, PROTO.encode(other, d.node, timestamp=msg.timestamp)]
        if self.action == "error-frame":
            return [msg, can.Message(is_error_frame=True, timestamp=msg.timestamp)]
        raise AssertionError(self.action)


def _rig(rig_factory: Callable[..., Rig], **config: object) -> Rig:
    cfg = ServiceConfig(**{"plan": PLAN, "test_every_s": 3600.0, **config})  # type: ignore[arg-type]
    return rig_factory([quiet_node(0)], config=cfg)


def _spooled(rig: Rig) -> list[dict[str, object]]:
    return [rig.spool.load(item) for item in rig.spool.pending() if item.kind == "test"]


def _assert_equals_trace(record: dict[str, object], rig: Rig) -> None:
    trace = rig.nodes[0].last_test
    assert trace is not None
    sig = record["signals"]
    assert isinstance(sig, dict)
    u, i, w, x = (np.asarray(sig[k]) for k in "uiwx")
    assert u.size == i.size == w.size == x.size == PLAN.n_samples == trace.u.size
    np.testing.assert_array_equal(u, trace.u)  # the node applied exactly what it sent
    assert np.max(np.abs(i - trace.i)) <= 0.0025 + 1e-9
    assert np.max(np.abs(w - trace.w)) <= 0.125 + 1e-9
    assert np.max(np.abs(x - trace.x)) <= 0.5e-6 + 1e-12  # start position and offset both rounded


def test_a_clean_capture_is_the_nodes_test_sample_for_sample(rig_factory: Callable[..., Rig]) -> None:
    rig = _rig(rig_factory)
    rig.run(3.0, until=lambda: bool(rig.service.records))
    (record,) = _spooled(rig)
    _assert_equals_trace(record, rig)
    assert record["actuator_id"] == "EMA-0001" and record["sample_rate_hz"] == 1000.0
    assert record["limits"] == {"supply_v": 24.0, "current_limit_a": 10.0}
    assert rig.service.attempt_failures == []


@pytest.mark.parametrize(
    ("action", "reason"),
    [
        ("swap", "sample 300 arrived out of order, after sample 301"),
        ("corrupt-repeat", "sample 300 arrived twice with different values"),
        ("error-frame", "bus error during the test (error frame)"),
    ],
)
def test_a_spoiled_stream_is_retried_and_the_record_has_no_hole(
    rig_factory: Callable[..., Rig], action: str, reason: str
) -> None:
    rig = _rig(rig_factory)
    tamper = StreamTamper(action, at=300, attempts={1})
    rig.bridge.up = tamper
    rig.run(8.0, until=lambda: bool(rig.service.records))
    assert tamper.applied == 1
    assert rig.service.attempt_failures == [("EMA-0001", reason)]
    (record,) = _spooled(rig)
    _assert_equals_trace(record, rig)  # the second test, whole
    assert rig.nodes[0].tests_run == 1  # the spoiled one was aborted, not completed


def test_an_exact_repeat_of_a_frame_is_dropped_not_doubled(rig_factory: Callable[..., Rig]) -> None:
    rig = _rig(rig_factory)
    tamper = StreamTamper("duplicate", at=300)
    rig.bridge.up = tamper
    rig.run(3.0, until=lambda: bool(rig.service.records))
    assert tamper.applied == 1 and rig.service.attempt_failures == []
    (record,) = _spooled(rig)
    _assert_equals_trace(record, rig)


def test_a_stream_spoiled_every_time_is_a_recorded_failure(rig_factory: Callable[..., Rig]) -> None:
    rig = _rig(rig_factory)
    rig.bridge.up = StreamTamper("swap", at=500)
    rig.run(15.0, until=lambda: bool(rig.spool.failures()))
    assert _spooled(rig) == [] and rig.service.records == []
    (failure,) = rig.spool.failures()
    assert failure["actuator_id"] == "EMA-0001" and failure["attempts"] == 3
    assert failure["reason"] == "sample 500 arrived out of order, after sample 501"
    assert [r for _, r in rig.service.attempt_failures] == [failure["reason"]] * 3
    st_ = rig.service.nodes[0]
    assert st_.failures == 1 and st_.due_at is not None  # the schedule goes on


def test_a_node_that_never_starts_times_out_and_is_tried_again(rig_factory: Callable[..., Rig]) -> None:
    rig = _rig(rig_factory)
    dropped = []

    def drop_first_command(msg: can.Message, d: wire.Decoded | None) -> list[can.Message]:
        if d is not None and isinstance(d.payload, wire.TestCommand) and not dropped:
            dropped.append(msg)
            return []
        return [msg]

    rig.bridge.down = drop_first_command
    rig.run(8.0, until=lambda: bool(rig.service.records))
    assert len(dropped) == 1
    assert rig.service.attempt_failures == [("EMA-0001", "the node did not start the test within 0.5 s")]
    _assert_equals_trace(_spooled(rig)[0], rig)


def test_a_drive_fault_mid_test_is_retried(rig_factory: Callable[..., Rig]) -> None:
    rig = _rig(rig_factory)
    rig.run(
        0.5, until=lambda: rig.service.nodes.get(0) is not None and rig.service.nodes[0].capture is not None
    )
    rig.run(0.3)
    rig.nodes[0].inject_drive_fault()
    rig.run(10.0, until=lambda: bool(rig.service.records))
    (who, reason), *_ = rig.service.attempt_failures
    assert who == "EMA-0001" and reason.startswith("the drive reported a fault during the test after 3")
    _assert_equals_trace(_spooled(rig)[0], rig)


def test_a_node_that_goes_silent_mid_test_is_a_recorded_failure_then_tested_when_back(
    rig_factory: Callable[..., Rig],
) -> None:
    rig = _rig(rig_factory, test_every_s=5.0)
    rig.run(1.0, until=lambda: 0 in rig.service.nodes and rig.service.nodes[0].capture is not None)
    rig.run(0.4)
    rig.nodes[0].go_silent(until=rig.clock.monotonic() + 3.0)
    rig.run(2.5)
    st_ = rig.service.nodes[0]
    assert st_.silent
    (failure,) = rig.spool.failures()
    assert failure["reason"].startswith("the node went silent mid-test (nothing for 0.2")
    assert failure["reason"].endswith("then the node went silent")
    assert _spooled(rig) == []
    rig.run(10.0, until=lambda: bool(rig.service.records))
    assert not st_.silent
    _assert_equals_trace(_spooled(rig)[0], rig)


def test_tests_wait_until_the_node_is_idle(rig_factory: Callable[..., Rig]) -> None:
    rig = _rig(rig_factory)
    demand = wire.ControlDemand(int(wire.DemandMode.VOLTAGE), 0, voltage_demand=2.0)
    for k in range(400):  # another controller drives the actuator for 0.8 s
        rig.gw_bus.send(PROTO.encode(demand, 0, timestamp=0.0))
        rig.bridge.pump()
        rig.step()
        assert rig.service.nodes.get(0) is None or rig.service.nodes[0].capture is None, k
    rig.run(3.0, until=lambda: bool(rig.service.records))
    record = _spooled(rig)[0]
    assert record["signals"]["w"][0] == 0.0  # type: ignore[index]  # from rest, as the model assumes
