"""The probe of ``bench/live_loop.py``: checkpoints of the loop, and the CPU of the machine.

`ProbeObserver` sits on the gateway's public measurement hooks (`gateway.observer.RunObserver`)
and records, in a `Probe`, the wall time of every checkpoint of the loop, so that a gap longer
than our work between two checkpoints (a `Stall`) is time the process did not run; the rest reads
``/proc`` for the CPU time of this process's children, of every other process and the steal time.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench.live_loop_rig import DT, GAP_S, GC_LONG_S
from gateway.observer import RunObserver

# --- the probe ----------------------------------------------------------------------------------


@dataclass
class Stall:
    """A gap in the loop's checkpoints: wall times [s], CPU time of the thread over it [s]."""

    start: float
    end: float
    cpu: float
    allowed: float  # the wait the loop asked for inside the gap [s]
    where: str  # checkpoints before > after
    caught: float = 0.0  # when the nodes had caught up with real time again [s]
    gc: bool = False

    @property
    def duration(self) -> float:
        return self.end - self.start - self.allowed

    @property
    def kind(self) -> str:
        if self.gc:
            return "gc"
        if self.where.endswith("waited"):
            return "wait"  # woken late (sleep) or not given the CPU back (spin)
        return "frozen" if self.cpu > 0.5 * self.duration else "preempted"


@dataclass
class Probe:
    """What the probes record; `mark` is the checkpoint."""

    active: bool = False
    t_last: float = 0.0
    c_last: float = 0.0
    allow: float = 0.0
    kind_last: str = "start"
    t_poll: float = 0.0  # when the current poll of the nodes began [s]
    open_from: int | None = None  # first stall of the episode the nodes have not caught up with
    poll_lag: float = 0.0  # largest lateness of a node sample in this poll [s]
    iterations: int = 0
    stalls: list[Stall] = field(default_factory=list)
    # per node: feedback received, demand sent (or not: stale feedback), misses counted, answered
    steps: dict[int, list[tuple[float, float, int, bool]]] = field(default_factory=dict)
    node_late: list[float] = field(default_factory=list)  # wall times of late node samples
    demand_timeouts: int = 0
    loop_stops: list[str] = field(default_factory=list)
    gc_n: int = 0
    gc_total: float = 0.0
    gc_max: float = 0.0
    gc_long: list[tuple[float, float]] = field(default_factory=list)
    _gc_t: float = 0.0

    def reset(self) -> None:
        fresh = Probe()
        for name in self.__dataclass_fields__:
            setattr(self, name, getattr(fresh, name))
        self.t_last, self.c_last = time.time(), time.thread_time()
        self.active = True

    def mark(self, kind: str) -> None:
        t = time.time()
        c = time.thread_time()
        if self.active and t - self.t_last - self.allow > GAP_S:
            self.stalls.append(Stall(self.t_last, t, c - self.c_last, self.allow, f"{self.kind_last}>{kind}"))
            if self.open_from is None:
                self.open_from = len(self.stalls) - 1
        self.t_last, self.c_last, self.allow, self.kind_last = t, c, 0.0, kind

    def gc_callback(self, phase: str, info: dict[str, Any]) -> None:
        if phase == "start":
            self._gc_t = time.perf_counter()
            return
        d = time.perf_counter() - self._gc_t
        if not self.active:
            return
        self.gc_n += 1
        self.gc_total += d
        self.gc_max = max(self.gc_max, d)
        if d > GC_LONG_S:
            now = time.time()
            self.gc_long.append((now - d, now))


class ProbeObserver(RunObserver):
    """The probe on the gateway's public measurement hooks (`gateway.observer.RunObserver`): it
    checkpoints every poll, node sample, tick, control step and wait, counts the nodes' late
    demands and demand time-outs, and closes a stall's episode once the nodes caught up."""

    def __init__(self, probe: Probe) -> None:
        self.probe = probe

    def checkpoint(self, where: str) -> None:
        p = self.probe
        if where == "poll":
            p.iterations += 1
            p.mark("poll")
            p.t_poll = p.t_last
            p.poll_lag = 0.0
        elif where == "polled":
            p.mark("polled")
            if p.open_from is not None and p.poll_lag < DT:
                for s in p.stalls[p.open_from :]:
                    s.caught = p.t_poll
                p.open_from = None
        else:
            p.mark(where)

    def waiting(self, seconds: float) -> None:
        self.probe.allow = seconds  # the time the loop means to wait is not a stall

    def node_sample(self, node_id: int, t: float, demand_timed_out: bool, late_demand: bool) -> None:
        p = self.probe
        p.poll_lag = max(p.poll_lag, time.monotonic() - t)
        if demand_timed_out:
            p.demand_timeouts += p.active
        if late_demand and p.active:
            p.node_late.append(time.time())

    def control_step(self, node_id: int, rx: float, tx: float, missed: int, answered: bool) -> None:
        if self.probe.active:
            self.probe.steps.setdefault(node_id, []).append((rx, tx, missed, answered))

    def loop_stopped(self, actuator: str, text: str) -> None:
        if self.probe.active and "the gateway stops" not in text:
            self.probe.loop_stops.append(text)


# --- CPU of the process, its children and the machine -------------------------------------------

_HZ = os.sysconf("SC_CLK_TCK")


def processes() -> dict[int, tuple[int, float]]:
    """Every process now: pid -> (parent pid, user + system CPU time so far [s])."""
    out: dict[int, tuple[int, float]] = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            out[int(d.name)] = (int(fields[1]), (int(fields[11]) + int(fields[12])) / _HZ)
    return out


def descendants(procs: dict[int, tuple[int, float]]) -> set[int]:
    """This process's descendants (the Rerun view and its server)."""
    found: set[int] = set()
    todo = [os.getpid()]
    while todo:
        me = todo.pop()
        kids = [pid for pid, (pp, _) in procs.items() if pp == me]
        found.update(kids)
        todo += kids
    return found


def cpu_split(
    before: dict[int, tuple[int, float]], after: dict[int, tuple[int, float]]
) -> tuple[float, float]:
    """CPU time between two snapshots [s] of our children, and of every other process.

    Processes that started and ended between the snapshots are not seen.
    """
    kids = descendants(after) | descendants(before)
    me = os.getpid()
    ours = others = 0.0
    for pid, (_, cpu) in after.items():
        d = cpu - before.get(pid, (0, 0.0))[1]
        if pid in kids:
            ours += d
        elif pid != me:
            others += d
    return ours, others


def end_leftovers(pids: set[int]) -> None:
    """Terminate the Rerun server processes among ``pids`` that outlived the view's close.

    ``RerunView.close`` terminates the ``python -m rerun`` it started, which leaves the ``rerun``
    binary that one started running, orphaned; these are ours, so we end them.
    """
    for pid in pids:
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            if any(part.endswith(b"rerun") for part in cmd[:1]) and b"--serve-web" in cmd:
                os.kill(pid, signal.SIGTERM)
        except (OSError, ProcessLookupError):
            continue


def steal_time() -> float:
    """Steal time the guest kernel has counted so far [s] (/proc/stat)."""
    return int(Path("/proc/stat").read_text().split(maxsplit=9)[8]) / _HZ
