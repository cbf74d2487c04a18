"""The SYNC master: one cycle of every running test per SYNC, demands out and samples in.

Every drive under test samples on the same SYNC (CANopen has one SYNC producer per bus). A
cycle, for sample k:

1. each running test puts its demand for its sample in its RPDO and sends it;
2. the gateway sends SYNC k (its send time noted);
3. each drive samples, answers with its synchronous TPDOs, and applies the demand;
4. the cycle waits until every test has its sample k, at most ``response_timeout_s``, then paced
   (live) waits for the next period, or (lock-step, simulated drives) goes on at once.

A TPDO belongs to the last SYNC sent before the frame's timestamp, so a frame is never counted to
the wrong sample; SYNC k+1 is not sent before the drives answered SYNC k (or the response time
out passed), so a drive slower than one period makes the cycle late, not the sample wrong. A
sample whose frames did not come is lost (its i, w, x are null in the record); a drive silent for
``gap_s`` (and 20 periods) fails its test. A drive that missed a SYNC is not waited for again
until it answers, so one silent drive costs the others one time-out, not one per sample.
"""

from __future__ import annotations

import bisect
import gc
import logging
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import canopen
from canopen.pdo.base import PdoMap, PdoVariable

__all__ = ["CycleStats", "CyclicRun", "SyncCycle"]

log = logging.getLogger("gateway")


@dataclass
class CycleStats:
    """What the SYNC master did: cycles, late SYNCs and the worst lateness [s]."""

    cycles: int = 0
    late: int = 0
    worst_late_s: float = 0.0


class CyclicRun:
    """One test on one drive inside the SYNC cycle.

    Parameters
    ----------
    name : str
        The drive, for messages (``EMA-0001 (node 1)``).
    demand : sequence of int
        Raw demand of each sample (the RPDO variable's unit).
    rpdo : PdoMap
        The RPDO that carries the demand.
    demand_var : PdoVariable
        The demand in it.
    tpdos : sequence of PdoMap
        The synchronous TPDOs every sample needs.
    rate_hz : float
        Sample rate [Hz] (for the silence rule).
    gap_s : float
        Longest silence mid-test [s]: a drive is silent after this long on the wall clock and at
        least ``gap_s`` (and 20) sample periods of the cycle (in lock-step the cycle runs faster
        than real time, and must not call a drive silent that a loaded host held up).
    """

    def __init__(
        self,
        name: str,
        demand: Sequence[int],
        rpdo: PdoMap,
        demand_var: PdoVariable,
        tpdos: Sequence[PdoMap],
        rate_hz: float,
        gap_s: float = 0.25,
    ) -> None:
        self.name = name
        self.demand = list(demand)
        self.n = len(self.demand)
        self.rpdo = rpdo
        self.demand_var = demand_var
        self.tpdos = list(tpdos)
        self.rows: list[list[tuple[int, ...] | None]] = [[None] * self.n for _ in self.tpdos]
        self.repeated = 0
        self._conflicts: set[int] = set()
        self.k0: int | None = None  # the cycle index of sample 0
        self.failure: str | None = None
        self.done = threading.Event()
        self._gap = max(round(gap_s * rate_hz), 20)
        self._gap_s = gap_s
        self._last_wall = time.monotonic()  # when the last frame came (the silence rule's clock)
        self._next = 0  # the next sample the cycle will close
        self._last_seen = -1
        self._decoders: list[list[PdoVariable]] = [[v for v in m.map if v.length] for m in self.tpdos]

    def fail(self, reason: str) -> None:
        """Stop the test with a reason (EMCY, heartbeat lost, ...); the first reason wins."""
        if self.failure is None and not self.done.is_set():
            self.failure = reason
            self.done.set()

    @property
    def lost(self) -> int:
        """Samples of the test that lack a frame."""
        return sum(1 for j in range(self.n) if any(rows[j] is None for rows in self.rows))

    def _store(self, which: int, j: int) -> bool:
        """Keep the frame just received in ``tpdos[which]`` as sample ``j``; True if it completes it."""
        if not 0 <= j < self.n:
            return False
        rows = self.rows[which]
        if j in self._conflicts:
            return False
        values = tuple(int(v.raw) for v in self._decoders[which])
        if rows[j] is not None:
            if rows[j] == values:
                self.repeated += 1
                return False
            # two frames in one sample's slot: a drive that answered a SYNC after the next was
            # sent; which is which cannot be told, so the sample is lost rather than guessed
            self._conflicts.add(j)
            for r in self.rows:
                r[j] = None
            return False
        rows[j] = values
        self._last_seen = max(self._last_seen, j)
        self._last_wall = time.monotonic()
        return all(r[j] is not None for r in self.rows)

    def _complete(self, j: int) -> bool:
        """Sample ``j`` has all its frames (or lies past the end)."""
        return j >= self.n or (j >= 0 and all(rows[j] is not None for rows in self.rows))

    def _send_demand(self, j: int) -> None:
        self.demand_var.raw = self.demand[j] if j < self.n else 0
        self.rpdo.transmit()

    def _close(self, j: int) -> None:
        """Sample ``j``'s wait is over: check the silence rule, finish after the last sample."""
        self._next = j + 1
        if self.done.is_set():
            return
        quiet_s = time.monotonic() - self._last_wall
        last = j >= self.n - 1
        if j - self._last_seen >= self._gap and (quiet_s >= self._gap_s or last):
            quiet = (j - self._last_seen) if self._last_seen >= 0 else j + 1
            self.fail(
                f"the drive went silent mid-test: no TPDO for {quiet} samples ({quiet_s:.2f} s)"
                + (f" after sample {self._last_seen}" if self._last_seen >= 0 else " from the start")
            )
        elif last:
            self.done.set()


