"""Capture integrity: frames lost, repeated, reordered or spoiled between the nodes and the gateway.

Oracle: the node's own trace of each test (`SimulatedNode.last_test`, before any CAN rounding):
a record the gateway spools must equal it sample for sample within the protocol's half-step, with
exactly the planned number of samples. A lost TestData frame is a null in i, w and x at exactly
its sample, with u from the plan (equal to what the node applied); every other fault must end as
a retry or as a recorded failure with its reason, never as a shifted or doubled sample.
"""

from __future__ import annotations

import copy
import json
from collections.abc import Callable
from dataclasses import astuple
from pathlib import Path

import can
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.can import TestAssembly, TestPlan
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


# --- the assembly alone: any tampering gives the original stream or an error ------------------

N = 600
ASM_PLAN = TestPlan(duration_s=0.6, rate_hz=1000.0)


def _stream(seed: int) -> list[wire.TestData]:
    rng = np.random.default_rng(seed)
    return [
        wire.TestData(
            k % 256,
            0.0125 * int(rng.integers(-2000, 2000)),
            0.005 * int(rng.integers(-4000, 4000)),
            0.25 * int(rng.integers(-4000, 4000)),
            5e-7 * int(rng.integers(-100000, 100000)),
        )
        for k in range(N)
    ]


ops = st.lists(
    st.tuples(st.sampled_from(["drop", "dup", "swap", "corrupt", "late-dup"]), st.integers(0, N - 2)),
    max_size=4,
)


@settings(max_examples=300, deadline=None)
@given(ops=ops, seed=st.integers(0, 3))
def test_any_tampering_gives_the_whole_stream_or_a_reason(ops: list[tuple[str, int]], seed: int) -> None:
    clean = _stream(seed)
    frames: list[wire.TestData] = list(clean)
    for op, k in ops:
        k = min(k, len(frames) - 2)
        p = frames[k]
        if op == "drop":
            del frames[k]
        elif op == "dup":
            frames.insert(k + 1, p)  # an exact, adjacent copy: CAN's own double frame
        elif op == "swap":
            frames[k], frames[k + 1] = frames[k + 1], p
        elif op == "corrupt":
            frames.insert(
                k + 1, wire.TestData(p.sequence, p.voltage + 0.0125, p.current, p.speed, p.position)
            )
        elif op == "late-dup":
            frames.insert(min(k + 3, len(frames)), p)  # a copy that arrives after later frames
    # The one harmless change: exact copies right after their original. What is left must be
    # one frame per sample, in order, or the stream is refused. (A changed value under the right
    # sequence number is not the assembly's to see: the CAN CRC guards the frame's content.)
    collapsed = [f for n, f in enumerate(frames) if n == 0 or f != frames[n - 1]]
    whole = [f.sequence for f in collapsed] == [k % 256 for k in range(N)]
    asm = TestAssembly(ASM_PLAN, PROTO)
    for payload in [*frames, wire.TestEnd(0, 0, N, 0, 0.0)]:
        asm.add(payload)
    if whole:
        assert asm.error is None and asm.end is not None
        assert asm.rows == [(d.voltage, d.current, d.speed, d.position) for d in collapsed]
        assert asm.duplicates == len(frames) - N
        if all(op in ("dup",) for op, _ in ops):
            assert collapsed == clean
    else:
        assert asm.error is not None and asm.error.reason, "a stream with a hole or a repeat is refused"
        assert asm.end is None


def test_the_end_frame_is_checked_against_what_arrived() -> None:
    clean = _stream(0)
    cases = {
        "the node sent 601 samples but 600 arrived": wire.TestEnd(0, 0, 601, 0, 0.0),
        "the node aborted the test after 600 samples": wire.TestEnd(1, 0, 600, 0, 0.0),
        "signal(s) i exceeded the protocol's range and were clipped": wire.TestEnd(0, 2, 600, 0, 0.0),
        "the node ended the test with unknown result code 9": wire.TestEnd(9, 0, 600, 0, 0.0),
    }
    for reason, end in cases.items():
        asm = TestAssembly(ASM_PLAN, PROTO)
        for p in [*clean, end]:
            asm.add(p)
        assert asm.error is not None and asm.error.reason == reason
    asm = TestAssembly(ASM_PLAN, PROTO)
    for p in [*clean, wire.TestEnd(0, wire.CLIPPED_X, 600, 0, 0.25)]:
        asm.add(p)
    assert asm.error is None and "x" not in asm.signals()  # x is optional: dropped, not wrong


def test_failures_are_kept_in_the_spool(tmp_path: Path) -> None:
    from gateway.service.spool import Spool

    spool = Spool(tmp_path)
    spool.record_failure({"actuator_id": "EMA-0001", "reason": "r1"})
    spool.record_failure({"actuator_id": "EMA-0002", "reason": "r2"})
    assert [f["reason"] for f in Spool(tmp_path).failures()] == ["r1", "r2"]
    assert all(json.loads(line) for line in (tmp_path / "failures.jsonl").read_text().splitlines())


# --- lost frames: nulls where they were lost, the input from the plan -------------------------

