"""From a node's test-data stream to an ``ema.test/1`` record, with integrity checks.

`TestAssembly` checks one test's frames as they come: the sequence counter must advance by one
per sample (a gap is a lost frame, a repeat with other values a corrupt one), the node's TestEnd
must report a complete test with as many samples as were received and as the plan asked for.
An exact copy of the previous frame is dropped and counted: CAN itself can deliver a frame twice
(a transmitter that sees an error in the last bit of the end-of-frame sends it again, while the
receivers already took it), and the copy carries nothing new. Anything else that breaks the
stream makes the whole test a `Failure` with its reason: a record never has holes.

`Capture` adds what only a live bus has: time-outs (the node never starts, goes silent mid-test,
never ends), bus errors, and the raw frames of the test for a CAN log.
"""

from __future__ import annotations

import uuid
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, Literal

import can
import numpy as np

from actuator.params import Constants as PhysicalConstants
from actuator.perturbation import PerturbationDesign
from ema.record import SCHEMA, RecordError, parse_record
from gateway import protocol as wire
from gateway.protocol import Decoded, Protocol

__all__ = ["Capture", "Failure", "NodeIdentity", "TestAssembly", "TestPlan", "Timeouts", "build_record"]

_RESULT_REASON = {
    wire.TestResult.ABORTED: ("the node aborted the test", True),
    wire.TestResult.DRIVE_FAULT: ("the drive reported a fault during the test", True),
    wire.TestResult.BUSY: ("the node was busy (not at rest) and refused the test", True),
    wire.TestResult.BAD_PARAMETERS: ("the node refused the test parameters", False),
}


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
    """Who a node is, from its Identity and Constants frames."""

    node_id: int
    serial_number: int
    constants: PhysicalConstants
    supply_v: float
    current_limit_a: float
    control_rate_hz: float
    known_ke: float | None = None

    @property
    def actuator_id(self) -> str:
        """``EMA-<serial, 4 digits at least>``."""
        return wire.actuator_id(self.serial_number)

    @classmethod
    def from_frames(cls, node_id: int, ident: wire.Identity, const: wire.Constants) -> NodeIdentity:
        """From the two decoded frames (values tidied to their protocol step)."""
        return cls(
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
        )


class TestAssembly:
    """The frames of one test, checked as they arrive.

    Parameters
    ----------
    plan : TestPlan
        What was asked for (the sample count to expect).
    proto : Protocol
        The protocol (for the signals' resolutions).
    """

    __test__ = False

    def __init__(self, plan: TestPlan, proto: Protocol) -> None:
        self.plan = plan
        self.proto = proto
        self.rows: list[tuple[float, float, float, float]] = []
        self.duplicates = 0
        self.end: wire.TestEnd | None = None
        self.error: Failure | None = None
        self._last: wire.TestData | None = None

    @property
    def finished(self) -> bool:
        """A TestEnd arrived, or the stream is already broken."""
        return self.end is not None or self.error is not None

    def add(self, payload: wire.Payload) -> None:
        """Take a TestData or TestEnd payload of this node (others are ignored)."""
        if self.finished:
            return
        if isinstance(payload, wire.TestData):
            self._data(payload)
        elif isinstance(payload, wire.TestEnd):
            self._end(payload)

    def fail(self, reason: str, retry: bool = True) -> None:
        """Break the stream from outside (time-out, bus error)."""
        if self.error is None and self.end is None:
            self.error = Failure(reason, retry)

    def _data(self, d: wire.TestData) -> None:
        n = len(self.rows)
        expected = n % 256
        if d.sequence == expected and n < self.plan.n_samples:
            self.rows.append((d.voltage, d.current, d.speed, d.position))
            self._last = d
        elif n and d.sequence == (expected - 1) % 256 and d == self._last:
            self.duplicates += 1
        elif n and d.sequence == (expected - 1) % 256:
            self.error = Failure(f"sample {n - 1} arrived twice with different values", True)
        elif n >= self.plan.n_samples:
            self.error = Failure(f"more than the {self.plan.n_samples} samples asked for arrived", True)
        else:
            missing = (d.sequence - expected) % 256
            self.error = Failure(
                f"{missing} frame(s) missing or out of order at sample {n} "
                f"(sequence {d.sequence}, expected {expected})",
                True,
            )

    def _end(self, e: wire.TestEnd) -> None:
        try:
            result = wire.TestResult(e.result)
        except ValueError:
            self.error = Failure(f"the node ended the test with unknown result code {e.result}", True)
            return
        if result != wire.TestResult.COMPLETE:
            reason, retry = _RESULT_REASON[result]
            self.error = Failure(f"{reason} after {e.samples} samples", retry)
        elif e.samples != len(self.rows):
            self.error = Failure(f"the node sent {e.samples} samples but {len(self.rows)} arrived", True)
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

    def signals(self) -> dict[str, list[float]]:
        """The complete test's signals ``u, i, w`` and (unless clipped) absolute ``x``.

        Raises
        ------
        RuntimeError
            If the test is not complete and intact (check `error` first).
        """
        if self.end is None or self.error is not None:
            raise RuntimeError("the test is not complete")
        a = np.asarray(self.rows, dtype=float).reshape(-1, 4)
        grid = self.proto.on_grid
        out = {
            "u": grid("TestData", "voltage", a[:, 0]).tolist(),
            "i": grid("TestData", "current", a[:, 1]).tolist(),
            "w": grid("TestData", "speed", a[:, 2]).tolist(),
        }
        if not self.end.clipped & wire.CLIPPED_X:
            out["x"] = grid("TestData", "position", self.end.start_position + a[:, 3]).tolist()
        return out


def build_record(
    node: NodeIdentity,
    plan: TestPlan,
    signals: dict[str, list[float]],
    started_at: datetime,
    test_uid: str | None = None,
) -> dict[str, Any]:
    """An ``ema.test/1`` record of a captured test (validated against the contract).

    Parameters
    ----------
    node : NodeIdentity
        The actuator: id, constants, drive limits, known Ke.
    plan : TestPlan
        The test (rate and excitation).
    signals : dict
        ``u, i, w`` and optionally ``x``, equal lengths [V, A, rad/s, m].
    started_at : datetime
        When the test started (UTC).
    test_uid : str, optional
        The idempotency key (default: a new random UUID).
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
        "signals": signals,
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
    if node.known_ke is not None:
        record["known"] = {"Ke": node.known_ke}
    try:
        parse_record(record)
    except RecordError as exc:  # a bug here, not in the data: say so plainly
        raise RuntimeError(f"the gateway built an invalid record: {exc}") from None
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
        self.assembly.add(frame.payload)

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
        return build_record(self.node, self.plan, a.signals(), self.started_at)

    def _check_time(self, now: float) -> None:
        a, t = self.assembly, self.timeouts
        n = len(a.rows)
        if n == 0 and now - self.t_command > t.start_s:
            a.fail(f"the node did not start the test within {t.start_s:g} s", retry=True)
        elif 0 < n < self.plan.n_samples and now - self.t_last > max(t.gap_s, 20.0 / self.plan.rate_hz):
            a.fail(
                f"the node went silent mid-test (nothing for {now - self.t_last:.2f} s after sample {n - 1})"
            )
        elif n >= self.plan.n_samples and now - self.t_last > t.end_s:
            a.fail(f"no TestEnd within {t.end_s:g} s of the last sample", retry=True)
