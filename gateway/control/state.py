"""The state of one actuator's live loop, as `LiveLoops` carries it from one feedback to the next."""

from __future__ import annotations

from collections import deque
from concurrent.futures import Future
from dataclasses import dataclass, field

from actuator.control.loop import ControlStep, LoopDesign
from gateway.can import NodeIdentity
from gateway.control.config import Estimate
from gateway.control.loop_test import LoopTestRun
from gateway.control.timing import DeadlineHealth, LoopTiming

__all__ = ["LoopState"]


@dataclass
class LoopState:
    """One actuator's loop."""

    ident: NodeIdentity
    state: str = "off"  # off | designing | engaging | running
    step: ControlStep | None = None
    design: LoopDesign | None = None
    design_from: str = "nameplate"
    refusing: str | None = None  # the estimate a design job is working on
    refused: str | None = None  # an estimate no design could be made from: not tried again
    design_job: Future[tuple[LoopDesign, str]] | None = None
    estimate_job: Future[Estimate | None] | None = None
    next_estimate_at: float = 0.0
    engaged_at: float = 0.0
    heard_at: float = 0.0
    k: int = 0  # samples since the loop engaged
    counter: int | None = None
    start_x: float = 0.0
    home_at_k: int = 0
    last_rx: float | None = None
    last_tx: float = 0.0
    last_missed: bool = False
    flags: tuple[bool, bool, bool] = (False, False, False)
    sent: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=16))  # (send time, A)
    timing: LoopTiming | None = None
    window: LoopTiming | None = None
    health: DeadlineHealth | None = None
    hold_x: float = 0.0  # the position demand when the loop degraded [m]
    loop_test: LoopTestRun | None = None  # a closed-loop identification test in progress
    degraded_at: float = 0.0  # reception time of the feedback it degraded at [s]

    @property
    def name(self) -> str:
        return self.ident.actuator_id

    @property
    def dt(self) -> float:
        return 1.0 / self.ident.control_rate_hz

    def skipped(self, counter: int) -> int:
        """Samples missing before the feedback with this counter (0 when they are consecutive).

        The counter is the index of the sample on the drive's clock: it jumps over frames lost and
        over samples the drive took with no feedback (its watchdog turned it off). Frames that
        come late but all together after a stall are consecutive: the observers take them as
        they are.
        """
        assert self.counter is not None
        return (counter - self.counter - 1) % 256

    def acting(self, rx: float) -> float:
        """The demand the drive latched at the sample of a feedback received at ``rx`` [A]: the
        last one sent before it.

        A demand that left after the feedback of the next sample came too late for that sample;
        the one before it acted once more. Telling the observers so keeps a late demand from
        looking like a current-sensor fault.
        """
        if not self.sent:
            return 0.0
        acting = self.sent[0][1]  # nothing older is known: the oldest is the best guess
        for tx, u in self.sent:
            if tx >= rx:
                break
            acting = u
        return acting
