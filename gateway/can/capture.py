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

`NodeIdentity.from_parts` turns a node's Identity, Constants and KnownParameters frames into the
actuator's identity and checks them: protocol version, every value within the DBC's range, the
record's own rules for constants and limits, the analysis's rules for known parameters. A node
that breaks them is *refused* (`NodeIdentity.refused` says why): it is not tested, and only its
tests are lost.

`Capture` adds what only a live bus has: time-outs (the node never starts, goes silent mid-test,
never ends), bus errors, and the raw frames of the test for a CAN log.
"""

from __future__ import annotations

import math
import uuid
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, Literal

import can
import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from actuator.identification.perturbation import PerturbationDesign, split_seed
from actuator.identification.physics import Closure
from actuator.identification.record_parser import parse_record
from actuator.model.params import Constants as PhysicalConstants
from contract.record import SCHEMA, RecordConstants, RecordError, RecordLimits
from gateway.can import protocol as wire
from gateway.can.protocol import Decoded, Protocol

__all__ = [
    "IDENTITY_KINDS",
    "MAX_LOST_FRACTION",
    "MAX_LOST_RUN",
    "Capture",
    "Failure",
    "NodeIdentity",
    "TestAssembly",
    "TestPlan",
    "Timeouts",
    "build_record",
    "check_timeouts",
    "missing_parts",
]

MAX_LOST_FRACTION = 0.05
"""A test with more of its TestData frames lost than this fraction is refused."""
MAX_LOST_RUN = 127
"""Frames lost in a row beyond which the 8-bit sequence counter is ambiguous: refused."""
_STALL_PERIODS = 192
"""Sample periods between two received frames, beyond those the counter accounts for, that mean
a hidden run of 256 lost frames (timestamps from the receiver; a sender that batches its frames
may delay some by up to this many periods)."""
IDENTITY_KINDS = ("Identity", "Constants", "KnownParameters")
"""The frames that say who a node is, sent together when the gateway asks."""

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


@dataclass(frozen=True)
class TestPlan:
    """The perturbation test the gateway asks for.

    Parameters
    ----------
    duration_s : float
        Length [s] (0.01 s steps, at most 10.23 s).
    rate_hz : float
        Sample rate [Hz] (whole hertz, 50-4095): one TestData frame per sample.
    design : PerturbationDesign
        Excitation: signal, RMS [V], bandwidth [Hz], offset [V].
    seed : int
        Seed of the excitation, 0-4095.
    """

    __test__ = False
    duration_s: float = 4.0
    rate_hz: float = 1000.0
    design: PerturbationDesign = field(default_factory=PerturbationDesign)
    seed: int = 0

    @property
    def n_samples(self) -> int:
        """Samples in the test."""
        return round(self.duration_s * self.rate_hz)

    def command(self) -> wire.TestCommand:
        """The TestCommand frame payload that starts this test."""
        d = self.design
        return wire.TestCommand(
            command=int(wire.Command.START),
            signal=int(wire.TestSignal.PRBS if d.signal == "prbs" else wire.TestSignal.NOISE),
            seed=self.seed,
            duration=self.duration_s,
            sample_rate=self.rate_hz,
            amplitude=d.amplitude_v,
            bandwidth=d.bandwidth_hz,
            offset=d.offset_v,
        )

    @classmethod
    def from_command(cls, cmd: wire.TestCommand) -> TestPlan:
        """The plan a TestCommand frame carries (as decoded, on the protocol's steps)."""
        signal: Literal["noise", "prbs"] = "prbs" if cmd.signal == wire.TestSignal.PRBS else "noise"
        design = PerturbationDesign(signal, _tidy(cmd.amplitude), _tidy(cmd.bandwidth), _tidy(cmd.offset))
        return cls(_tidy(cmd.duration), _tidy(cmd.sample_rate), design, cmd.seed)

    def excitation(self, proto: Protocol) -> tuple[NDArray[np.float64], bool]:
        """The input a node applies in this test [V], and whether it had to be clipped.

        The design's sequence (`PerturbationDesign.input`) from the excitation seed
        ``split_seed(seed)[0]``, clipped to TestData.Voltage's range and rounded to its 12.5 mV
        step: what the simulated nodes apply, and what the capture rebuilds a lost sample's
        input from.

        Raises
        ------
        ValueError
            If the design cannot be generated (e.g. a bandwidth above half the rate: a node
            refuses such a test with BadParameters).
        """
        u = self.design.input(self.n_samples, self.rate_hz, split_seed(self.seed)[0])
        lo, hi = proto.limits("TestData", "voltage")
        clipped = bool(u.size and (u.min() < lo or u.max() > hi))
        return proto.on_grid("TestData", "voltage", np.clip(u, lo, hi)), clipped

    def check(self, proto: Protocol) -> None:
        """Refuse a plan the protocol cannot carry exactly.

        Raises
        ------
        ValueError
            One line: which setting and what the protocol allows.
        """
        d = self.design
        wanted = {
            "duration": self.duration_s,
            "sample_rate": self.rate_hz,
            "amplitude": d.amplitude_v,
            "bandwidth": d.bandwidth_hz,
            "offset": d.offset_v,
        }
        for name, value in wanted.items():
            lo, hi = proto.limits("TestCommand", name)
            lsb = proto.resolution("TestCommand", name)
            if not lo <= value <= hi or abs(value / lsb - round(value / lsb)) > 1e-6:
                raise ValueError(
                    f"test {name.replace('_', ' ')} {value:g} cannot be sent: the protocol carries "
                    f"{lo:g} to {hi:g} in steps of {lsb:g}"
                )
        if not 0 <= self.seed <= 4095:
            raise ValueError(f"test seed {self.seed} must be 0-4095")
        if not 0 < d.bandwidth_hz < self.rate_hz / 2:
            raise ValueError(f"test bandwidth {d.bandwidth_hz:g} Hz must be below half the rate")
        if not 10 <= self.n_samples <= 65535:
            raise ValueError(f"a test of {self.n_samples} samples is outside 10-65535")


def _tidy(v: float) -> float:
    """A decoded value without the float noise of raw x scale (``4.0000000001`` -> ``4.0``)."""
    return float(round(v, 9))


@dataclass(frozen=True)
class NodeIdentity:
    """Who a node is, from its Identity, Constants and (protocol version 2) KnownParameters frames.

    ``refused`` is None for a node the gateway tests, otherwise why it does not.
    """

    node_id: int
    serial_number: int
    constants: PhysicalConstants
    supply_v: float
    current_limit_a: float
    control_rate_hz: float
    known_ke: float | None = None
    known_kt: float | None = None
    known_j: float | None = None
    protocol_version: int = 1
    refused: str | None = None

    @property
    def actuator_id(self) -> str:
        """``EMA-<serial, 4 digits at least>``."""
        return wire.actuator_id(self.serial_number)

    @property
    def known(self) -> dict[str, float]:
        """The record's ``known`` block: the parameters the node knows (``{}`` when none)."""
        pairs = (("Ke", self.known_ke), ("Kt", self.known_kt), ("J", self.known_j))
        return {k: v for k, v in pairs if v is not None}

    @classmethod
    def from_frames(
        cls,
        node_id: int,
        ident: wire.Identity,
        const: wire.Constants,
        known: wire.KnownParameters | None = None,
        proto: Protocol | None = None,
    ) -> NodeIdentity:
        """From the decoded frames (values tidied to their protocol step), checked.

        Never raises on bad values: a node whose frames break the rules gets ``refused`` with
        the reason (see `NodeIdentity.refused`).
        """
        kt = known.known_kt if known is not None else 0.0
        j = known.known_j if known is not None else 0.0
        node = cls(
            node_id=node_id,
            serial_number=ident.serial_number,
            constants=PhysicalConstants(
                amplifier_gain=round(const.amplifier_gain, 6),
                gear_ratio=round(const.gear_ratio, 6),
                screw_lead_m=round(const.screw_lead, 9),
            ),
            supply_v=round(ident.supply_voltage, 6),
            current_limit_a=round(ident.current_limit, 6),
            control_rate_hz=round(ident.control_rate, 6),
            known_ke=round(const.known_ke, 8) if const.known_ke > 0 else None,
            known_kt=round(kt, 8) if kt > 0 else None,
            known_j=round(j, 12) if j > 0 else None,
            protocol_version=ident.protocol_version,
        )
        reason = _refusal(proto or Protocol.load(), node, [p for p in (ident, const, known) if p is not None])
        return node if reason is None else _with_refusal(node, reason)

    @classmethod
    def from_parts(
        cls, node_id: int, parts: Mapping[str, wire.Payload], proto: Protocol | None = None
    ) -> NodeIdentity | None:
        """From the newest identity frames of a node by kind (`IDENTITY_KINDS`); None until the
        node has sent all that its protocol version sends (`missing_parts`)."""
        if missing_parts(parts):
            return None
        ident, const, known = (parts.get(k) for k in IDENTITY_KINDS)
        assert isinstance(ident, wire.Identity) and isinstance(const, wire.Constants)
        if not isinstance(known, wire.KnownParameters) or ident.protocol_version < 2:
            known = None  # version 1 has no such frame: a stray one is not read
        return cls.from_frames(node_id, ident, const, known, proto)


def missing_parts(parts: Mapping[str, wire.Payload]) -> list[str]:
    """The identity frames still missing: Identity and Constants, and KnownParameters from a
    node whose Identity says protocol version 2 or later."""
    missing = [k for k in ("Identity", "Constants") if k not in parts]
    ident = parts.get("Identity")
    if isinstance(ident, wire.Identity) and ident.protocol_version >= 2 and "KnownParameters" not in parts:
        if ident.protocol_version in wire.SUPPORTED_PROTOCOL_VERSIONS:
            missing.append("KnownParameters")
    return missing


def _with_refusal(node: NodeIdentity, reason: str) -> NodeIdentity:
    return NodeIdentity(**{**node.__dict__, "refused": reason})


def _refusal(proto: Protocol, node: NodeIdentity, frames: list[wire.Payload]) -> str | None:
    """Why the gateway cannot test this node, or None."""
    n = node.node_id
    v = node.protocol_version
    if v not in wire.SUPPORTED_PROTOCOL_VERSIONS:
        versions = " and ".join(str(x) for x in wire.SUPPORTED_PROTOCOL_VERSIONS)
        return f"node {n} speaks protocol version {v}; this gateway reads versions {versions}"
    for frame in frames:
        bad = proto.out_of_range(frame)
        if bad:
            return f"the {frame.KIND} frame of node {n} is out of range: {'; '.join(bad)}"
    c = node.constants
    try:
        RecordConstants(amplifier_gain=c.amplifier_gain, gear_ratio=c.gear_ratio, screw_lead_m=c.screw_lead_m)
        RecordLimits(supply_v=node.supply_v, current_limit_a=node.current_limit_a)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        return f"node {n} reports constants a test record cannot hold: {where} {err['msg'].lower()}"
    try:
        Closure.from_known(node.known)
    except ValueError as exc:
        return f"the known parameters of node {n} cannot be used: {exc}"
    return None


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
        "started_at": started_at.astimezone(UTC).isoformat().replace("+00:00", "Z"),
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
    parse_record(record)
    return record


@dataclass(frozen=True)
class Timeouts:
    """How long a live capture waits [s].

    Parameters
    ----------
    start_s : float
        For the first frame after the command.
    gap_s : float
        Between frames mid-test (at least 20 sample periods are allowed).
    end_s : float
        For the TestEnd after the last sample.
    """

    start_s: float = 0.5
    gap_s: float = 0.25
    end_s: float = 0.5


class Capture:
    """One attempt at a test on one node, on a live bus.

    Parameters
    ----------
    proto : Protocol
        The protocol.
    node : NodeIdentity
        The node under test.
    plan : TestPlan
        The test.
    now : float
        Monotonic time of the command [s].
    started_at : datetime
        Wall time of the command (the record's ``started_at``).
    timeouts : Timeouts
        Time-outs.
    preamble : list of can.Message
        Frames to put at the head of the raw log (the node's Identity and Constants).
    """

    def __init__(
        self,
        proto: Protocol,
        node: NodeIdentity,
        plan: TestPlan,
        now: float,
        started_at: datetime,
        timeouts: Timeouts | None = None,
        preamble: list[can.Message] | None = None,
    ) -> None:
        self.node = node
        self.plan = plan
        self.started_at = started_at
        self.timeouts = timeouts or Timeouts()
        self.assembly = TestAssembly(plan, proto)
        self.frames: list[can.Message] = list(preamble or [])
        self.t_command = now
        self.t_last = now
        self.error_frames = 0

    def on_frame(self, msg: can.Message, frame: Decoded, now: float) -> None:
        """A frame of this node's test (TestData or TestEnd) arrived at ``now`` [s]."""
        self.frames.append(msg)
        self.t_last = now
        self.assembly.add(frame.payload, frame.timestamp)

    def on_malformed(self, msg: can.Message, reason: str) -> None:
        """A TestData or TestEnd frame of this node that cannot be decoded: the test is spoiled."""
        self.frames.append(msg)
        self.assembly.fail(reason, retry=True)

    def on_command_sent(self, msg: can.Message) -> None:
        """Keep the gateway's own command frame in the raw log."""
        self.frames.append(msg)

    def on_bus_error(self, what: str) -> None:
        """An error frame or a controller error while the test ran: the data cannot be trusted."""
        self.error_frames += 1
        self.assembly.fail(f"bus error during the test ({what})", retry=True)

    def poll(self, now: float) -> dict[str, Any] | Failure | None:
        """The outcome once there is one: a record, a `Failure`, or None while the test runs."""
        a = self.assembly
        if not a.finished:
            self._check_time(now)
        if a.error is not None:
            return a.error
        if a.end is None:
            return None
        try:
            return build_record(self.node, self.plan, a.signals(), self.started_at, capture=a.report())
        except (RecordError, RuntimeError) as exc:  # the node's data, not the gateway: its test only
            return Failure(f"the test cannot be written as a record: {exc}", False)

    def _check_time(self, now: float) -> None:
        check_timeouts(self.assembly, self.timeouts, self.t_command, self.t_last, now)


def check_timeouts(a: TestAssembly, t: Timeouts, t_command: float, t_last: float, now: float) -> None:
    """Fail a running test whose node is late: it never started, went silent, or never ended.

    Parameters
    ----------
    a : TestAssembly
        The test.
    t : Timeouts
        The time-outs.
    t_command, t_last, now : float
        When the command was sent, when the last frame of the test arrived, and now [s, one
        clock: the gateway's monotonic clock live, the log's timestamps offline].
    """
    if a.finished:
        return
    n = len(a.rows)
    n_plan = a.plan.n_samples
    if n == 0 and now - t_command > t.start_s:
        a.fail(f"the node did not start the test within {t.start_s:g} s", retry=True)
    elif 0 < n < n_plan and now - t_last > max(t.gap_s, 20.0 / a.plan.rate_hz):
        a.fail(f"the node went silent mid-test (nothing for {now - t_last:.2f} s after sample {n - 1})")
    elif n >= n_plan and now - t_last > t.end_s:
        a.fail(f"no TestEnd within {t.end_s:g} s of the last sample", retry=True)
