"""The gateway service's perturbation tests: when one starts, its capture, its outcome.

A test starts only when the node is off and at rest and fewer than ``max_parallel`` run; a
failed attempt is retried (``max_attempts``); a test that still fails is recorded with its reason
in the spool's ``failures.jsonl``, and a request it answered is completed as failed. A captured
record goes to the spool first (`BackendLink` takes it up).
"""

from __future__ import annotations

import logging
from dataclasses import replace
from typing import Any

import can

from gateway.can import Capture, Failure
from gateway.can import protocol as wire
from gateway.can.canlog import write_can_log
from gateway.can.capture import TEMPERATURE_FRESH_S
from gateway.service.base import ServiceBase
from gateway.service.state import NodeState

__all__ = ["TestRuns"]

log = logging.getLogger("gateway")


class TestRuns(ServiceBase):
    """The tests of the nodes, scheduled and requested (a part of `GatewayService`)."""

    __test__ = False

    def _notice_silence(self, now: float) -> None:
        for st in self.nodes.values():
            if not st.silent and st.heartbeat is not None and now - st.heard_at > self.config.silent_after_s:
                st.silent = True
                log.warning("%s is silent: no heartbeat for %.1f s", st.name, now - st.heard_at)
                waiting = st.attempts > 0 or st.requests or (self.once and st.due_at is not None)
                if st.capture is None and st.identity is not None and waiting:
                    reason = st.last_failure or "the node went silent before its test"
                    self._give_up(st, Failure(f"{reason}; then the node went silent", False), now)
                if self.loop_tests is not None and st.identity is not None:
                    self.loop_tests.give_up(st.identity, "the node went silent")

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
            self.link.spooled()
            for rid in st.requests:
                self.spool.put_completion(
                    rid, True, record["test_uid"], f"test {record['test_uid']} captured"
                )
                self.link.spooled()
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
        except OSError as exc:  # the disk is full or gone: the log line above is all there is
            log.error("cannot write to the spool %s: %s", self.spool.dir, exc)
        for rid in st.requests:
            self.link.answer_failed(
                rid,
                f"the test failed after {attempts} attempt(s): {failure.reason}"
                if attempts
                else f"{st.identity.actuator_id} is not tested: {failure.reason}",
            )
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
        self.link.kick_drain()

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
