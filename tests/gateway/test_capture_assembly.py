"""Capture integrity, the assembly alone: any tampering with a node's stream gives the original
stream or an error, and the end frame is checked against what arrived.

Oracle: the clean stream itself (seeded random frames on the protocol's grid): after tampering,
the assembly must give exactly its rows (exact adjacent copies collapsed) or refuse the stream
with a reason, never a shifted or doubled sample. Rig-level capture: tests/gateway/test_capture.py.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.can import TestAssembly, TestPlan
from gateway.can import protocol as wire
from gateway.can.protocol import Protocol

PROTO = Protocol.load()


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