LOSS_PLAN = TestPlan(duration_s=4.0, rate_hz=1000.0)


class RandomDrop:
    """Drops TestData frames at random (seeded, probability ``p``) and at the given samples."""

    def __init__(self, p: float, seed: int, at: frozenset[int] = frozenset()) -> None:
        self.rng = np.random.default_rng(seed)
        self.p = p
        self.at = at
        self.k = 0
        self.dropped: list[list[int]] = [[]]  # per test, the samples whose frame was dropped

    def __call__(self, msg: can.Message, d: wire.Decoded | None) -> list[can.Message]:
        if d is not None and isinstance(d.payload, wire.TestEnd):
            self.dropped.append([])
            self.k = 0
        if d is None or not isinstance(d.payload, wire.TestData):
            return [msg]
        k, self.k = self.k, self.k + 1
        if k in self.at or self.rng.random() < self.p:
            self.dropped[-1].append(k)
            return []
        return [msg]


def test_lost_frames_are_nulls_exactly_where_they_were_lost_and_u_is_the_plan(
    rig_factory: Callable[..., Rig], caplog: pytest.LogCaptureFixture
) -> None:
    cfg = ServiceConfig(plan=LOSS_PLAN, test_every_s=3600.0)
    rig = rig_factory([quiet_node(0)], config=cfg)
    # 0.1 % at random, plus the first sample, a run of three and the last (lost before the TestEnd)
    drop = RandomDrop(0.001, seed=3, at=frozenset({0, 1000, 1001, 1002, 3999}))
    rig.bridge.up = drop
    with caplog.at_level("INFO", logger="gateway"):
        rig.run(8.0, until=lambda: bool(rig.service.records))
    assert rig.service.attempt_failures == []
    lost = drop.dropped[0]
    assert len(lost) >= 7 and {0, 1000, 1001, 1002, 3999} <= set(lost)  # the seed drops 2 or more at random
    (item,) = [i for i in rig.spool.pending() if i.kind == "test"]
    raw = item.path.read_bytes()
    assert b"NaN" not in raw  # strict JSON: null
    record = json.loads(raw)
    trace = rig.nodes[0].last_test
    assert trace is not None
    sig = record["signals"]
    for name in "iwx":
        assert len(sig[name]) == LOSS_PLAN.n_samples
        assert [k for k, v in enumerate(sig[name]) if v is None] == lost, name
    keep = np.ones(LOSS_PLAN.n_samples, dtype=bool)
    keep[lost] = False
    i = np.array([np.nan if v is None else v for v in sig["i"]])
    x = np.array([np.nan if v is None else v for v in sig["x"]])
    assert np.max(np.abs(i[keep] - trace.i[keep])) <= 0.0025 + 1e-9
    assert np.max(np.abs(x[keep] - trace.x[keep])) <= 0.5e-6 + 1e-12
    # u is whole and is what the node applied, lost samples included: rebuilt from the plan
    np.testing.assert_array_equal(np.asarray(sig["u"]), trace.u)
    plan = TestPlan(LOSS_PLAN.duration_s, LOSS_PLAN.rate_hz, LOSS_PLAN.design, record["excitation"]["seed"])
    np.testing.assert_array_equal(np.asarray(sig["u"]), plan.excitation(PROTO)[0])
    assert record["capture"] == {
        "samples": 4000,
        "lost_samples": len(lost),
        "frames_lost": len(lost),
        "repeated_frames": 0,
    }
    assert any(f"{len(lost)} TestData frame(s) lost" in r.getMessage() for r in caplog.records)


def _plan_stream(plan: TestPlan, seed: int = 0) -> list[wire.TestData]:
    """A node's frames for ``plan``: the plan's input, random measurements on the protocol's grid."""
    u, _ = plan.excitation(PROTO)
    rng = np.random.default_rng(seed)
    return [
        wire.TestData(
            k % 256,
            float(u[k]),
            0.005 * int(rng.integers(-4000, 4000)),
            0.25 * int(rng.integers(-4000, 4000)),
            5e-7 * int(rng.integers(-100000, 100000)),
        )
        for k in range(plan.n_samples)
    ]


def _assemble(
    plan: TestPlan, frames: list[tuple[int, wire.TestData]], end: wire.TestEnd | None = None
) -> TestAssembly:
    """Feed ``(sample index, frame)`` pairs, with timestamps from the index, then the end."""
    asm = TestAssembly(plan, PROTO)
    for k, f in frames:
        asm.add(f, 100.0 + k / plan.rate_hz)
    asm.add(end or wire.TestEnd(0, 0, plan.n_samples, plan.seed, 0.0))
    return asm


AS_PLAN = TestPlan(duration_s=4.0, rate_hz=1000.0, seed=77)


