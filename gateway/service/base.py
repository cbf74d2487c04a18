"""What every part of the gateway service shares: its state, and how it puts a frame on the bus.

`GatewayService` (``gateway.service.service``) is made of `Discovery` (the nodes and their
identities, ``discovery``) and `TestRuns` (the perturbation tests, ``test_runs``) over this base;
its jobs at the backend are a `BackendLink` (``backend_link``).
"""

from __future__ import annotations

import logging
import random
from collections.abc import Callable
from typing import Any

import can

from gateway.can import protocol as wire
from gateway.can.protocol import Protocol as Wire
from gateway.clock import Clock
from gateway.control import LiveLoops
from gateway.jobs import InlineJobs, Jobs
from gateway.service.backend_link import BackendLink
from gateway.service.loop_schedule import LoopScheduler
from gateway.service.spool import Spool
from gateway.service.state import NodeState, ServiceConfig
from gateway.service.uploader import Backend

__all__ = ["ServiceBase"]

log = logging.getLogger("gateway")


class ServiceBase:
    """The state of a gateway service on one bus; parameters as `GatewayService`."""

    def __init__(
        self,
        proto: Wire,
        send: Callable[[can.Message], None],
        clock: Clock,
        spool: Spool,
        backend: Backend | None = None,
        config: ServiceConfig | None = None,
        jobs: Jobs | None = None,
        rng: random.Random | None = None,
        loops: LiveLoops | None = None,
    ) -> None:
        self.proto = proto
        self._send = send
        self.clock = clock
        self.spool = spool
        self.backend = backend
        self.config = config or ServiceConfig()
        self.config.plan.check(proto)
        self.jobs: Jobs = jobs or InlineJobs()
        self.rng = rng or random.Random()
        self.loops = loops
        self.link = BackendLink(
            backend,
            spool,
            clock,
            self.rng,
            self.jobs,
            self.config.request_poll_s,
            loops is not None,
            closed_loop=loops.selects if loops is not None else None,
        )
        self.loop_tests = (
            LoopScheduler(
                self.config.loop_tests, loops, spool, clock, self.rng, self._loop_spooled, self.link.release
            )
            if loops is not None
            else None
        )
        self._feedback_ids = {proto.message("Feedback", n).frame_id: n for n in range(wire.MAX_NODES)}
        self.nodes: dict[int, NodeState] = {}
        self.once = False
        self.records: list[dict[str, Any]] = []  # captured this run (for callers and tests)
        self.attempt_failures: list[tuple[str, str]] = []  # (actuator_id, reason) of failed attempts
        self._hb_counter = 0
        self._next_housekeeping = -1e300
        self._next_hb = 0.0
        self._next_identify = 0.0
        self._send_warned_at = -1e300

    def _emit(self, payload: wire.Payload, node: int | None) -> can.Message:
        """Encode and send; raises ``can.CanError`` if the bus refuses the frame."""
        msg = self.proto.encode(payload, node, timestamp=self.clock.utcnow().timestamp())
        self._send(msg)
        return msg

    def _try_emit(self, payload: wire.Payload, node: int | None) -> None:
        """Send a frame that may be lost (heartbeats, aborts): a refusal is logged, once a while.

        On a bus with no other node nothing acknowledges a frame and the controller's queue
        fills; the gateway must keep listening rather than stop.
        """
        try:
            self._emit(payload, node)
        except can.CanError as exc:
            now = self.clock.monotonic()
            if now >= self._send_warned_at + 60.0:
                self._send_warned_at = now
                log.warning("cannot send on the bus (%s); is anything else on it?", exc)

    def _loop_spooled(self) -> None:
        self.link.spooled()
        self.link.kick_drain()
