"""When the gateway runs closed-loop identification tests, and what happens to their records.

Per actuator under live control, on a schedule (``loop_test_every_s``, the first one
``first_loop_test_after_s`` after its loop first runs): a test starts when the loop is running,
keeps its period, is home and no perturbation test is wanted (`gateway.control.LiveLoops.loop_test_ready`).
It runs for the plan's duration with the loop closed (`gateway.loop_test`). A finished test's
``ema.loop/1`` record goes to the spool (kind ``loop``) and up to ``POST /loop-tests`` like a
perturbation test's record (store and forward, `gateway.uploader`); an aborted one is logged and
written to the spool's ``failures.jsonl`` with ``"kind": "loop"``, and the next is tried at the
next scheduled time.

On request (a maintainer's ``POST /actuators/{id}/test-requests?kind=loop``, claimed by the
service): the test starts as soon as the loop is ready, schedule or not, and its answer is
spooled behind its record (``ok`` with the record's ``test_uid``), or, when it aborts, the node
goes silent first or the loop is not ready within ``request_wait_s``, as a failure with the reason.
"""

from __future__ import annotations

import logging
import random
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from typing import Any

from gateway.can import NodeIdentity
from gateway.clock import Clock
from gateway.control.loop_test import LoopTestPlan, LoopTestRun
from gateway.control.loops import LiveLoops
from gateway.service.spool import Spool

__all__ = ["LoopSchedule", "LoopScheduler"]

log = logging.getLogger("gateway")


@dataclass(frozen=True)
class LoopSchedule:
    """The closed-loop tests' plan and schedule.

    Parameters
    ----------
    plan : LoopTestPlan
        The experiment (its seed is drawn anew for every test).
    every_s : float or None
        Interval between an actuator's closed-loop tests [s]; None: none.
    first_after_s : float
        Delay from an actuator's loop first running to its first closed-loop test [s].
    request_wait_s : float
        How long a requested test waits for its loop to be ready before it is answered as failed
        [s]; under the backend's ten minutes after which an unanswered claim is offered again.
    """

    plan: LoopTestPlan = field(default_factory=LoopTestPlan)
    every_s: float | None = None
    first_after_s: float = 5.0
    request_wait_s: float = 300.0


