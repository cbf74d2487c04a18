"""The gateway on a bus of CiA 402 drives: discovery, schedule, tests, spool and upload.

`Cia402Service.tick` is called by the run loop (`run`) a few dozen times a second; it never
blocks. What blocks (SDO reads, a test) runs in worker threads, at most ``max_parallel`` tests at
once; uploads run as jobs, as in the DBC profile's service.

1. **Discovery.** A node id heard on 0x700 + id (boot-up or heartbeat) is identified by SDO
   (`gateway.cia402.identity`): named from 0x1018, its constants read, its test chosen. A drive
   that cannot be tested is *refused*: one log line and one ``failures.jsonl`` entry. A drive
   whose heartbeat stops for three producer periods (at least 0.5 s) is *silent*; a test running
   on it fails ("heartbeat lost").
2. **Registry.** A found actuator is looked up at the backend, and registered when new.
3. **Tests.** On the schedule (``test_every_s``), once each (``--once``), or when the backend
   asks (`gateway.cia402.requests`: polled, claimed, answered after the upload); a failed attempt is
   retried (``max_attempts``) unless retrying cannot help (a refused mode or transition); a test
   that still fails is recorded with its reason in ``failures.jsonl``, with how the drive was
   left. One drive's failure costs that drive only.
4. **Store and forward.** Records go to the spool, then up (`gateway.service.uploader`).
"""

from __future__ import annotations

import logging
import random
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from datetime import datetime
from functools import partial
from typing import Any

import can
import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from gateway.can.assembly import Failure
from gateway.cia402.config import Cia402Config
from gateway.cia402.drive_test import DriveTest
from gateway.cia402.eds import load_eds
from gateway.cia402.framelog import FrameRecorder, RecordingNetwork, save_test_log
from gateway.cia402.identity import DriveIdentity, read_identity
from gateway.cia402.registry import FAILED as REGISTRY_FAILED
from gateway.cia402.registry import check_registry
from gateway.cia402.requests import TestRequests
from gateway.cia402.sync_cycle import SyncCycle
from gateway.clock import Clock, SystemClock
from gateway.jobs import InlineJobs, Jobs
from gateway.service.spool import Spool
from gateway.service.uploader import Backend, BackendUnavailableError, DrainReport, Uploader

__all__ = ["Cia402Config", "Cia402Service", "run"]

log = logging.getLogger("gateway")

_NMT = {0: "INITIALISING", 4: "STOPPED", 5: "OPERATIONAL", 127: "PRE-OPERATIONAL"}


@dataclass
class DriveState:
    """What the gateway knows of one node id."""

    node_id: int
    heard_at: float = -1e300
    nmt: str = "PRE-OPERATIONAL"
    silent: bool = False
    node: canopen.BaseNode402 | None = None
    ident: DriveIdentity | None = None
    identifying: Future[DriveIdentity] | None = None
    identify_after: float = 0.0
    test: DriveTest | None = None
    recorder: FrameRecorder | None = None
    started_at: datetime | None = None
    requests: list[int] = field(default_factory=list)  # the backend's requests this test answers
    running: Future[dict[str, Any] | Failure] | None = None
    attempts: int = 0
    not_before: float = 0.0
    due_at: float | None = None
    tests_done: int = 0
    failures: int = 0
    registry: str = "unchecked"
    registry_after: float = 0.0  # [s, monotonic] no registry check before (after one that failed)

    @property
    def name(self) -> str:
        """``EMA-0003 (node 3)`` or ``node 3``."""
        return self.ident.name if self.ident else f"node {self.node_id}"


