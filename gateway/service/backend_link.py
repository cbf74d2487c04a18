"""The gateway service's jobs at the backend: the spool's upload, the registry, the test requests.

Every call runs as a job on a `Jobs` executor (a worker thread on a live bus, inline in simulated
time); `BackendLink.collect` takes their results back on the service's thread. The link also
reports the closed-loop actuators for the live view (`LiveLoopReporter`).

A test request of kind ``loop`` (a closed-loop identification test) is claimed with
``kind=loop`` (a request is claimed only by a gateway that says it runs its kind) and left in the
node's ``loop_requests`` for the live loops' scheduler; an actuator this gateway does not run in
closed loop gets a failed answer with that reason.
"""

from __future__ import annotations

import logging
import random
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from functools import partial
from typing import Any

from gateway.can import NodeIdentity
from gateway.clock import Clock
from gateway.jobs import Jobs
from gateway.service.live_report import LiveLoopReporter
from gateway.service.registry import check_registry, registry_result
from gateway.service.spool import Spool
from gateway.service.state import NodeState
from gateway.service.uploader import Backend, BackendUnavailableError, DrainReport, Uploader, problem_detail

__all__ = ["BackendLink"]

log = logging.getLogger("gateway")


class BackendLink:
    """The upload of the spool, the registry checks and the test requests of one gateway.

    Parameters
    ----------
    backend : Backend or None
        The backend (None: spool only, nothing here runs).
    spool : Spool
        Store-and-forward directory.
    clock : Clock
        Monotonic time for the upload's backoff.
    rng : random.Random
        The upload's jitter.
    jobs : Jobs
        Executor for the backend calls.
    request_poll_s : float
        Period of the test-request polls [s].
    report_live : bool
        Report the closed-loop actuators to the backend (the gateway runs live loops).
    closed_loop : callable, optional
        Whether the gateway runs an actuator in closed loop (`gateway.control.LiveLoops.selects`);
        None: no live loops, so no closed-loop test can run here.
    """

    def __init__(
        self,
        backend: Backend | None,
        spool: Spool,
        clock: Clock,
        rng: random.Random,
        jobs: Jobs,
        request_poll_s: float,
        report_live: bool,
        closed_loop: Callable[[NodeIdentity], bool] | None = None,
    ) -> None:
        self.backend = backend
        self.closed_loop = closed_loop
        self.spool = spool
        self.jobs = jobs
        self.request_poll_s = request_poll_s
        self.uploader = Uploader(spool, backend, clock, rng) if backend else None
        self.live_report = LiveLoopReporter(backend, jobs) if report_live and backend else None
        self.last_drain: DrainReport | None = None
        self.uploaded: list[str] = []  # test_uids the backend confirmed this run
        self._drain: Future[DrainReport] | None = None
        self._poll: Future[list[dict[str, Any]]] | None = None
        self._claims: dict[int, tuple[Future[Any], str]] = {}
        self._registry_jobs: dict[int, Future[str]] = {}
        self._claimed: set[int] = set()
        self._loop_claims: set[int] = set()  # claims in flight of kind "loop"
        self._next_poll = 0.0
        # What the spool holds, without listing the directory every tick: the count the last
        # upload pass left plus what was put since it started (an overestimate is harmless).
        self._puts = 0
        self._puts_at_drain = 0
        self._waiting = len(spool)

    @property
    def asking(self) -> bool:
        """A poll, a claim or a registry check is in flight."""
        return bool(self._poll or self._claims or self._registry_jobs)

    @property
    def busy(self) -> bool:
        """Any backend job is in flight (an upload pass included)."""
        return self._drain is not None or self.asking

    def spooled(self, n: int = 1) -> None:
        """``n`` items were put in the spool: the next upload pass has them to send."""
        self._puts += n

    def kick_drain(self) -> None:
        """Start an upload pass now if none runs and the backoff allows it."""
        if self.uploader is not None and self._drain is None and self.uploader.due:
            self._submit_drain()

    def drain_now(self, nodes: dict[int, NodeState]) -> DrainReport | None:
        """One upload pass now, ignoring the backoff, in the caller's thread (the end of ``--once``)."""
        if self.uploader is None:
            return None
        if self._drain is not None:
            self._drain.result()
            self.collect(nodes)
        self._puts_at_drain = self._puts
        self._drained(self.uploader.drain(force=True))
        return self.last_drain

    def tick(
        self,
        now: float,
        nodes: dict[int, NodeState],
        once: bool,
        live_ids: Callable[[], Iterable[str]] | None,
    ) -> None:
        """Start what is due: an upload pass, registry checks, the live report, a request poll."""
        if self.backend is None or self.uploader is None:
            return
        if self._drain is None and self.uploader.due and self._waiting + self._puts - self._puts_at_drain > 0:
            self._submit_drain()
        if not self.backend.has_key:
            return
        for st in nodes.values():
            if (
                st.identity is not None
                and st.identity.refused is None
                and st.registry == "unchecked"
                and now >= st.registry_after
                and st.node_id not in self._registry_jobs
            ):
                st.registry = "checking"
                st.registry_after = now + 30.0  # if this check fails, the next one waits
                self._registry_jobs[st.node_id] = self.jobs.submit(
                    partial(check_registry, self.backend, st.identity)
                )
        if self.live_report is not None and live_ids is not None and not once:
            self.live_report.tick(now, live_ids())
        if not once and self._poll is None and now >= self._next_poll and _known_ids(nodes):
            self._next_poll = now + self.request_poll_s
            self._poll = self.jobs.submit(self.backend.pending_requests)
        self.collect(nodes)

    def collect(self, nodes: dict[int, NodeState]) -> None:
        """Take the results of the jobs that are done into the nodes' state."""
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
            self._requests_listed(fut_p, nodes)
        for rid, (fut_c, actuator_id) in list(self._claims.items()):
            if fut_c.done():
                del self._claims[rid]
                self._claimed_result(rid, actuator_id, fut_c, nodes)
        for node_id, fut_r in list(self._registry_jobs.items()):
            if fut_r.done():
                del self._registry_jobs[node_id]
                registry_result(nodes[node_id], fut_r)

    def _submit_drain(self) -> None:
        assert self.uploader is not None
        self._puts_at_drain = self._puts
        self._drain = self.jobs.submit(self.uploader.drain)

    def _drained(self, report: DrainReport) -> None:
        self.last_drain = report
        self.uploaded.extend(report.uploaded)
        self._waiting = report.waiting

    def _requests_listed(self, fut: Future[list[dict[str, Any]]], nodes: dict[int, NodeState]) -> None:
        try:
            pending = fut.result()
        except BackendUnavailableError as exc:
            log.debug("cannot poll test requests: %s", exc)
            return
        ours = _known_ids(nodes)
        assert self.backend is not None
        backend = self.backend
        for req in pending:
            rid, aid = req.get("request_id"), req.get("actuator_id")
            if isinstance(rid, int) and aid in ours and rid not in self._claimed and rid not in self._claims:
                claim = partial(backend.claim, rid)
                if req.get("kind", "test") == "loop":  # a backend that predates kinds sends none
                    self._loop_claims.add(rid)
                    claim = partial(backend.claim, rid, ("loop",))
                self._claims[rid] = (self.jobs.submit(claim), str(aid))

    def _claimed_result(
        self, rid: int, actuator_id: str, fut: Future[Any], nodes: dict[int, NodeState]
    ) -> None:
        loop = rid in self._loop_claims
        self._loop_claims.discard(rid)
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
        st = _known_ids(nodes).get(actuator_id)
        who = r.json().get("requested_by", "someone")
        if st is None:
            self.answer_failed(rid, f"{actuator_id} is no longer on this gateway's bus")
            return
        if loop:
            self._loop_claimed(rid, st, who)
            return
        st.requests.append(rid)
        log.info("test of %s requested by %s (request %d): claimed", st.name, who, rid)

    def _loop_claimed(self, rid: int, st: NodeState, who: str) -> None:
        """A claimed closed-loop request: to the node's ``loop_requests``, or answered that it cannot run."""
        assert st.identity is not None
        ident = st.identity
        why = ident.refused
        if why is None and (self.closed_loop is None or not self.closed_loop(ident)):
            why = (
                "it is not under closed-loop control on this gateway (a closed-loop test runs on the "
                "live loop: ema gateway --closed-loop)"
            )
        if why is not None:
            log.warning("closed-loop test of %s requested by %s (request %d): %s", st.name, who, rid, why)
            self.answer_failed(rid, f"{ident.actuator_id} is not tested closed loop: {why}")
            return
        st.loop_requests.append(rid)
        log.info("closed-loop test of %s requested by %s (request %d): claimed", st.name, who, rid)

    def release(self, rid: int) -> None:
        """Forget a claim whose answer could not be spooled: its claim lapses at the backend, which
        offers the request again, and this gateway then claims it anew."""
        self._claimed.discard(rid)

    def answer_failed(self, rid: int, detail: str) -> None:
        """Spool a claimed request's failed answer; if the spool cannot be written, the claim lapses
        at the backend, which offers the request again: this gateway claims it anew then."""
        try:
            self.spool.put_completion(rid, False, None, detail)
        except OSError as exc:
            log.error(
                "cannot write to the spool %s: %s; request %d is asked again later", self.spool.dir, exc, rid
            )
            self.release(rid)
            return
        self.spooled()


def _known_ids(nodes: dict[int, NodeState]) -> dict[str, NodeState]:
    return {s.identity.actuator_id: s for s in nodes.values() if s.identity is not None}
