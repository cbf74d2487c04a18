"""Capture integrity, lost frames: nulls in i, w and x at exactly the lost samples, u from the plan.

Oracles: the node's own trace of the test (`SimulatedNode.last_test`) for the rig-level test, and
for the assembly alone the clean stream of the plan's input: a test that loses up to the limits
(5 % of its frames, 127 in a row) is a record with nulls exactly where frames were lost; beyond
them, a refusal with its reason. Rig-level capture: tests/gateway/test_capture.py.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import astuple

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
