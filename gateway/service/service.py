"""The gateway service: discovery, scheduling, capture, spooling and the backend's test requests.

`GatewayService.tick` is called by a run loop (`gateway.runtime`) with the frames that arrived
since the last call; it never blocks. Everything that talks to the backend runs as a job on a
`Jobs` executor: a worker thread on a live bus (an upload being analysed must not stall the CAN
reading), inline in simulated time (tests are deterministic).

What it does, in the order a node meets it:

1. **Discovery.** Nodes announce themselves with heartbeats; a node heard without its identity
   is asked for it (GatewayHeartbeat.IdentifyRequest). With Identity and Constants (and
   KnownParameters from protocol version 2) it is *found*; a node with no heartbeat for
   ``silent_after_s`` is *silent* until it is heard again. A node whose identity breaks the
   protocol's rules (an unsupported version, a constant out of range: `NodeIdentity.refused`)
   is found but *refused*: said once in the log and in ``failures.jsonl``, never tested,
   registered or controlled; a test the backend asks of it fails with that reason. One node's
   bad frames cost that node only: nothing a node sends can stop the tick.
2. **Registry.** A found actuator is looked up at the backend; an unknown one is registered
   (``POST /actuators``, or by its first upload when the key may only register that way). An
   actuator already registered is never changed: constants that disagree are reported.
3. **Tests.** Per actuator on a schedule (``test_every_s``) and on request from the backend
   (polled: ``GET /test-requests?state=pending``, claimed, answered after the upload); a test
   starts only when the node is off and at rest and fewer than ``max_parallel`` run. A failed
   attempt is retried (``max_attempts``); a test that still fails is recorded with its reason in
   the spool's ``failures.jsonl``, and a request it answered is completed as failed. A request
   of kind ``loop`` (a closed-loop identification test) is claimed too (`gateway.service.backend_link`)
   and run on the live loop by its scheduler (`gateway.service.loop_schedule`), which answers it.
4. **Store and forward.** A record goes to the spool first, then up (`gateway.service.uploader`).
"""

from __future__ import annotations

import logging
from collections.abc import Iterable

import can

from gateway.can import protocol as wire
from gateway.control import LiveLoops
from gateway.service.discovery import Discovery
from gateway.service.live_report import LiveLoopReporter
from gateway.service.state import NodeState
from gateway.service.test_runs import TestRuns
from gateway.service.uploader import DrainReport, Uploader

__all__ = ["GatewayService"]

log = logging.getLogger("gateway")


HOUSEKEEPING_S = 0.002  # [s] period of everything in a tick but the frames


