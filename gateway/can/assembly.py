"""From a node's test-data stream to an ``ema.test/1`` record, with integrity checks.

`TestAssembly` checks one test's frames as they come. The sequence counter must advance by one
per sample; a forward jump is frames lost, anything else (a frame out of order, a repeat with
other values) spoils the test. An exact copy of the previous frame is dropped and counted: CAN
itself can deliver a frame twice (a transmitter that sees an error in the last bit of the
end-of-frame sends it again, while the receivers already took it), and the copy carries nothing
new. The node's TestEnd must echo the test's seed and report a complete test with as many
samples as the plan asked for.

**Lost frames.** The input is known without the frames: the node generates it from the
TestCommand's seed and design (`TestPlan.excitation`, the same code the simulated nodes run),
and every frame that does arrive is checked against it. So a test with a few lost TestData
frames still gives a record: u is whole (from the plan where a frame was lost), and i, w and x
are ``null`` at the lost samples, never interpolated. The record says how many in its
``capture`` block. A test is refused when more than `MAX_LOST_FRACTION` of its samples are lost,
when more than `MAX_LOST_RUN` are lost in a row (the 8-bit counter could not tell that from a
reordering), or when frames are lost from a node whose input does not follow the plan's
generator (a node with its own excitation: its lost inputs cannot be rebuilt).
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import numpy as np
from numpy.typing import NDArray

from actuator.identification.record_parser import parse_record
from contract.record import SCHEMA, format_time
from gateway.can import protocol as wire
from gateway.can.identity import NodeIdentity
from gateway.can.protocol import Protocol
from gateway.can.testplan import TestPlan

__all__ = ["MAX_LOST_FRACTION", "MAX_LOST_RUN", "Failure", "TestAssembly", "build_record"]

MAX_LOST_FRACTION = 0.05
"""A test with more of its TestData frames lost than this fraction is refused."""
MAX_LOST_RUN = 127
"""Frames lost in a row beyond which the 8-bit sequence counter is ambiguous: refused."""
_STALL_PERIODS = 192
"""Sample periods between two received frames, beyond those the counter accounts for, that mean
a hidden run of 256 lost frames (timestamps from the receiver; a sender that batches its frames
may delay some by up to this many periods)."""

_RESULT_REASON = {
    wire.TestResult.ABORTED: ("the node aborted the test", True),
    wire.TestResult.DRIVE_FAULT: ("the drive reported a fault during the test", True),
    wire.TestResult.BUSY: ("the node was busy (not at rest) and refused the test", True),
    wire.TestResult.BAD_PARAMETERS: ("the node refused the test parameters", False),
}

Row = tuple[float, float, float, float]


@dataclass(frozen=True)
class Failure:
    """A test that gave no record: why, and whether another attempt may succeed."""

    reason: str
    retry: bool


class TestAssembly:
    """The frames of one test, checked as they arrive.

    Parameters
    ----------
    plan : TestPlan
        What was asked for (the sample count to expect, the input to rebuild lost samples from).
    proto : Protocol
        The protocol (for the signals' resolutions).

    Attributes
    ----------
    rows : list
        One entry per sample so far: ``(u, i, w, x - x0)`` as received, or None for a lost frame.
    lost : int
        TestData frames lost (samples with no frame).
    duplicates : int
        Exact copies dropped.
    """

    __test__ = False

    def __init__(self, plan: TestPlan, proto: Protocol) -> None:
        self.plan = plan
        self.proto = proto
        self.rows: list[Row | None] = []
        self.lost = 0
        self.duplicates = 0
        self.end: wire.TestEnd | None = None
        self.error: Failure | None = None
        self._last: wire.TestData | None = None
        self._last_ts: float | None = None
        self._n_plan = plan.n_samples
        self._rate = float(plan.rate_hz)
        # one step, and a little: a node rounding at a step's edge still follows the plan
        self._u_tol = 1.01 * proto.resolution("TestData", "voltage")
        try:
            self._u_plan: list[float] | None = plan.excitation(proto)[0].tolist()
        except ValueError:
            self._u_plan = None  # a plan the node refuses: no input to rebuild
        self._off_plan: str | None = None  # where the received input left the plan, if it did

    @property
    def finished(self) -> bool:
        """A TestEnd arrived, or the stream is already broken."""
        return self.end is not None or self.error is not None

    @property
    def max_lost(self) -> int:
        """The most TestData frames a test may lose and still give a record."""
        return math.floor(MAX_LOST_FRACTION * self.plan.n_samples)

    def add(self, payload: wire.Payload, timestamp: float | None = None) -> None:
        """Take a TestData or TestEnd payload of this node (others are ignored).

        ``timestamp`` [s] is the frame's reception time when known: it lets the assembly see a
        run of lost frames as long as the sequence counter's period.
        """
        if self.finished:
            return
        if isinstance(payload, wire.TestData):
            self._data(payload, timestamp)
        elif isinstance(payload, wire.TestEnd):
            self._end(payload)

    def fail(self, reason: str, retry: bool = True) -> None:
        """Break the stream from outside (time-out, bus error)."""
        if self.error is None and self.end is None:
            self.error = Failure(reason, retry)

    def _data(self, d: wire.TestData, ts: float | None) -> None:
        # the per-frame path of every capture: plain Python, no numpy scalars
        rows = self.rows
        n = len(rows)
        n_plan = self._n_plan
        expected = n % 256
        if n and d.sequence == (expected - 1) % 256:
            if d == self._last:
                self.duplicates += 1
            else:
                self.error = Failure(f"sample {n - 1} arrived twice with different values", True)
            return
        gap = (d.sequence - expected) % 256
        if n + gap >= n_plan:
            self.error = Failure(f"more than the {n_plan} samples asked for arrived", True)
            return
        if gap > MAX_LOST_RUN:
            self.error = Failure(self._out_of_order(d.sequence, n, gap), True)
            return
        last_ts = self._last_ts
        if ts and last_ts and (ts - last_ts) * self._rate > gap + 1 + _STALL_PERIODS:
            self.error = Failure(
                f"{(ts - last_ts) * self._rate:.0f} sample periods passed between samples {n - 1} and "
                f"{n + gap} by the frames' timestamps: a run of lost frames longer than the 8-bit "
                "sequence counter can count",
                True,
            )
            return
        if gap:
            rows.extend([None] * gap)
            self.lost += gap
        k = n + gap
        rows.append((d.voltage, d.current, d.speed, d.position))
        self._last = d
        self._last_ts = ts
        if self._off_plan is None:
            planned = self._u_plan[k] if self._u_plan is not None else None
            if planned is None or abs(d.voltage - planned) > self._u_tol:
                self._off_plan = (
                    "the test plan has no input to rebuild from"
                    if planned is None
                    else f"sample {k} has u = {d.voltage:g} V, the plan's generator {planned:g} V"
                )
                self._check_losses()
        if gap:
            self._check_losses()

    def _out_of_order(self, seq: int, n: int, gap: int) -> str:
        back = (n - seq) % 256  # how far behind the next expected sample the frame is
        j = n - back
        if 0 <= j < n and self.rows[j] is None:
            return f"sample {j} arrived out of order, after sample {n - 1}"
        if 0 <= j < n:
            return (
                f"sample {j} arrived again after later samples (at sample {n}), or {gap} frames were "
                f"lost in a row (more than the {MAX_LOST_RUN} the sequence counter can tell from that)"
            )
        return (
            f"{gap} frame(s) missing at sample {n} (sequence {seq}, expected {n % 256}): more "
            f"than the {MAX_LOST_RUN} in a row that the sequence counter can tell from frames out of order"
        )

    def _check_losses(self) -> None:
        """Refuse a test that lost too much, or lost inputs that cannot be rebuilt."""
        n_plan = self.plan.n_samples
        if self.lost > self.max_lost:
            self.error = Failure(
                f"{self.lost} of {n_plan} TestData frames lost ({100 * self.lost / n_plan:.3g} %): more "
                f"than the {100 * MAX_LOST_FRACTION:g} % a test may lose",
                True,
            )
        elif self.lost and self._off_plan is not None:
            first = next(k for k, r in enumerate(self.rows) if r is None)
            self.error = Failure(
                f"{self.lost} TestData frame(s) lost (first: sample {first}), and the lost inputs "
                f"cannot be rebuilt: the node's input does not follow the plan's generator "
                f"({self._off_plan})",
                True,
            )

    def _end(self, e: wire.TestEnd) -> None:
        if e.seed != self.plan.seed:
            self.error = Failure(
                f"the node's TestEnd echoes seed {e.seed}, but the test was started with seed "
                f"{self.plan.seed}: it is not this test's end",
                True,
            )
            return
        try:
            result = wire.TestResult(e.result)
        except ValueError:
            self.error = Failure(f"the node ended the test with unknown result code {e.result}", True)
            return
        n = len(self.rows)
        if result != wire.TestResult.COMPLETE:
            reason, retry = _RESULT_REASON[result]
            self.error = Failure(f"{reason} after {e.samples} samples", retry)
            return
        tail = e.samples - n
        if 0 < tail <= MAX_LOST_RUN and e.samples <= self.plan.n_samples:
            # the last frames were lost: the end frame says how many were sent
            self.rows.extend([None] * tail)
            self.lost += tail
            self._check_losses()
            if self.error is not None:
                return
        if e.samples != len(self.rows):
            self.error = Failure(f"the node sent {e.samples} samples but {n} arrived", True)
        elif e.samples != self.plan.n_samples:
            self.error = Failure(
                f"the node sent {e.samples} samples, the plan asked for {self.plan.n_samples}", True
            )
        elif e.clipped & (wire.CLIPPED_U | wire.CLIPPED_I | wire.CLIPPED_W):
            names = [n for bit, n in ((1, "u"), (2, "i"), (4, "w")) if e.clipped & bit]
            self.error = Failure(
                f"signal(s) {', '.join(names)} exceeded the protocol's range and were clipped", False
            )
        else:
            self.end = e

    def signals(self) -> dict[str, list[float | None]]:
        """The complete test's signals ``u, i, w`` and (unless clipped) absolute ``x``.

        u is whole (the plan's input where a frame was lost); i, w and x hold None there.

        Raises
        ------
        RuntimeError
            If the test is not complete and intact (check `error` first).
        """
        if self.end is None or self.error is not None:
            raise RuntimeError("the test is not complete")
        nan = (math.nan,) * 4
        a = np.asarray([nan if r is None else r for r in self.rows], dtype=float).reshape(-1, 4)
        lost = np.isnan(a[:, 1])
        if lost.any():
            assert self._u_plan is not None
            a[lost, 0] = np.asarray(self._u_plan)[lost]
        grid = self.proto.on_grid
        out: dict[str, list[float | None]] = {
            "u": grid("TestData", "voltage", a[:, 0]).tolist(),
            "i": _nulls(grid("TestData", "current", a[:, 1])),
            "w": _nulls(grid("TestData", "speed", a[:, 2])),
        }
        if not self.end.clipped & wire.CLIPPED_X:
            out["x"] = _nulls(grid("TestData", "position", self.end.start_position + a[:, 3]))
        return out

    def report(self) -> dict[str, int]:
        """The record's ``capture`` block: samples, lost samples (= lost TestData frames), repeats."""
        return {
            "samples": len(self.rows),
            "lost_samples": self.lost,
            "frames_lost": self.lost,
            "repeated_frames": self.duplicates,
        }


def _nulls(values: NDArray[np.float64]) -> list[float | None]:
    return [None if math.isnan(v) else v for v in values.tolist()]


def build_record(
    node: NodeIdentity,
    plan: TestPlan,
    signals: Mapping[str, list[float | None]],
    started_at: datetime,
    test_uid: str | None = None,
    capture: Mapping[str, int] | None = None,
    temperature_c: float | None = None,
) -> dict[str, Any]:
    """An ``ema.test/1`` record of a captured test (validated against the contract).

    Parameters
    ----------
    node : NodeIdentity
        The actuator: id, constants, drive limits, known parameters.
    plan : TestPlan
        The test (rate and excitation).
    signals : dict
        ``u, i, w`` and optionally ``x``, equal lengths [V, A, rad/s, m]; None for a lost sample.
    started_at : datetime
        When the test started (UTC).
    test_uid : str, optional
        The idempotency key (default: a new random UUID).
    capture : dict, optional
        The capture's report (`TestAssembly.report`), kept in the record as ``capture``.
    temperature_c : float, optional
        The node's winding temperature at the test's start [C] (its Temperature frame).

    Raises
    ------
    RecordError
        If the node's identity or the signals break the record's rules (the message says which).
    """
    c = node.constants
    record: dict[str, Any] = {
        "schema": SCHEMA,
        "test_uid": test_uid or str(uuid.uuid4()),
        "actuator_id": node.actuator_id,
        "started_at": format_time(started_at),
        "sample_rate_hz": float(plan.rate_hz),
        "constants": {
            "amplifier_gain": c.amplifier_gain,
            "gear_ratio": c.gear_ratio,
            "screw_lead_m": c.screw_lead_m,
        },
        "signals": dict(signals),
        "limits": {"supply_v": node.supply_v, "current_limit_a": node.current_limit_a},
        "excitation": {
            "signal": plan.design.signal,
            "amplitude_v": plan.design.amplitude_v,
            "bandwidth_hz": plan.design.bandwidth_hz,
            "offset_v": plan.design.offset_v,
            "seed": plan.seed,
            "node_id": node.node_id,
        },
    }
    if node.known:
        record["known"] = node.known
    if capture is not None:
        record["capture"] = dict(capture)
    if temperature_c is not None:
        record["temperature_c"] = float(temperature_c)
    parse_record(record)
    return record