class Cia402Service:
    """The gateway's logic on one bus of CiA 402 drives.

    Parameters
    ----------
    bus : can.BusABC
        The gateway's bus.
    spool : Spool
        Store-and-forward directory.
    backend : Backend or None
        The backend (None: spool only).
    config : Cia402Config
        Behaviour.
    jobs : Jobs
        Executor for backend calls.
    clock : Clock
        Monotonic time for schedules and time-outs; UTC for records.
    rng : random.Random, optional
        Test seeds and upload jitter.
    """

    def __init__(
        self,
        bus: can.BusABC,
        spool: Spool,
        backend: Backend | None = None,
        config: Cia402Config | None = None,
        jobs: Jobs | None = None,
        clock: Clock | None = None,
        rng: random.Random | None = None,
    ) -> None:
        self.config = config or Cia402Config()
        self.spool = spool
        self.backend = backend
        self.jobs: Jobs = jobs or InlineJobs()
        self.clock: Clock = clock or SystemClock()
        self.rng = rng or random.Random()
        self.uploader = Uploader(spool, backend, self.clock, self.rng) if backend else None
        self.network = RecordingNetwork(bus)
        self.network.NOTIFIER_CYCLE = 0.05  # a quick stop at shutdown
        self._lock = threading.Lock()
        self._heard: dict[int, tuple[float, int]] = {}
        for node_id in range(1, 128):
            self.network.subscribe(0x700 + node_id, self._on_heartbeat)
        self.network.connect()
        self.cycle = SyncCycle(self.network, self.config.plan.rate_hz, lockstep=self.config.lockstep)
        self.workers = ThreadPoolExecutor(
            max_workers=self.config.max_parallel + 2, thread_name_prefix="cia402"
        )
        self.drives: dict[int, DriveState] = {}
        self.once = False
        self.records: list[dict[str, Any]] = []
        self.uploaded: list[str] = []
        self.attempt_failures: list[tuple[str, str]] = []
        self._drain: Future[DrainReport] | None = None
        self._registry: dict[int, Future[tuple[str, str]]] = {}
        self._puts = 0
        self.requests = (
            TestRequests(backend, self.jobs, spool, self.config.request_poll_s)
            if backend is not None
            else None
        )

    # --- the bus --------------------------------------------------------------------------------

    def _on_heartbeat(self, can_id: int, data: bytearray, timestamp: float) -> None:
        if data:
            with self._lock:
                self._heard[can_id - 0x700] = (time.monotonic(), data[0] & 0x7F)

    # --- the loop -------------------------------------------------------------------------------

    def tick(self) -> None:
        """Do whatever is due now (never blocks)."""
        now = self.clock.monotonic()
        self._discover(now)
        self._collect_identities(now)
        self._finish_tests(now)
        self._start_tests(now)
        self._backend_jobs(now)

    @property
    def busy(self) -> bool:
        """A drive is being identified or tested, or a backend job is in flight."""
        return any(d.identifying or d.running for d in self.drives.values()) or bool(
            self._drain or self._registry
        )

    def start_once(self) -> None:
        """Test every drive found so far once, now (``ema gateway --once``)."""
        self.once = True
        for d in self.drives.values():
            if d.ident is not None and d.ident.refused is None and not d.silent:
                d.due_at = self.clock.monotonic()

    @property
    def once_done(self) -> bool:
        """In once mode: every drive's test has its outcome and no job is in flight."""
        pending = any(
            d.due_at is not None or d.running or d.identifying or d.requests for d in self.drives.values()
        )
        return self.once and not pending and not self._registry

    def _discover(self, now: float) -> None:
        with self._lock:
            heard = dict(self._heard)
        wall = time.monotonic()
        for node_id, (t, state) in heard.items():
            d = self.drives.setdefault(node_id, DriveState(node_id))
            d.nmt = _NMT.get(state, d.nmt)
            limit = max(0.5, 3e-3 * (d.ident.heartbeat_ms if d.ident and d.ident.heartbeat_ms else 100))
            quiet = wall - t
            if quiet > limit and not d.silent:
                d.silent = True
                log.warning("%s is silent: no heartbeat for %.1f s", d.name, quiet)
                if d.test is not None:
                    d.test.fail(f"heartbeat lost: no heartbeat from the drive for {quiet:.2f} s")
            elif quiet <= limit and d.silent:
                d.silent = False
                log.info("%s is back on the bus", d.name)
            if d.ident is None and d.identifying is None and not d.silent and now >= d.identify_after:
                d.identifying = self.workers.submit(self._identify, d)

    def _identify(self, d: DriveState) -> DriveIdentity:
        if d.node is None:
            node = canopen.BaseNode402(d.node_id, load_eds(self.config.eds, d.node_id))
            node.sdo.RESPONSE_TIMEOUT = self.config.sdo_timeout_s
            self.network.add_node(node)
            d.node = node
        return read_identity(d.node, self.config.vendors, self.config.drive_config)

    def _collect_identities(self, now: float) -> None:
        for d in self.drives.values():
            fut = d.identifying
            if fut is None or not fut.done():
                continue
            d.identifying = None
            try:
                ident = fut.result()
            except (SdoCommunicationError, SdoAbortedError) as exc:
                d.identify_after = now + 5.0
                log.warning(
                    "node %d answers its heartbeat but not its identity (%s); asking again", d.node_id, exc
                )
                continue
            except Exception as exc:  # a bug or a broken EDS met on this drive: it costs this drive only
                d.identify_after = now + 30.0
                log.error("node %d cannot be identified: %s", d.node_id, exc)
                continue
            d.ident = ident
            d.registry = "unchecked"
            if ident.refused is not None:
                log.error("%s is not tested: %s", d.name, ident.refused)
                self._record_failure(d, ident.refused, 0, "not touched")
                continue
            c = ident.constants
            log.info(
                "found %s: %s, serial %d, %s test; Ag %g, N %g, lead %g mm; DC link %g V, "
                "current limit %g A%s",
                d.name,
                ident.vendor.name,
                ident.serial_number,
                ident.mode,
                c.amplifier_gain,
                c.gear_ratio,
                1e3 * c.screw_lead_m,
                ident.supply_v,
                ident.current_limit_a,
                "".join(f", known {k} {v:g}" for k, v in ident.known.items()),
            )
            if not self.once and self.config.test_every_s is not None:
                d.due_at = now  # --once schedules every drive found when it starts (start_once)

    # --- tests ----------------------------------------------------------------------------------

    def _take_requests(self, now: float) -> None:
        """Claimed requests make their drive's test due now (a refused drive answers at once)."""
        if self.requests is None:
            return
        for d in self.drives.values():
            if d.ident is None or d.running is not None or d.ident.actuator_id not in self.requests.claimed:
                continue
            rids = self.requests.take(d.ident.actuator_id)
            if d.ident.refused is not None:
                self._puts += self.requests.answer(
                    rids, None, f"{d.ident.actuator_id} is not tested: {d.ident.refused}"
                )
                continue
            d.requests += rids
            d.due_at = now

    def _start_tests(self, now: float) -> None:
        self._take_requests(now)
        running = sum(1 for d in self.drives.values() if d.running is not None)
        for d in sorted(self.drives.values(), key=lambda s: s.node_id):
            if running >= self.config.max_parallel:
                return
            if d.running is not None or d.ident is None or d.ident.refused is not None or d.node is None:
                continue
            if d.due_at is None or now < d.due_at or now < d.not_before or d.silent:
                continue
            plan = replace(self.config.plan, seed=self.rng.randrange(4096))
            d.attempts += 1
            d.test = DriveTest(d.node, d.ident, plan, self.cycle, d.nmt, self.clock.utcnow)
            log.info(
                "testing %s: %g s of %s on the %s at %g Hz, attempt %d of %d",
                d.name,
                plan.duration_s,
                plan.design(d.ident.mode or "voltage").signal,
                "voltage" if d.ident.mode == "voltage" else "torque (current) demand, CST",
                plan.rate_hz,
                d.attempts,
                self.config.max_attempts,
            )
            if self.config.can_log_dir is not None:
                d.recorder = FrameRecorder(d.node_id)
                self.network.start(d.recorder)
            d.started_at = self.clock.utcnow()
            d.running = self.workers.submit(d.test.execute)
            running += 1

    def _finish_tests(self, now: float) -> None:
        for d in self.drives.values():
            fut = d.running
            if fut is None or not fut.done():
                continue
            d.running = None
            test, d.test = d.test, None
            try:
                outcome = fut.result()
            except Exception as exc:  # a bug met on this drive's data: it costs this test only
                log.exception("test of %s failed unexpectedly", d.name)
                outcome = Failure(f"the test failed: {type(exc).__name__}: {exc}", False)
            safe = test.safe if test is not None else ""
            self._save_can_log(d, outcome)
            if isinstance(outcome, Failure):
                self._failed(d, outcome, safe, now)
            else:
                self._captured(d, outcome, now)
            if test is not None and test.swapped:  # the drive now at the node id is another
                log.info("node %d: identifying the drive now there", d.node_id)
                d.ident, d.registry, d.due_at, d.identify_after = None, "unchecked", None, now

    def _save_can_log(self, d: DriveState, outcome: dict[str, Any] | Failure) -> None:
        rec, d.recorder = d.recorder, None
        if rec is None or d.ident is None or self.config.can_log_dir is None:
            return
        self.network.stop(rec)
        ok = isinstance(outcome, dict)
        when = d.started_at or self.clock.utcnow()
        name = save_test_log(
            self.config.can_log_dir, self.config.can_log_format, d.ident.actuator_id, when, rec, ok
        )
        if name is not None and isinstance(outcome, dict):
            outcome.setdefault("excitation", {})["can_log"] = name

    def _captured(self, d: DriveState, record: dict[str, Any], now: float) -> None:
        try:
            self.spool.put_test(record)
            self._puts += 1
        except OSError as exc:
            self._give_up(d, Failure(f"cannot write the record to the spool: {exc}", False), "", now)
            return
        self.records.append(record)
        if self.requests is not None and d.requests:
            self._puts += self.requests.answer(
                d.requests, record["test_uid"], f"test {record['test_uid']} captured"
            )
        cap = record["capture"]
        lost = f", {cap['lost_samples']} sample(s) lost" if cap["lost_samples"] else ", no sample lost"
        log.info(
            "captured test %s of %s: %d samples%s; spooled", record["test_uid"], d.name, cap["samples"], lost
        )
        self._test_over(d, now)
        d.tests_done += 1

    def _failed(self, d: DriveState, failure: Failure, safe: str, now: float) -> None:
        self.attempt_failures.append((d.ident.actuator_id if d.ident else d.name, failure.reason))
        if failure.retry and d.attempts < self.config.max_attempts and not d.silent:
            log.warning(
                "test of %s failed (%s); drive %s; trying again", d.name, failure.reason, safe or "as found"
            )
            d.not_before = now + self.config.retry_after_s
            return
        self._give_up(d, failure, safe, now)

    def _give_up(self, d: DriveState, failure: Failure, safe: str, now: float) -> None:
        log.error(
            "test of %s failed after %d attempt(s): %s; drive %s", d.name, d.attempts, failure.reason, safe
        )
        self._record_failure(d, failure.reason, d.attempts, safe)
        if self.requests is not None and d.requests:
            detail = f"the test failed after {d.attempts} attempt(s): {failure.reason}"
            self._puts += self.requests.answer(d.requests, None, detail)
        self._test_over(d, now)
        d.failures += 1

    def _record_failure(self, d: DriveState, reason: str, attempts: int, safe: str) -> None:
        entry = {
            "actuator_id": d.ident.actuator_id if d.ident else f"node {d.node_id}",
            "node_id": d.node_id,
            "at": self.clock.utcnow().isoformat(),
            "attempts": attempts,
            "reason": reason,
            "drive_left": safe,
            "profile": "cia402",
        }
        try:
            self.spool.record_failure(entry)
        except OSError as exc:
            log.error("cannot write to the spool %s: %s", self.spool.dir, exc)

    def _test_over(self, d: DriveState, now: float) -> None:
        d.attempts = 0
        d.requests = []
        d.not_before = now + self.config.retry_after_s
        every = self.config.test_every_s
        if self.once or every is None:
            d.due_at = None
        elif d.due_at is None or d.due_at <= now:  # a requested test leaves the schedule as it was
            d.due_at = max(now, (d.due_at or now) + every)
        self._kick_drain()

    # --- backend --------------------------------------------------------------------------------

    def _kick_drain(self) -> None:
        if self.uploader is not None and self._drain is None and self.uploader.due:
            self._drain = self.jobs.submit(self.uploader.drain)

    def drain_now(self) -> DrainReport | None:
        """One upload pass now, in the caller's thread (the end of ``--once``)."""
        if self.uploader is None:
            return None
        if self._drain is not None:
            self._drain.result()
            self._collect()
        report = self.uploader.drain(force=True)
        self.uploaded.extend(report.uploaded)
        return report

    def _backend_jobs(self, now: float) -> None:
        if self.backend is None or self.uploader is None:
            return
        if self._drain is None and self.uploader.due and (self._puts or len(self.spool)):
            self._puts = 0
            self._drain = self.jobs.submit(self.uploader.drain)
        if self.backend.has_key and self.requests is not None and not self.once:
            known = {d.ident.actuator_id for d in self.drives.values() if d.ident is not None}
            self.requests.tick(now, known.__contains__)
        if self.backend.has_key:
            for d in self.drives.values():
                if (
                    d.ident is not None
                    and d.ident.refused is None
                    and d.registry == "unchecked"
                    and now >= d.registry_after
                ):
                    d.registry = "checking"
                    d.registry_after = now + 30.0  # if this check fails, the next one waits (as DBC)
                    self._registry[d.node_id] = self.jobs.submit(
                        partial(check_registry, self.backend, d.ident)
                    )
        self._collect()

    def _collect(self) -> None:
        if self._drain is not None and self._drain.done():
            fut, self._drain = self._drain, None
            try:
                report = fut.result()
                self.uploaded.extend(report.uploaded)
            except Exception as exc:
                assert self.uploader is not None
                log.error("upload pass failed: %s; next try in %.1f s", exc, self.uploader.defer(str(exc)))
        for node_id, f in list(self._registry.items()):
            if f.done():
                del self._registry[node_id]
                d = self.drives[node_id]
                try:
                    kind, outcome = f.result()
                except BackendUnavailableError as exc:
                    d.registry = "unchecked"  # look again after registry_after
                    log.debug("cannot look up %s: %s", d.name, exc)
                    continue
                if kind in REGISTRY_FAILED:  # the backend refused it: ask again later, as DBC
                    d.registry = "unchecked"
                    log.warning("%s: %s", d.name, outcome)
                    continue
                d.registry = "known"
                if outcome != "known":
                    log.info("%s: %s", d.name, outcome)

    def close(self) -> None:
        """Stop the workers (a running test ends first) and disconnect from the bus."""
        for d in self.drives.values():
            if d.test is not None:
                d.test.fail("the gateway is stopping")
        self.workers.shutdown(wait=True)
        self.network.disconnect()


def run(service: Cia402Service, stop: Callable[[], bool], period_s: float = 0.02) -> None:
    """Tick the service until ``stop()`` is true."""
    while not stop():
        service.tick()
        time.sleep(period_s)