class LoopScheduler:
    """Starts the scheduled closed-loop tests and spools what they produce.

    Parameters
    ----------
    schedule : LoopSchedule
    loops : LiveLoops
        The gateway's live loops.
    spool : Spool
        Where records (kind ``loop``) and failures go.
    clock : Clock
        UTC time for the records' ``started_at``.
    rng : random.Random
        Draws each test's noise seed.
    on_spooled : callable
        Called after a record was spooled (the service starts an upload pass).
    on_unanswered : callable, optional
        Called with a request id whose answer the spool could not take (the claim is forgotten,
        so that the request is claimed again when the backend offers it anew).
    """

    def __init__(
        self,
        schedule: LoopSchedule,
        loops: LiveLoops,
        spool: Spool,
        clock: Clock,
        rng: random.Random,
        on_spooled: Callable[[], None],
        on_unanswered: Callable[[int], None] = lambda rid: None,
    ) -> None:
        self.schedule = schedule
        self.loops = loops
        self.spool = spool
        self.clock = clock
        self.rng = rng
        self.on_spooled = on_spooled
        self.on_unanswered = on_unanswered
        self.due_at: dict[int, float] = {}
        self.requested: dict[int, list[int]] = {}  # node id -> claimed request ids, not yet started
        self._answers: dict[int, list[int]] = {}  # node id -> the requests its running test answers
        self._asked: dict[int, tuple[NodeIdentity, float]] = {}  # node id -> its oldest waiting request
        self.records: list[dict[str, Any]] = []  # spooled this run (for callers and tests)
        self.failures: list[tuple[str, str]] = []  # (actuator_id, reason) of aborted tests

    def request(self, ident: NodeIdentity, request_id: int, now: float) -> None:
        """A claimed request for a closed-loop test of ``ident``: it runs once the loop is ready
        (within ``request_wait_s`` of ``now`` [s], or it is answered as failed)."""
        self.requested.setdefault(ident.node_id, []).append(request_id)
        self._asked.setdefault(ident.node_id, (ident, now))

    def give_up(self, ident: NodeIdentity, reason: str) -> None:
        """Answer the requests still waiting for a test of ``ident`` as failed, with ``reason``."""
        self._asked.pop(ident.node_id, None)
        for rid in self.requested.pop(ident.node_id, []):
            self._answer(rid, None, f"the closed-loop test of {ident.actuator_id} was not run: {reason}")

    def _expire(self, now: float) -> None:
        wait = self.schedule.request_wait_s
        for ident, since in list(self._asked.values()):
            if now - since > wait:
                self.give_up(
                    ident,
                    f"its live loop was not ready within {wait:g} s (running, home and keeping its period)",
                )

    def tick(self, free: Iterable[NodeIdentity], now: float) -> None:
        """Collect ended tests; start the due and the requested ones on ``free`` nodes (no
        perturbation test wanted)."""
        for run in self.loops.finished_loop_tests():
            self._ended(run, now)
        self._expire(now)
        every = self.schedule.every_s
        for ident in free:
            asked = bool(self.requested.get(ident.node_id))
            if (every is None and not asked) or not self.loops.loop_test_ready(ident.node_id):
                continue
            if every is not None:
                due = self.due_at.setdefault(ident.node_id, now + self.schedule.first_after_s)
                if now < due and not asked:
                    continue
                if now >= due:  # a requested test in between leaves the schedule as it was
                    self.due_at[ident.node_id] = max(now, due + every)
            self._answers[ident.node_id] = self.requested.pop(ident.node_id, [])
            self._asked.pop(ident.node_id, None)
            plan = replace(self.schedule.plan, seed=self.rng.randrange(4096))
            home = self.loops.config.home_m
            run = LoopTestRun(plan, ident, home, self.clock.utcnow())
            self.loops.start_loop_test(ident.node_id, run)
            answers = self._answers[ident.node_id]
            log.info(
                "closed-loop test of %s: %g s, steps of %g mm, %g A rms of noise on the current demand, %s",
                ident.actuator_id,
                plan.duration_s,
                1e3 * plan.step_m,
                plan.noise_rms_a,
                f"requested ({', '.join(f'request {r}' for r in answers)})" if answers else "scheduled",
            )

    def _answer(self, request_id: int, test_uid: str | None, detail: str) -> None:
        try:
            self.spool.put_completion(request_id, test_uid is not None, test_uid, detail)
        except OSError as exc:  # the claim lapses in the backend and the request is asked again
            log.error("cannot write to the spool %s: %s", self.spool.dir, exc)
            self.on_unanswered(request_id)  # so that this gateway claims it anew then
            return
        self.on_spooled()

    def _ended(self, run: LoopTestRun, now: float) -> None:
        aid = run.ident.actuator_id
        answers = self._answers.pop(run.ident.node_id, [])
        if run.failure is not None:
            log.warning("closed-loop test of %s aborted: %s", aid, run.failure)
            self.failures.append((aid, run.failure))
            entry = {
                "kind": "loop",
                "actuator_id": aid,
                "node_id": run.ident.node_id,
                "at": self.clock.utcnow().isoformat(),
                "attempts": 1,
                "reason": run.failure,
                "requests": answers,
            }
            try:
                self.spool.record_failure(entry)
            except OSError as exc:
                log.error("cannot write to the spool %s: %s", self.spool.dir, exc)
            for rid in answers:
                self._answer(rid, None, f"the closed-loop test failed: {run.failure}")
            return
        record = run.record()
        try:
            self.spool.put_loop(record)
        except OSError as exc:
            log.error("cannot write the closed-loop record of %s to the spool: %s", aid, exc)
            for rid in answers:
                self._answer(rid, None, f"cannot write the closed-loop record to the spool: {exc}")
            return
        self.records.append(record)
        for rid in answers:  # behind its record in the spool: the backend has the test first
            self._answer(rid, record["test_uid"], f"closed-loop test {record['test_uid']} captured")
        log.info("closed-loop test %s of %s: %d samples; spooled", record["test_uid"], aid, run.n_samples)
        self.on_spooled()