@pytest.mark.parametrize(
    ("lost", "reason"),
    [
        (range(0, 4000, 20), None),  # 200 = 5 %: the most a test may lose
        (range(0, 4000, 19), "201 of 4000 TestData frames lost (5.03 %): more than the 5 % a test may lose"),
        (range(500, 627), None),  # 127 in a row
        (
            range(500, 628),
            "sample 372 arrived again after later samples (at sample 500), or 128 frames were lost in a "
            "row (more than the 127 the sequence counter can tell from that)",
        ),
        (
            range(1000, 1256),  # 256 in a row: the counter comes round, only the timestamps show it
            "257 sample periods passed between samples 999 and 1000 by the frames' timestamps: a run of "
            "lost frames longer than the 8-bit sequence counter can count",
        ),
    ],
    ids=["5pct", "over-5pct", "run-127", "run-128", "run-256"],
)
def test_losses_up_to_the_limits_give_a_record_beyond_them_a_reason(lost: range, reason: str | None) -> None:
    clean = _plan_stream(AS_PLAN)
    gone = set(lost)
    asm = _assemble(AS_PLAN, [(k, f) for k, f in enumerate(clean) if k not in gone])
    if reason is None:
        assert asm.error is None and asm.end is not None and asm.lost == len(gone)
        sig = asm.signals()
        assert [k for k, v in enumerate(sig["i"]) if v is None] == sorted(gone)
        assert sig["u"] == [f.voltage for f in clean]
    else:
        assert asm.error is not None and asm.error.reason == reason and asm.error.retry


def test_a_lost_frame_of_a_node_whose_input_is_not_the_plans_refuses_the_test() -> None:
    own = [
        wire.TestData(f.sequence, round(f.voltage + 0.0125 * (k % 3 == 0), 4), *astuple(f)[2:])
        for k, f in enumerate(_plan_stream(AS_PLAN))
    ]
    whole = _assemble(AS_PLAN, list(enumerate(own)))
    assert whole.error is None and whole.signals()["u"] == [f.voltage for f in own]  # its own input: kept
    # one step off the plan at most is still the plan's generator (rounding at a step's edge)
    asm = _assemble(AS_PLAN, [(k, f) for k, f in enumerate(own) if k != 10])
    assert asm.error is None and asm.lost == 1
    other = [wire.TestData(f.sequence, -f.voltage, *astuple(f)[2:]) for f in _plan_stream(AS_PLAN)]
    asm = _assemble(AS_PLAN, [(k, f) for k, f in enumerate(other) if k != 10])
    assert asm.error is not None
    assert asm.error.reason.startswith(
        "1 TestData frame(s) lost (first: sample 10), and the lost inputs cannot be rebuilt: the node's "
        "input does not follow the plan's generator (sample 0 has u = "
    )


def test_the_end_frame_must_echo_the_seed_of_the_test() -> None:
    asm = _assemble(AS_PLAN, list(enumerate(_plan_stream(AS_PLAN))), wire.TestEnd(0, 0, 4000, 78, 0.0))
    assert asm.error is not None and asm.error.retry
    assert asm.error.reason == (
        "the node's TestEnd echoes seed 78, but the test was started with seed 77: it is not this test's end"
    )
    refused = TestAssembly(AS_PLAN, PROTO)
    refused.add(wire.TestEnd(int(wire.TestResult.BUSY), 0, 0, 5, 0.0))
    assert refused.error is not None and "echoes seed 5" in refused.error.reason


PROP_PLAN = TestPlan(duration_s=1.0, rate_hz=1000.0, seed=11)
PROP_STREAM = _plan_stream(PROP_PLAN, seed=2)


@settings(max_examples=200, deadline=None)
@given(
    # 0 to 60 lost of 1000: both sides of the 5 % limit (50)
    lost=st.integers(0, 60).flatmap(
        lambda n: st.sets(st.integers(0, PROP_PLAN.n_samples - 1), min_size=n, max_size=n)
    ),
    dups=st.sets(st.integers(0, PROP_PLAN.n_samples - 1), max_size=3),
)
def test_any_loss_up_to_the_limits_gives_nulls_exactly_there_and_the_plans_input(
    lost: set[int], dups: set[int]
) -> None:
    frames: list[tuple[int, wire.TestData]] = []
    for k, f in enumerate(PROP_STREAM):
        if k not in lost:
            frames.append((k, f))
            if k in dups:
                frames.append((k, f))  # CAN's own double frame: dropped
    asm = _assemble(PROP_PLAN, frames, wire.TestEnd(0, 0, PROP_PLAN.n_samples, PROP_PLAN.seed, 0.0))
    longest = run = 0
    for k in range(PROP_PLAN.n_samples):
        run = run + 1 if k in lost else 0
        longest = max(longest, run)
    if len(lost) <= asm.max_lost and longest <= 127:
        assert asm.error is None and asm.end is not None, asm.error
        sig = asm.signals()
        for name in "iwx":
            assert {k for k, v in enumerate(sig[name]) if v is None} == lost
        assert sig["u"] == [f.voltage for f in PROP_STREAM]
        kept = [f for k, f in enumerate(PROP_STREAM) if k not in lost]
        got = np.array([v for v in sig["i"] if v is not None])
        np.testing.assert_allclose(got, [f.current for f in kept], rtol=0, atol=1e-12)
        assert asm.report()["lost_samples"] == len(lost) and asm.duplicates == len(dups - lost)
    else:
        assert asm.error is not None and asm.end is None