@dataclass
class _Sync:
    base: int = 0  # cycle index of times[0]
    times: list[float] = field(default_factory=list)


class SyncCycle:
    """The SYNC producer and the cycle of the running tests on one ``canopen.Network``.

    Parameters
    ----------
    network : canopen.Network
        The gateway's network.
    rate_hz : float
        SYNC rate [Hz], the tests' sample rate.
    lockstep : bool
        True: the next SYNC as soon as the drives answered (simulated drives: simulated time);
        False: at the period (live).
    response_timeout_s : float, optional
        Longest wait for the drives' answer to one SYNC [s] (default 50 ms: far more than a drive
        needs, and less than a drive's SYNC watchdog, so one silent drive does not stop the others).
    clock : callable
        Wall time [s] in the frames' timestamp scale (``time.time``).
    """

    def __init__(
        self,
        network: canopen.Network,
        rate_hz: float,
        *,
        lockstep: bool = False,
        response_timeout_s: float | None = None,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self.network = network
        self.period_s = 1.0 / rate_hz
        self.lockstep = lockstep
        self.response_timeout_s = response_timeout_s or 0.05
        self.clock = clock
        self.stats = CycleStats()
        self._runs: list[CyclicRun] = []
        self._joining: list[CyclicRun] = []
        self._cond = threading.Condition()
        self._sync = _Sync()
        self._k = 0
        self._thread: threading.Thread | None = None
        self._callbacks: dict[int, tuple[PdoMap, Callable[[PdoMap], None]]] = {}

    def add(self, run: CyclicRun) -> None:
        """Join a test to the cycle: its sample 0 is the next SYNC."""
        for which, pdo in enumerate(run.tpdos):
            cb = self._receiver(run, which)
            pdo.add_callback(cb)
            self._callbacks[id(run) * 8 + which] = (pdo, cb)
        with self._cond:
            self._joining.append(run)
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._loop, name="sync-cycle", daemon=True)
                self._thread.start()
            self._cond.notify_all()

    def _receiver(self, run: CyclicRun, which: int) -> Callable[[PdoMap], None]:
        sync = self._sync

        def on_tpdo(pdo: PdoMap) -> None:
            ts = pdo.timestamp or 0.0
            with self._cond:
                k = sync.base + bisect.bisect_left(sync.times, ts) - 1
                if run.k0 is not None and run._store(which, k - run.k0):
                    self._cond.notify_all()

        return on_tpdo

    def _detach(self, run: CyclicRun) -> None:
        for which in range(len(run.tpdos)):
            pdo, cb = self._callbacks.pop(id(run) * 8 + which)
            if cb in pdo.callbacks:
                pdo.callbacks.remove(cb)

    def _loop(self) -> None:
        # the threads that hand a cycle on (this one, canopen's notifier) must not wait for the
        # interpreter behind a busy thread for the default 5 ms
        saved = sys.getswitchinterval()
        sys.setswitchinterval(min(saved, 0.0005))
        # A full collection walks every object the process holds (numpy, scipy, pydantic: 50-125 ms
        # measured); it stalled the cycle past the drives' answers and cost samples. Frozen, the
        # objects that exist before the tests are left out of the collections until the cycle ends.
        froze = gc.get_freeze_count() == 0  # a run loop that froze first unfreezes itself
        if froze:
            gc.freeze()
        try:
            self._cycles()
        finally:
            if froze:
                gc.unfreeze()
            sys.setswitchinterval(saved)

    def _cycles(self) -> None:
        t_next = self.clock()
        while True:
            with self._cond:
                self._runs = [r for r in self._runs if not r.done.is_set()] + self._joining
                for r in self._joining:
                    r.k0 = self._k
                self._joining = []
                runs = list(self._runs)
                if not runs:
                    self._thread = None
                    return
            try:
                self._cycle(runs, t_next)
            except Exception as exc:  # a bus that refuses frames: every running test fails
                for r in runs:
                    r.fail(f"the SYNC cycle failed: {type(exc).__name__}: {exc}")
            finally:
                for r in runs:
                    if r.done.is_set():
                        self._detach(r)
            t_next = max(t_next + self.period_s, self.clock() - self.period_s)

    def _cycle(self, runs: list[CyclicRun], t_slot: float) -> None:
        k = self._k
        now = self.clock()
        if not self.lockstep and now < t_slot:
            time.sleep(t_slot - now)
            now = self.clock()
        late = now - t_slot
        if not self.lockstep and late > 0.5 * self.period_s:
            self.stats.late += 1
            self.stats.worst_late_s = max(self.stats.worst_late_s, late)
        for r in runs:
            assert r.k0 is not None
            r._send_demand(k - r.k0)
        with self._cond:
            s = self._sync
            s.times.append(self.clock())
            if len(s.times) > 512:  # frames older than 256 cycles cannot arrive any more
                s.base += 256
                del s.times[:256]
        self.network.sync.transmit()
        deadline = self.clock() + self.response_timeout_s
        # wait for the drives that answered the previous SYNC: one that did not costs one
        # time-out, not one per sample until the silence rule fails its test
        awaited = [r for r in runs if r._complete(k - (r.k0 or 0) - 1) or k == r.k0]
        with self._cond:
            while not all(r.done.is_set() or r._complete(k - (r.k0 or 0)) for r in awaited):
                left = deadline - self.clock()
                if left <= 0:
                    break
                self._cond.wait(left)
            self._k = k + 1
        self.stats.cycles += 1
        for r in runs:
            r._close(k - (r.k0 or 0))