class GatewayService(Discovery, TestRuns):
    """The gateway's logic on one bus.

    Parameters
    ----------
    proto : Protocol
        The CAN protocol.
    send : callable
        Puts a frame on the bus (raises ``can.CanError`` on failure).
    clock : Clock
        Monotonic time for time-outs and schedules, UTC time for records.
    spool : Spool
        Store-and-forward directory.
    backend : Backend or None
        The backend (None: spool only).
    config : ServiceConfig
        Behaviour.
    jobs : Jobs
        Executor for backend calls.
    rng : random.Random, optional
        Test seeds, test uids and upload jitter (seed it for reproducible runs).
    loops : LiveLoops, optional
        The live position loops (``ema gateway --closed-loop``): they get the Feedback frames,
        and hand a node over for its perturbation tests.
    """

    # --- the loop -----------------------------------------------------------------------------

    def tick(self, frames: Iterable[can.Message] = ()) -> None:
        """Take the frames that arrived, then do whatever is due now.

        Frames are handled at once (a Feedback frame is answered within this call); the rest,
        which walks every node, runs at most every `HOUSEKEEPING_S`: at 1 kHz with live loops
        the gateway ticks several times a millisecond.
        """
        now = self.clock.monotonic()
        batch = list(frames)
        # After a stall several Feedback frames of a node arrive at once: only the newest is
        # worth a demand (the node has sampled again since the others)
        newest = {}
        if self.loops is not None:
            for n, msg in enumerate(batch):
                node = self._feedback_ids.get(msg.arbitration_id)
                if node is not None:
                    newest[node] = n
        for n, msg in enumerate(batch):
            self._frame(msg, now, newest.get(msg.arbitration_id & 0xF, n) == n)
        if now < self._next_housekeeping:
            return
        self._next_housekeeping = now + HOUSEKEEPING_S
        self._gateway_heartbeat(now)
        self._notice_silence(now)
        self._finish_captures(now)
        self.link.collect(self.nodes)
        self._start_tests(now)
        if self.loops is not None:
            self._supervise_loops(self.loops, now)
            self.loops.tick(now)
        self.link.tick(now, self.nodes, self.once, self._live_ids if self.loops is not None else None)

    @property
    def busy(self) -> bool:
        """A test is running or a backend job is in flight."""
        return (
            any(s.capture for s in self.nodes.values())
            or self.link.busy
            or (self.loops is not None and self.loops.active)
        )

    def start_once(self) -> None:
        """Test every actuator found so far once, now (``ema gateway --once``)."""
        self.once = True
        for st in self.nodes.values():
            if st.identity is not None and not st.silent:
                st.due_at = self.clock.monotonic()

    @property
    def once_done(self) -> bool:
        """In once mode: every actuator's test has its outcome and no job is in flight."""
        pending = any(s.due_at is not None or s.capture or s.requests for s in self.nodes.values())
        return self.once and not pending and not self.link.asking

    def on_bus_error(self, what: str) -> None:
        """A controller error or an error frame: every running test is spoiled."""
        for st in self.nodes.values():
            if st.capture is not None:
                st.capture.on_bus_error(what)

    # --- frames -------------------------------------------------------------------------------

    def _frame(self, msg: can.Message, now: float, newest: bool = True) -> None:
        if msg.is_error_frame:
            self.on_bus_error("error frame")
            return
        try:
            d = self.proto.decode(msg)
        except wire.FrameError as exc:
            self._malformed(msg, exc)
            return
        if d is None or d.node is None:
            return
        st = self.nodes.setdefault(d.node, NodeState(d.node))
        p = d.payload
        if isinstance(p, wire.Heartbeat):
            self._heard(st, p, now)
        elif isinstance(p, wire.Identity | wire.Constants | wire.KnownParameters):
            self._identity_frame(st, p, msg, now)
        elif isinstance(p, wire.Feedback):
            if self.loops is not None:
                self.loops.on_feedback(d.node, p, msg, now, answer=newest)
        elif isinstance(p, wire.TestData | wire.TestEnd) and st.capture is not None:
            st.capture.on_frame(msg, d, now)
        elif isinstance(p, wire.Temperature):
            self._temperature(st, p, now, msg)

    def _supervise_loops(self, loops: LiveLoops, now: float) -> None:
        """Engage the closed loop of every free node it selects; let go of silent ones."""
        usable = [st.identity for st in self.nodes.values() if st.identity is not None]
        loops.check_selection([ident for ident in usable if ident.refused is None], now)
        for st in self.nodes.values():
            if st.identity is None or st.identity.refused is not None or not loops.selects(st.identity):
                continue
            if loops.holds(st.node_id):
                if st.silent:
                    loops.release(st.node_id, "the node went silent")
            elif self._idle(st) and not self._test_wanted(st, now):
                loops.engage(st.identity, now)
        if self.loop_tests is not None:
            for st in self.nodes.values():  # closed-loop requests the link claimed: to the scheduler
                if st.loop_requests and st.identity is not None:
                    for rid in st.loop_requests:
                        self.loop_tests.request(st.identity, rid, now)
                    st.loop_requests = []
            free = [
                st.identity
                for st in self.nodes.values()
                if st.identity is not None and not st.silent and not self._test_wanted(st, now)
            ]
            self.loop_tests.tick(free, now)

    # --- backend ------------------------------------------------------------------------------

    @property
    def uploader(self) -> Uploader | None:
        """The spool's upload (None without a backend)."""
        return self.link.uploader

    @property
    def live_report(self) -> LiveLoopReporter | None:
        """The report of the closed-loop actuators (None without live loops or a backend)."""
        return self.link.live_report

    @property
    def last_drain(self) -> DrainReport | None:
        """The report of the last upload pass."""
        return self.link.last_drain

    @property
    def uploaded(self) -> list[str]:
        """The test_uids the backend confirmed this run."""
        return self.link.uploaded

    def drain_now(self) -> DrainReport | None:
        """One upload pass now, ignoring the backoff, in the caller's thread (the end of ``--once``)."""
        return self.link.drain_now(self.nodes)

    def _live_ids(self) -> Iterable[str]:
        loops = self.loops
        assert loops is not None
        found = [st.identity for st in self.nodes.values() if st.identity is not None]
        return (i.actuator_id for i in found if i.refused is None and loops.selects(i))
