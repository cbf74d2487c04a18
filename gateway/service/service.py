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
   the spool's ``failures.jsonl``, and a request it answered is completed as failed.
4. **Store and forward.** A record goes to the spool first, then up (`gateway.service.uploader`).
"""

from __future__ import annotations

import logging
import random
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from dataclasses import replace
from functools import partial
from typing import Any

import can

from gateway.can import Capture, Failure, NodeIdentity
from gateway.can import protocol as wire
from gateway.can.canlog import write_can_log
from gateway.can.capture import TEMPERATURE_FRESH_S
from gateway.can.protocol import Protocol as Wire
from gateway.clock import Clock
from gateway.control import LiveLoops
from gateway.jobs import InlineJobs, Jobs
from gateway.service.live_report import LiveLoopReporter
from gateway.service.loop_schedule import LoopScheduler
from gateway.service.registry import check_registry, registry_result
from gateway.service.spool import Spool
from gateway.service.state import NodeState, ServiceConfig
from gateway.service.uploader import Backend, BackendUnavailableError, DrainReport, Uploader, problem_detail

__all__ = ["GatewayService"]

log = logging.getLogger("gateway")


HOUSEKEEPING_S = 0.002  # [s] period of everything in a tick but the frames


class GatewayService:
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
        self.uploader = Uploader(spool, backend, clock, self.rng) if backend else None
        self.loops = loops
        self.loop_tests = (
            LoopScheduler(self.config.loop_tests, loops, spool, clock, self.rng, self._loop_spooled)
            if loops is not None
            else None
        )
        self.live_report = LiveLoopReporter(backend, self.jobs) if loops is not None and backend else None
        self._feedback_ids = {proto.message("Feedback", n).frame_id: n for n in range(wire.MAX_NODES)}
        self.nodes: dict[int, NodeState] = {}
        self.once = False
        self.records: list[dict[str, Any]] = []  # captured this run (for callers and tests)
        self.last_drain: DrainReport | None = None
        self.uploaded: list[str] = []  # test_uids the backend confirmed this run
        self.attempt_failures: list[tuple[str, str]] = []  # (actuator_id, reason) of failed attempts
        self._drain: Future[DrainReport] | None = None
        self._poll: Future[list[dict[str, Any]]] | None = None
        self._claims: dict[int, tuple[Future[Any], str]] = {}
        self._registry_jobs: dict[int, Future[str]] = {}
        self._hb_counter = 0
        self._next_housekeeping = -1e300
        self._next_hb = 0.0
        self._next_identify = 0.0
        self._next_poll = 0.0
        self._claimed: set[int] = set()
        self._send_warned_at = -1e300
        # What the spool holds, without listing the directory every tick: the count the last
        # upload pass left plus what was put since it started (an overestimate is harmless).
        self._puts = 0
        self._puts_at_drain = 0
        self._waiting = len(spool)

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
        self._collect_jobs()
        self._start_tests(now)
        if self.loops is not None:
            self._supervise_loops(self.loops, now)
            self.loops.tick(now)
        self._backend_jobs(now)

    @property
    def busy(self) -> bool:
        """A test is running or a backend job is in flight."""
        return (
            any(s.capture for s in self.nodes.values())
            or bool(self._drain or self._poll or self._claims or self._registry_jobs)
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
        return self.once and not pending and not (self._poll or self._claims or self._registry_jobs)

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

    def _malformed(self, msg: can.Message, exc: wire.FrameError) -> None:
        """A frame with a protocol id that cannot be decoded: it spoils what needs it, only that.

        A TestData or TestEnd frame of a node under test spoils its test (retried); any other
        (a heartbeat, an identity frame, feedback) is dropped and said once per node and kind
        until that kind decodes again: the node's next good frame of that kind takes its place.
        """
        if exc.node is None or exc.kind is None:
            log.debug("dropped a malformed broadcast frame: %s", exc)
            return
        st = self.nodes.setdefault(exc.node, NodeState(exc.node))
        if exc.kind in ("TestData", "TestEnd"):
            if st.capture is not None:
                st.capture.on_malformed(msg, str(exc))
            return
        if exc.kind not in st.malformed:
            st.malformed.add(exc.kind)
            log.warning("%s: %s; dropped", st.name, exc)

    def _heard(self, st: NodeState, hb: wire.Heartbeat, now: float) -> None:
        st.malformed.discard("Heartbeat")
        st.heartbeat = hb
        st.heard_at = now
        if st.silent:
            st.silent = False
            log.info("%s is back on the bus", st.name)
        if st.identity is None and now >= self._next_identify:
            self._identify(now)

    def _identity_frame(
        self,
        st: NodeState,
        p: wire.Identity | wire.Constants | wire.KnownParameters,
        msg: can.Message,
        now: float,
    ) -> None:
        st.malformed.discard(p.KIND)
        st.ident_frames[p.KIND] = (p, msg)
        parts = {kind: frame for kind, (frame, _) in st.ident_frames.items()}
        ident = NodeIdentity.from_parts(st.node_id, parts, self.proto)
        if ident is None or ident == st.identity:
            return
        if st.identity is not None and ident.actuator_id != st.identity.actuator_id:
            log.warning(
                "node %d now reports %s (was %s)", st.node_id, ident.actuator_id, st.identity.actuator_id
            )
        st.identity = ident
        st.registry = "unchecked"
        st.heard_at = max(st.heard_at, now)
        if ident.refused is not None:
            self._refuse(st, ident.refused)
            return
        c = ident.constants
        log.info(
            "found %s: Ag %g, N %g, lead %g mm; supply %g V, current limit %g A%s",
            st.name,
            c.amplifier_gain,
            c.gear_ratio,
            1e3 * c.screw_lead_m,
            ident.supply_v,
            ident.current_limit_a,
            "".join(f", known {k} {v:g}" for k, v in ident.known.items()),
        )
        if self.config.test_every_s is not None and not self.once:
            st.due_at = now + self.config.first_test_after_s

    def _refuse(self, st: NodeState, reason: str) -> None:
        """A node the gateway will not test: say so once (log and ``failures.jsonl``)."""
        st.due_at = st.due_at if self.once else None
        log.error("%s is not tested: %s", st.name, reason)
        if self.loops is not None and self.loops.holds(st.node_id):
            self.loops.release(st.node_id, "its identity breaks the protocol's rules")
        assert st.identity is not None
        entry = {
            "actuator_id": st.identity.actuator_id,
            "node_id": st.node_id,
            "at": self.clock.utcnow().isoformat(),
            "attempts": 0,
            "reason": reason,
            "requests": [],
        }
        try:
            self.spool.record_failure(entry)
        except OSError as exc:
            log.error("cannot write to the spool %s: %s", self.spool.dir, exc)
        st.failures += 1

    def _identify(self, now: float) -> None:
        self._try_emit(wire.GatewayHeartbeat(self._hb_counter, identify_request=1), None)
        self._hb_counter = (self._hb_counter + 1) % 256
        self._next_identify = now + min(1.0, self.config.identify_every_s)

    def _gateway_heartbeat(self, now: float) -> None:
        if now < self._next_hb:
            return
        identify = now >= self._next_identify
        self._try_emit(wire.GatewayHeartbeat(self._hb_counter, identify_request=int(identify)), None)
        self._hb_counter = (self._hb_counter + 1) % 256
        self._next_hb = now + 0.1
        if identify:
            self._next_identify = now + self.config.identify_every_s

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

    def _notice_silence(self, now: float) -> None:
        for st in self.nodes.values():
            if not st.silent and st.heartbeat is not None and now - st.heard_at > self.config.silent_after_s:
                st.silent = True
                log.warning("%s is silent: no heartbeat for %.1f s", st.name, now - st.heard_at)
                waiting = st.attempts > 0 or st.requests or (self.once and st.due_at is not None)
                if st.capture is None and st.identity is not None and waiting:
                    reason = st.last_failure or "the node went silent before its test"
                    self._give_up(st, Failure(f"{reason}; then the node went silent", False), now)

    # --- tests --------------------------------------------------------------------------------

    def _idle(self, st: NodeState) -> bool:
        hb = st.heartbeat
        return (
            hb is not None
            and not st.silent
            and st.capture is None
            and st.heard_at > st.ended_at  # a heartbeat from after the last test
            and hb.mode == wire.NodeMode.OFF
            and bool(hb.at_rest)
        )

    def _test_wanted(self, st: NodeState, now: float) -> bool:
        wanted = bool(st.requests) or (st.due_at is not None and now >= st.due_at)
        return st.identity is not None and wanted and now >= st.not_before

    def _start_tests(self, now: float) -> None:
        for st in self.nodes.values():
            if st.handed_over and not self._test_wanted(st, now):
                st.handed_over = False
        # a node a loop handed over holds its slot until its test starts
        running = sum(1 for s in self.nodes.values() if s.capture is not None or s.handed_over)
        for st in sorted(self.nodes.values(), key=lambda s: s.node_id):
            if not self._test_wanted(st, now):
                continue
            assert st.identity is not None
            if st.identity.refused is not None:
                # said and recorded when it was found; a request still gets its answer
                if st.requests:
                    self._give_up(st, Failure(st.identity.refused, False), now)
                st.due_at = None
                continue
            if not st.handed_over:
                if running >= self.config.max_parallel:
                    continue
                if self.loops is not None and self.loops.holds(st.node_id):
                    # the loop hands the node over; the test starts once it is at rest
                    self.loops.release(st.node_id, "a perturbation test is due")
                    st.handed_over = True
                    running += 1
                    continue
            if not self._idle(st):
                continue
            running += not st.handed_over
            st.handed_over = False
            self._start(st, now)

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
            free = [
                st.identity
                for st in self.nodes.values()
                if st.identity is not None and not st.silent and not self._test_wanted(st, now)
            ]
            self.loop_tests.tick(free, now)

    def _loop_spooled(self) -> None:
        self._puts += 1
        self._kick_drain()

    def _temperature(self, st: NodeState, p: wire.Temperature, now: float, msg: can.Message) -> None:
        """A node's winding temperature: kept for its next test's record (``temperature_c``)."""
        if p.sensor == wire.TemperatureSensor.NONE or self.proto.out_of_range(p):
            st.temperature, st.temperature_frame = None, None
            return
        st.temperature, st.temperature_frame = (round(p.winding, 1), now), msg
        if st.capture is not None:
            if st.capture.temperature_during is None:
                st.capture.frames.append(msg)  # the raw log then gives the same record
            st.capture.on_temperature(st.temperature[0])

    def _start(self, st: NodeState, now: float) -> None:
        assert st.identity is not None
        plan = replace(self.config.plan, seed=self.rng.randrange(4096))
        preamble = [m for _, m in st.ident_frames.values()]
        cap = Capture(self.proto, st.identity, plan, now, self.clock.utcnow(), self.config.timeouts, preamble)
        # The node sends its temperature as the test starts, which the capture takes; a reading
        # from the last few seconds stands in when none comes.
        if st.temperature is not None and now - st.temperature[1] <= TEMPERATURE_FRESH_S:
            cap.on_temperature(st.temperature[0], before=True)
            if st.temperature_frame is not None:
                cap.frames.append(st.temperature_frame)
        st.attempts += 1
        st.capture = cap
        why = "once" if self.once else "scheduled"
        if st.requests:
            why = f"requested ({', '.join(f'request {r}' for r in st.requests)})"
        log.info(
            "testing %s: %g s of %s at %g Hz, %s, attempt %d of %d",
            st.name,
            plan.duration_s,
            plan.design.signal,
            plan.rate_hz,
            why,
            st.attempts,
            self.config.max_attempts,
        )
        try:
            cap.on_command_sent(self._emit(plan.command(), st.node_id))
        except can.CanError as exc:
            cap.on_bus_error(f"cannot send the test command: {exc}")

    def _finish_captures(self, now: float) -> None:
        for st in self.nodes.values():
            cap = st.capture
            if cap is None:
                continue
            try:
                outcome = cap.poll(now)
            except Exception as exc:  # a bug met on this node's data: it costs this test only
                log.exception("capture of %s failed unexpectedly", st.name)
                outcome = Failure(f"the capture failed: {type(exc).__name__}: {exc}", False)
            if outcome is None:
                continue
            st.capture = None
            st.ended_at = now
            self._save_can_log(st, cap, outcome)
            if isinstance(outcome, Failure):
                self._failed(st, cap, outcome, now)
            else:
                self._captured(st, cap, outcome, now)

    def _captured(self, st: NodeState, cap: Capture, record: dict[str, Any], now: float) -> None:
        # build_record drew a random uuid4: never from the seeded rng, or two runs with one
        # seed would reuse uids for different records (the backend would refuse them, 409)
        try:
            self.spool.put_test(record)
            self._puts += 1
            for rid in st.requests:
                self.spool.put_completion(
                    rid, True, record["test_uid"], f"test {record['test_uid']} captured"
                )
                self._puts += 1
        except OSError as exc:
            self._give_up(st, Failure(f"cannot write the record to the spool: {exc}", False), now)
            return
        self.records.append(record)
        a = cap.assembly
        dup = f", {a.duplicates} repeated frame(s) dropped" if a.duplicates else ""
        lost = (
            f", {a.lost} TestData frame(s) lost ({100 * a.lost / cap.plan.n_samples:.3g} %): "
            f"{a.lost} sample(s) of i, w, x are null, u is from the plan"
            if a.lost
            else ", no frame lost"
        )
        log.info(
            "captured test %s of %s: %d samples%s%s; spooled",
            record["test_uid"],
            st.name,
            cap.plan.n_samples,
            lost,
            dup,
        )
        self._test_over(st, now)
        st.tests_done += 1

    def _failed(self, st: NodeState, cap: Capture, failure: Failure, now: float) -> None:
        if st.heartbeat is not None and st.heartbeat.mode == wire.NodeMode.TESTING:
            # the stream is spoiled: stop the node rather than let it run to the end
            self._try_emit(wire.TestCommand(int(wire.Command.ABORT)), st.node_id)
        st.last_failure = failure.reason
        self.attempt_failures.append((st.identity.actuator_id if st.identity else st.name, failure.reason))
        if failure.retry and st.attempts < self.config.max_attempts and not st.silent:
            log.warning("test of %s failed (%s); trying again", st.name, failure.reason)
            st.not_before = now + self.config.retry_after_s
            return
        self._give_up(st, failure, now)

    def _give_up(self, st: NodeState, failure: Failure, now: float) -> None:
        attempts = st.attempts
        if attempts:
            log.error("test of %s failed after %d attempt(s): %s", st.name, attempts, failure.reason)
        else:
            log.error("test of %s not run: %s", st.name, failure.reason)
        assert st.identity is not None
        entry = {
            "actuator_id": st.identity.actuator_id,
            "node_id": st.node_id,
            "at": self.clock.utcnow().isoformat(),
            "attempts": attempts,
            "reason": failure.reason,
            "requests": list(st.requests),
        }
        try:
            self.spool.record_failure(entry)
            for rid in st.requests:
                detail = (
                    f"the test failed after {attempts} attempt(s): {failure.reason}"
                    if attempts
                    else f"{st.identity.actuator_id} is not tested: {failure.reason}"
                )
                self.spool.put_completion(rid, False, None, detail)
                self._puts += 1
        except OSError as exc:  # the disk is full or gone: the log line above is all there is
            log.error("cannot write to the spool %s: %s", self.spool.dir, exc)
        self._test_over(st, now)
        st.failures += 1

    def _test_over(self, st: NodeState, now: float) -> None:
        st.attempts = 0
        st.last_failure = ""
        st.requests = []
        st.not_before = now + self.config.retry_after_s
        every = self.config.test_every_s
        if self.once or every is None:
            st.due_at = None
        elif st.due_at is None or st.due_at <= now:
            # a scheduled test: keep the cadence of the schedule, not of the test ends
            st.due_at = max(now, (st.due_at if st.due_at is not None else now) + every)
        # else: a requested test in between leaves the schedule as it was
        self._kick_drain()

    def _save_can_log(self, st: NodeState, cap: Capture, outcome: dict[str, Any] | Failure) -> None:
        directory = self.config.can_log_dir
        if directory is None or st.identity is None:
            return
        stamp = cap.started_at.strftime("%Y%m%dT%H%M%S%fZ")
        tag = "failed" if isinstance(outcome, Failure) else "ok"
        path = directory / f"{st.identity.actuator_id}-{stamp}-{tag}.{self.config.can_log_format}"
        try:
            directory.mkdir(parents=True, exist_ok=True)
            write_can_log(path, cap.frames)
        except (OSError, ValueError) as exc:
            log.warning("cannot save the CAN log %s: %s", path, exc)
            return
        if isinstance(outcome, dict):
            outcome.setdefault("excitation", {})["can_log"] = path.name
        log.info("saved the raw CAN frames of the test in %s", path)

    # --- backend ------------------------------------------------------------------------------

    def _kick_drain(self) -> None:
        if self.uploader is not None and self._drain is None and self.uploader.due:
            self._submit_drain()

    def _submit_drain(self) -> None:
        assert self.uploader is not None
        self._puts_at_drain = self._puts
        self._drain = self.jobs.submit(self.uploader.drain)

    def _drained(self, report: DrainReport) -> None:
        self.last_drain = report
        self.uploaded.extend(report.uploaded)
        self._waiting = report.waiting

    def drain_now(self) -> DrainReport | None:
        """One upload pass now, ignoring the backoff, in the caller's thread (the end of ``--once``)."""
        if self.uploader is None:
            return None
        if self._drain is not None:
            self._drain.result()
            self._collect_jobs()
        self._puts_at_drain = self._puts
        self._drained(self.uploader.drain(force=True))
        return self.last_drain

    def _backend_jobs(self, now: float) -> None:
        if self.backend is None or self.uploader is None:
            return
        if self._drain is None and self.uploader.due and self._waiting + self._puts - self._puts_at_drain > 0:
            self._submit_drain()
        if not self.backend.has_key:
            return
        for st in self.nodes.values():
            if (
                st.identity is not None
                and st.identity.refused is None
                and st.registry == "unchecked"
                and now >= st.registry_after
                and st.node_id not in self._registry_jobs
            ):
                st.registry = "checking"
                st.registry_after = now + 30.0  # if this check fails, the next one waits
                ident = st.identity
                self._registry_jobs[st.node_id] = self.jobs.submit(
                    partial(check_registry, self.backend, ident)
                )
        if self.live_report is not None and self.loops is not None and not self.once:
            loops = self.loops
            found = [st.identity for st in self.nodes.values() if st.identity is not None]
            self.live_report.tick(
                now, (i.actuator_id for i in found if i.refused is None and loops.selects(i))
            )
        if not self.once and self._poll is None and now >= self._next_poll and self._known_ids():
            self._next_poll = now + self.config.request_poll_s
            self._poll = self.jobs.submit(self.backend.pending_requests)
        self._collect_jobs()

    def _known_ids(self) -> dict[str, NodeState]:
        return {s.identity.actuator_id: s for s in self.nodes.values() if s.identity is not None}

    def _collect_jobs(self) -> None:
        if self._drain is not None and self._drain.done():
            fut, self._drain = self._drain, None
            try:
                self._drained(fut.result())
            except Exception as exc:  # a full disk, a bug: say it, back off, keep running
                assert self.uploader is not None
                wait = self.uploader.defer(str(exc))
                self._waiting = max(self._waiting, 1)  # unknown: assume something waits
                log.error("upload pass failed: %s; next try in %.1f s", exc, wait)
        if self._poll is not None and self._poll.done():
            fut_p, self._poll = self._poll, None
            self._requests_listed(fut_p)
        for rid, (fut_c, actuator_id) in list(self._claims.items()):
            if fut_c.done():
                del self._claims[rid]
                self._claimed_result(rid, actuator_id, fut_c)
        for node_id, fut_r in list(self._registry_jobs.items()):
            if fut_r.done():
                del self._registry_jobs[node_id]
                registry_result(self.nodes[node_id], fut_r)

    def _requests_listed(self, fut: Future[list[dict[str, Any]]]) -> None:
        try:
            pending = fut.result()
        except BackendUnavailableError as exc:
            log.debug("cannot poll test requests: %s", exc)
            return
        ours = self._known_ids()
        assert self.backend is not None
        backend = self.backend
        for req in pending:
            rid, aid = req.get("request_id"), req.get("actuator_id")
            if isinstance(rid, int) and aid in ours and rid not in self._claimed and rid not in self._claims:
                self._claims[rid] = (self.jobs.submit(partial(backend.claim, rid)), str(aid))

    def _claimed_result(self, rid: int, actuator_id: str, fut: Future[Any]) -> None:
        try:
            r = fut.result()
        except BackendUnavailableError as exc:
            log.debug("cannot claim test request %d: %s", rid, exc)
            return
        if r.status_code != 200:
            log.info(
                "test request %d for %s went to another gateway: %s", rid, actuator_id, problem_detail(r)
            )
            return
        self._claimed.add(rid)
        st = self._known_ids().get(actuator_id)
        who = r.json().get("requested_by", "someone")
        if st is None:
            self.spool.put_completion(rid, False, None, f"{actuator_id} is no longer on this gateway's bus")
            self._puts += 1
            return
        st.requests.append(rid)
        log.info("test of %s requested by %s (request %d): claimed", st.name, who, rid)
