"""One test's capture on a live bus: `TestAssembly` plus what only a live bus has.

`Capture` adds what only a live bus has: time-outs (the node never starts, goes silent mid-test,
never ends), bus errors, and the raw frames of the test for a CAN log.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from typing import Any

import can

from contract.record import RecordError
from gateway.can.assembly import Failure, TestAssembly, build_record
from gateway.can.identity import NodeIdentity
from gateway.can.protocol import Decoded, Protocol
from gateway.can.testplan import TestPlan

__all__ = ["TEMPERATURE_FRESH_S", "Capture", "Timeouts", "check_timeouts"]

TEMPERATURE_FRESH_S = 3.0
"""A temperature reading older than this [s] is not taken as the temperature of a starting test."""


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
        self.temperature_during: float | None = None
        self.temperature_before: float | None = None

    @property
    def temperature_c(self) -> float | None:
        """The winding temperature [C] of the record: the node's reading as the test started (the
        first during the test), else a reading from just before it."""
        return self.temperature_during if self.temperature_during is not None else self.temperature_before

    def on_temperature(self, temperature_c: float, before: bool = False) -> None:
        """A reading of the node's winding temperature [C]; ``before``: heard before the command."""
        if before:
            self.temperature_before = temperature_c
        elif self.temperature_during is None:
            self.temperature_during = temperature_c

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
            return build_record(
                self.node,
                self.plan,
                a.signals(),
                self.started_at,
                capture=a.report(),
                temperature_c=self.temperature_c,
            )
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
