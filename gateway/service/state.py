"""What the gateway service is told (`ServiceConfig`) and what it knows of each node (`NodeState`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from gateway.can import Capture, NodeIdentity, TestPlan, Timeouts
from gateway.can import protocol as wire
from gateway.service.loop_schedule import LoopSchedule

__all__ = ["NodeState", "ServiceConfig"]


@dataclass(frozen=True)
class ServiceConfig:
    """How the gateway behaves.

    Parameters
    ----------
    plan : TestPlan
        The perturbation test (its seed is drawn anew for every test).
    test_every_s : float or None
        Interval of scheduled tests per actuator [s]; None: only tests the backend asks for.
    first_test_after_s : float
        Delay from discovery to an actuator's first scheduled test [s].
    max_parallel : int
        Tests running at once on the bus. One 1 kHz test is about 1000 frames/s, an eighth of a
        1 Mbit/s bus: keep this at 4 or less on a real bus.
    max_attempts : int
        Attempts per test before it is recorded as failed.
    retry_after_s : float
        Wait between attempts [s] (the node must also be at rest again).
    silent_after_s : float
        A node without a heartbeat for this long is silent [s].
    identify_every_s : float
        Period of the identify requests [s] (so that a logger on the bus catches the identities).
    request_poll_s : float
        Period of polling the backend for test requests [s].
    timeouts : Timeouts
        Capture time-outs.
    can_log_dir : Path or None
        Save each test's raw frames here (None: do not).
    can_log_format : {"blf", "asc"}
        Format of those logs.
    rerun : str or None
        The ``--rerun`` mode, kept for the live control loop's Rerun view (not used by the tests).
    loop_tests : LoopSchedule
        The closed-loop identification tests of the actuators under live control
        (`gateway.loop_schedule`; none by default).
    """

    plan: TestPlan = field(default_factory=TestPlan)
    test_every_s: float | None = 24 * 3600.0
    first_test_after_s: float = 0.0
    max_parallel: int = 4
    max_attempts: int = 3
    retry_after_s: float = 1.0
    silent_after_s: float = 1.0
    identify_every_s: float = 10.0
    request_poll_s: float = 5.0
    timeouts: Timeouts = field(default_factory=Timeouts)
    can_log_dir: Path | None = None
    can_log_format: str = "blf"
    rerun: str | None = None
    loop_tests: LoopSchedule = field(default_factory=LoopSchedule)


@dataclass
class NodeState:
    """What the gateway knows of one node id."""

    node_id: int
    identity: NodeIdentity | None = None
    heartbeat: wire.Heartbeat | None = None
    heard_at: float = -1e300
    silent: bool = False
    ident_frames: dict[str, tuple[Any, can.Message]] = field(default_factory=dict)
    capture: Capture | None = None
    attempts: int = 0
    not_before: float = 0.0
    ended_at: float = -1e300
    due_at: float | None = None
    requests: list[int] = field(default_factory=list)
    loop_requests: list[int] = field(default_factory=list)  # claimed closed-loop requests, for the loops
    registry: str = "unchecked"  # unchecked | checking | known | new | mismatch
    registry_after: float = 0.0
    last_failure: str = ""
    tests_done: int = 0
    failures: int = 0
    handed_over: bool = False  # its loop let go of it for a test that has not started yet
    malformed: set[str] = field(default_factory=set)  # kinds of frames already reported malformed
    temperature: tuple[float, float] | None = None  # (winding temperature [C], when heard [s])
    temperature_frame: can.Message | None = None  # its frame, for a saved test's raw log

    @property
    def name(self) -> str:
        """``EMA-0003 (node 3)`` or ``node 3``."""
        return (
            f"{self.identity.actuator_id} (node {self.node_id})" if self.identity else f"node {self.node_id}"
        )
