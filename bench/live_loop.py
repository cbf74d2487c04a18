"""Live loop benchmark: 4 actuators in closed loop at 1 kHz over CAN, in wall-clock time.

Run: ``.venv/bin/python bench/live_loop.py [--seconds 30] [--quick] [--configs spin/off,...]
[--no-serve] [--profile] [--json F]``; about 3 minutes, ``--quick`` (5 s each) about 1.

The issue's target: at 1 kHz live on this machine the loop misses fewer than 1 % of its
deadlines with 4 actuators. Four simulated actuators (`gateway.sim.SimulatedNode`, healthy
reference, node ids 0-3) and the gateway (`gateway.service.GatewayService` with
`gateway.control.LiveLoops`, default `LoopConfig`: 1 mm steps every 4 s) meet on a python-can
``virtual`` bus and run in one thread with `gateway.runtime.run_realtime`, built by the product's
own composition root (`gateway.app.Gateway`) as ``ema gateway --simulate 4 --closed-loop all``
builds them; no perturbation tests, no backend. Each configuration
(wait = sleep or spin; Rerun view off, ``save:FILE.rrd`` or ``serve`` in its child process)
warms up until the four loops run, then is measured for ``--seconds``:

* **Gateway side**, per control step: lateness = demand send time - feedback reception time
  (of the demands sent); a missed deadline is lateness over one period, a next feedback that
  arrived before the demand left, or a stale feedback left unanswered because a newer one was
  waiting (the gateway's own count, `LoopTiming.missed`); the period between feedbacks (mean,
  std = jitter); the loop's compute time.
* **Node side**: samples whose demand did not arrive before the next sample
  (``late_demands / controlled_samples``, summed over the nodes); drive-offs on the node's
  demand time-out, loops the gateway stopped, FDIA sensor flags raised.
* **Machine stalls**, seen from the loop itself (no watchdog thread): the wall time of every
  checkpoint of the loop (each node sample, each control step, the ends of each poll, tick and
  wait). None of our work between two checkpoints takes 0.5 ms, so a longer gap (beyond the
  wait the loop asked for) is time the process did not run: the VM descheduled by its host
  ("frozen": the thread's CPU clock ran on), the guest running something else ("preempted"),
  a wait that ended late ("wait"), or a garbage collection (told apart by `gc.callbacks`: our
  software). Stalls are the gaps over 2 ms; the shorter ones are counted apart. A gap's
  *shadow* lasts until the simulated nodes have caught up with real time; misses in a shadow,
  and the run of consecutive misses of that actuator continuing it, are the machine's. Misses
  outside the shadows of the stalls, and outside those of every gap ("while the loop ran": our
  software only), are reported with the lateness of the demands sent while the loop ran.
* **CPU**: this process's CPU time per wall second (all its threads), the Rerun view's
  processes', every other process's (the machine's other load), and the guest's steal time.

The probe (`ProbeObserver`, on the gateway's public measurement hooks,
`gateway.observer.RunObserver`) adds about 1 us per checkpoint. Last, the **software budget**:
the same four loops and nodes in simulated time (`gateway.runtime.run_simulated`: no waiting, no
stalls), CPU per 1 ms period; with ``--profile``, where that CPU goes (cProfile). ``--gc-freeze``
and ``--view-nice N`` try changes the product does not make. Leftover ``rerun`` servers of
``serve`` runs are ended.

``--starve sigstop|hog|both`` measures the degraded mode instead (`gateway.control.DeadlineHealth`):
the four loops on the real clock while a child process stops this one with SIGSTOP for
``--burst-ms`` (50-200 ms) every 0.5-1.5 s and lets it go with SIGCONT, or while one spinning
process per CPU hogs the machine; each with the degraded mode and without it
(``HealthLimits(degrade=False)``). It prints the missed deadlines, the loop-seconds degraded, the
FDIA sensor flags (no fault is injected: every flag is false) and how far the actuators went
beyond their profile's range.
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import json
import logging
import os
import pstats
import random
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

os.environ.setdefault("RERUN_ANALYTICS", "0")

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from gateway.app import Gateway, GatewayPlan
from gateway.can.protocol import Protocol
from gateway.clock import SimClock
from gateway.control import HealthLimits, LiveLoops, LoopConfig, LoopTiming
from gateway.observer import RunObserver
from gateway.service import ServiceConfig
from gateway.settings import GatewaySettings
from gateway.sim import NodeConfig

PROTO = Protocol.load()
N_ACTUATORS = 4
DT = 1e-3  # the nodes' control period [s]
STALL_S = 2e-3  # a gap longer than this between two checkpoints of the loop is a stall [s]
GAP_S = 0.5e-3  # gaps longer than this are kept too: none of our work between checkpoints is as long [s]
GC_LONG_S = 0.25e-3  # garbage collections longer than this are kept, to tell them from stalls [s]
SETTLE_S = 0.2  # between the snapshot of the machine's CPU times (slow) and the measurement [s]
WARMUP_S = 1.0  # after the four loops run, before the measurement [s]
BOUNDS_MS = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 10.0)  # the lateness distribution's bins [ms]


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


class _LogCounter(logging.Handler):
    """Takes the gateway's log off the terminal; counts the FDIA flags it reports."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.flags = 0

    def emit(self, record: logging.LogRecord) -> None:
        if "sensor fault flagged" in record.getMessage():
            self.flags += 1


@contextmanager
def quiet_gateway_log(counter: _LogCounter) -> Iterator[None]:
    """The gateway's warnings go to ``counter`` for the duration."""
    logger = logging.getLogger("gateway")
    saved = (logger.level, logger.propagate)
    logger.addHandler(counter)
    logger.setLevel(logging.WARNING)
    logger.propagate = False
    try:
        yield
    finally:
        logger.removeHandler(counter)
        logger.setLevel(saved[0])
        logger.propagate = saved[1]


# --- CPU of the process, its children and the machine -------------------------------------------

_HZ = os.sysconf("SC_CLK_TCK")


def _processes() -> dict[int, tuple[int, float]]:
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


def _ours(procs: dict[int, tuple[int, float]]) -> set[int]:
    """This process's descendants (the Rerun view and its server)."""
    found: set[int] = set()
    todo = [os.getpid()]
    while todo:
        me = todo.pop()
        kids = [pid for pid, (pp, _) in procs.items() if pp == me]
        found.update(kids)
        todo += kids
    return found


def _cpu_split(
    before: dict[int, tuple[int, float]], after: dict[int, tuple[int, float]]
) -> tuple[float, float]:
    """CPU time between two snapshots [s] of our children, and of every other process.

    Processes that started and ended between the snapshots are not seen.
    """
    kids = _ours(after) | _ours(before)
    me = os.getpid()
    ours = others = 0.0
    for pid, (_, cpu) in after.items():
        d = cpu - before.get(pid, (0, 0.0))[1]
        if pid in kids:
            ours += d
        elif pid != me:
            others += d
    return ours, others


def _end_leftovers(pids: set[int]) -> None:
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


def _steal() -> float:
    """Steal time the guest kernel has counted so far [s] (/proc/stat)."""
    return int(Path("/proc/stat").read_text().split(maxsplit=9)[8]) / _HZ


# --- one configuration --------------------------------------------------------------------------


@dataclass
class Result:
    """The figures of one configuration (times in seconds)."""

    name: str
    wall: float
    iterations: int
    steps: int
    missed: int
    unanswered: int
    lateness: np.ndarray
    period_mean: float
    period_std: float
    compute_mean: float
    node_samples: int
    node_late: int
    node_late_outside: int
    demand_timeouts: int
    fdia_flags: int
    loop_stops: list[str]
    stalls: list[Stall]
    misses_outside: int
    misses_outside_any: int  # outside the shadows of every gap over GAP_S: while the loop ran
    lateness_running: np.ndarray  # of the demands sent outside those
    gc_n: int
    gc_total: float
    gc_max: float
    cpu: float
    cpu_children: float
    cpu_other: float
    steal: float
    rrd_bytes: int | None
    probe: Probe = field(repr=False, default_factory=Probe)


def _windows(stalls: list[Stall], longer_than: float) -> list[tuple[float, float]]:
    """The shadows of the machine's stalls over ``longer_than`` [s], from a stall's start until the
    nodes caught up: merged, sorted."""
    merged: list[tuple[float, float]] = []
    chosen = (s for s in stalls if not s.gc and s.duration > longer_than)
    for a, b in sorted((s.start, max(s.end, s.caught)) for s in chosen):
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(b, merged[-1][1]))
        else:
            merged.append((a, b))
    return merged


def _in_windows(a: float, b: float, windows: list[tuple[float, float]], starts: np.ndarray) -> bool:
    """Whether [a, b] meets one of the disjoint sorted windows (``starts``: their starts)."""
    k = int(np.searchsorted(starts, b, side="right"))
    return k > 0 and windows[k - 1][1] >= a


@dataclass
class _Attribution:
    misses_outside: int  # gateway misses outside the stalls' shadows
    lateness: np.ndarray  # of every step whose demand was sent [s]
    lateness_quiet: np.ndarray  # of those outside the shadows [s]
    unanswered: int  # stale feedback (a newer one was there): stepped, no demand sent
    node_late_outside: int


def _attribute(probe: Probe, windows: list[tuple[float, float]]) -> _Attribution:
    """Sort the misses and the lateness into the stalls' shadows and the rest."""
    starts = np.array([w[0] for w in windows])
    outside = unanswered = 0
    late_all: list[float] = []
    late_quiet: list[float] = []
    for steps in probe.steps.values():
        chained = False
        for rx, tx, missed, answered in steps:
            shadow = _in_windows(rx - DT, tx, windows, starts) or (chained and missed > 0)
            chained = shadow and missed > 0
            if not shadow:
                outside += missed
            if answered:
                late_all.append(tx - rx)
                if not shadow:
                    late_quiet.append(tx - rx)
            else:
                unanswered += 1
    node_outside = sum(1 for t in probe.node_late if not _in_windows(t - DT, t, windows, starts))
    return _Attribution(outside, np.array(late_all), np.array(late_quiet), unanswered, node_outside)


@dataclass
class _Phase:
    measuring: bool = False
    ready_at: float = 0.0
    end: float = 0.0


@dataclass(frozen=True)
class Experiment:
    """Changes to try that the product does not make (all off: the product as it is)."""

    gc_freeze: bool = False  # gc.freeze() when the measurement starts
    view_nice: int = 0  # niceness of the Rerun view's processes

    def describe(self) -> str:
        parts = (["gc.freeze()"] if self.gc_freeze else []) + (
            [f"view at nice {self.view_nice}"] if self.view_nice else []
        )
        return ", ".join(parts) or "none"


def _gateway(
    channel: str,
    spool: Path,
    *,
    sim: bool = False,
    rerun: str = "off",
    spin: bool = False,
    seed: int = 0,
    loops: LoopConfig | None = None,
    clock: SimClock | None = None,
    observer: RunObserver | None = None,
    view: Any = None,
) -> Gateway:
    """The bench's gateway, built as ``ema gateway`` builds it (`gateway.app.Gateway`): four healthy
    reference actuators (node ids 0-3, noise seeds ``seed`` to ``seed + 3``) on a virtual bus, the
    live loops, no backend."""
    settings = GatewaySettings(can_interface="virtual", can_channel=channel, spool_dir=spool)
    fleet = tuple(NodeConfig(node_id=k, serial_number=k + 1, seed=seed + k) for k in range(N_ACTUATORS))
    plan = GatewayPlan(
        service=ServiceConfig(test_every_s=None),
        fleet=fleet,
        loops=loops or LoopConfig(),
        sim_time=sim,
        seed=seed,
        rerun=rerun,
        spin=spin,
        upload=False,
    )
    return Gateway(settings, plan, clock=clock, observer=observer, view=view)


def run_config(wait: str, view: str, seconds: float, seed: int, exp: Experiment = Experiment()) -> Result:
    """Run one configuration: ``wait`` sleep|spin, ``view`` off|save|serve."""
    name = f"{wait}/{view}"
    probe = Probe()
    ch = f"bench-live-{random.Random(seed).getrandbits(32):08x}-{name}"
    tmp = tempfile.TemporaryDirectory(prefix="ema-live-loop-")
    rrd = Path(tmp.name) / "live.rrd"
    rerun = "off" if view == "off" else "serve" if view == "serve" else f"save:{rrd}"
    gw = _gateway(
        ch,
        Path(tmp.name) / "spool",
        rerun=rerun,
        spin=wait == "spin",
        seed=seed,
        observer=ProbeObserver(probe),
    )
    if gw.view is not None and exp.view_nice:
        for pid in _ours(_processes()):
            os.setpriority(os.PRIO_PROCESS, pid, exp.view_nice)
    boot = gw.clock.monotonic()
    nodes, loops = gw.nodes, gw.loops
    assert loops is not None
    phase = _Phase()
    counter = _LogCounter()
    base: dict[str, Any] = {}

    def stop() -> bool:
        now = time.monotonic()
        if phase.measuring:
            return now >= phase.end
        if now - boot > 30.0:
            raise RuntimeError(f"{name}: the four loops did not start within 30 s")
        running = sum(lp.state == "running" for lp in loops.loops.values())
        if running < N_ACTUATORS:
            return False
        if not phase.ready_at:
            phase.ready_at = now
        if now - phase.ready_at < WARMUP_S:
            return False
        if not base:  # the CPU times first: reading /proc holds the loop up for some ms
            base["procs"] = _processes()
            base["steal"] = _steal()
            base["cpu"] = time.process_time()
            base["wall"] = time.monotonic()
            return False
        if now - base["wall"] < SETTLE_S:
            return False
        for lp in loops.loops.values():  # the measurement starts now
            lp.timing = LoopTiming(lp.dt)
        base["nodes"] = [(n.late_demands, n.controlled_samples) for n in nodes]
        probe.reset()
        counter.flags = 0
        if exp.gc_freeze:
            gc.freeze()
        phase.measuring, phase.end = True, now + seconds
        return False

    gc.callbacks.append(probe.gc_callback)
    try:
        with quiet_gateway_log(counter):
            gw.run(stop)
    finally:
        gc.callbacks.remove(probe.gc_callback)  # frozen objects stay so (gc.unfreeze() costs a long GC)
        probe.active = False
    wall = time.monotonic() - base["wall"]
    cpu = time.process_time() - base["cpu"]
    cpu_kids, cpu_others = _cpu_split(base["procs"], _processes())
    steal = _steal() - base["steal"]
    servers = _ours(_processes()) if gw.view is not None else set()
    gw.close()
    rrd_bytes = None
    if view != "off":
        _end_leftovers(servers)
        rrd_bytes = rrd.stat().st_size if rrd.exists() else None
    tmp.cleanup()

    for s in probe.stalls:
        s.caught = s.caught or s.end
        s.gc = any(min(b, s.end) - max(a, s.start) > 0.5 * s.duration for a, b in probe.gc_long)
    att = _attribute(probe, _windows(probe.stalls, STALL_S))
    att_any = _attribute(probe, _windows(probe.stalls, GAP_S))
    timings = [lp.timing for lp in loops.loops.values() if lp.timing is not None]
    periods = np.concatenate([np.diff([step[0] for step in st]) for st in probe.steps.values()])
    late = sum(n.late_demands - b[0] for n, b in zip(nodes, base["nodes"], strict=True))
    samples = sum(n.controlled_samples - b[1] for n, b in zip(nodes, base["nodes"], strict=True))
    steps = sum(t.steps for t in timings)
    return Result(
        name=name,
        wall=wall,
        iterations=probe.iterations,
        steps=steps,
        missed=sum(t.missed for t in timings),
        unanswered=att.unanswered,
        lateness=att.lateness,
        period_mean=float(periods.mean()) if periods.size else 0.0,
        period_std=float(periods.std()) if periods.size else 0.0,
        compute_mean=sum(t.summary().compute_mean * t.steps for t in timings) / max(1, steps),
        node_samples=samples,
        node_late=late,
        node_late_outside=att.node_late_outside,
        demand_timeouts=probe.demand_timeouts,
        fdia_flags=counter.flags,
        loop_stops=probe.loop_stops,
        stalls=probe.stalls,
        misses_outside=att.misses_outside,
        misses_outside_any=att_any.misses_outside,
        lateness_running=att_any.lateness_quiet,
        gc_n=probe.gc_n,
        gc_total=probe.gc_total,
        gc_max=probe.gc_max,
        cpu=cpu / wall,
        cpu_children=cpu_kids / wall,
        cpu_other=cpu_others / wall,
        steal=steal / wall,
        rrd_bytes=rrd_bytes,
        probe=probe,
    )


# --- report -------------------------------------------------------------------------------------


def _pct(n: float, d: float) -> float:
    return 100.0 * n / d if d else 0.0


def _q_ms(x: np.ndarray, q: float) -> float:
    return 1e3 * float(np.quantile(x, q)) if x.size else 0.0


def report(results: list[Result]) -> None:
    """Print the tables."""
    print(
        "\n1. gateway side: control steps, missed deadlines (stale: a newer feedback was waiting, no demand"
        "\n   sent; counted missed), lateness of the demands sent [ms], period [ms], compute [us]"
    )
    print(
        f"   {'config':<12} {'steps':>7} {'missed':>7} {'%':>6} {'stale':>6}  {'p50':>6} {'p90':>6} "
        f"{'p99':>6} {'p99.9':>7} {'max':>7}  {'period':>7} {'jitter':>7}  {'compute':>7}"
    )
    for r in results:
        x = r.lateness
        print(
            f"   {r.name:<12} {r.steps:>7} {r.missed:>7} {_pct(r.missed, r.steps):>6.2f} {r.unanswered:>6}  "
            f"{_q_ms(x, 0.5):>6.3f} {_q_ms(x, 0.9):>6.3f} {_q_ms(x, 0.99):>6.3f} {_q_ms(x, 0.999):>7.2f} "
            f"{1e3 * x.max() if x.size else 0:>7.1f}  {1e3 * r.period_mean:>7.4f} "
            f"{1e3 * r.period_std:>7.3f}  {1e6 * r.compute_mean:>7.1f}"
        )
    bins = "  ".join(f"<={b:g}" for b in BOUNDS_MS)
    print(
        f"\n2. lateness distribution: share of the demands sent [%] with lateness [ms] "
        f"{bins}  >{BOUNDS_MS[-1]:g}"
    )
    for r in results:
        counts = np.bincount(np.searchsorted(BOUNDS_MS, 1e3 * r.lateness), minlength=len(BOUNDS_MS) + 1)
        cells = "  ".join(f"{_pct(int(c), r.lateness.size):6.3f}" for c in counts)
        print(f"   {r.name:<12} {cells}")
    print(
        "\n3. machine stalls: gaps > 2 ms in the loop's checkpoints (beyond the waits it asked for): count,"
        "\n   total, max [ms]; wait = woken late, frozen = descheduled while running (the thread's CPU clock"
        "\n   ran on: the VM), preempted = not running (CPU clock stopped: the guest ran something else);"
        "\n   shorter gaps 0.5-2 ms; share of the wall time lost in all gaps; steal time per /proc/stat;"
        "\n   garbage collections (count, total, max, and gaps they explain: our software)"
    )
    print(
        f"   {'config':<12} {'stalls':>6} {'total':>7} {'max':>6}  {'wait':>4} {'frozen':>6} {'preempt':>7}  "
        f"{'gaps':>5} {'total':>6}  {'lost':>5}  {'steal':>5}  {'GCs':>4} {'total':>6} {'max':>5} {'gaps':>4}"
    )
    for r in results:
        big = [st for st in r.stalls if st.duration > STALL_S and not st.gc]
        small = [st for st in r.stalls if st.duration <= STALL_S and not st.gc]
        kinds = [st.kind for st in big]
        lost = sum(st.duration for st in r.stalls)
        print(
            f"   {r.name:<12} {len(big):>6} {1e3 * sum(st.duration for st in big):>7.1f} "
            f"{1e3 * max((st.duration for st in big), default=0.0):>6.1f}  {kinds.count('wait'):>4} "
            f"{kinds.count('frozen'):>6} {kinds.count('preempted'):>7}  {len(small):>5} "
            f"{1e3 * sum(st.duration for st in small):>6.1f}  {_pct(lost, r.wall):>4.1f}%  "
            f"{1e3 * r.steal * r.wall:>5.0f}  {r.gc_n:>4} {1e3 * r.gc_total:>6.1f} {1e3 * r.gc_max:>5.2f} "
            f"{sum(st.gc for st in r.stalls):>4}"
        )
    print(
        "\n4. whose misses: gateway misses outside the shadows of the stalls > 2 ms, and outside those of"
        "\n   every gap > 0.5 ms (misses while the loop ran: our software); node-side late demands (and"
        "\n   outside the stalls); lateness of the demands sent while the loop ran [ms]; drive-offs on the"
        "\n   node's demand time-out, loops stopped, FDIA sensor flags raised"
    )
    print(
        f"   {'config':<12} {'missed':>6} {'outside':>7} {'%':>6} {'running':>7} {'%':>6}  "
        f"{'node late':>15} {'%':>6} {'outside':>7}  {'p99':>5} {'p99.9':>5} {'max':>5}  "
        f"{'t-outs':>6} {'stops':>5} {'flags':>5}"
    )
    for r in results:
        q = r.lateness_running
        print(
            f"   {r.name:<12} {r.missed:>6} {r.misses_outside:>7} {_pct(r.misses_outside, r.steps):>6.3f} "
            f"{r.misses_outside_any:>7} {_pct(r.misses_outside_any, r.steps):>6.3f}  "
            f"{r.node_late:>6}/{r.node_samples:<8} {_pct(r.node_late, r.node_samples):>6.2f} "
            f"{r.node_late_outside:>7}  {_q_ms(q, 0.99):>5.2f} {_q_ms(q, 0.999):>5.2f} "
            f"{1e3 * q.max() if q.size else 0:>5.2f}  {r.demand_timeouts:>6} {len(r.loop_stops):>5} "
            f"{r.fdia_flags:>5}"
        )
    print("\n5. CPU [% of one core] over the measurement; loop iterations per second")
    print(f"   {'config':<12} {'process':>7} {'view':>6} {'others':>6} {'steal':>6}  {'iter/s':>7}  rrd")
    for r in results:
        rrd = f"{r.rrd_bytes / 1e6:.1f} MB" if r.rrd_bytes is not None else "-"
        print(
            f"   {r.name:<12} {100 * r.cpu:>7.1f} {100 * r.cpu_children:>6.1f} {100 * r.cpu_other:>6.1f} "
            f"{100 * r.steal:>6.1f}  {r.iterations / r.wall:>7.0f}  {rrd}"
        )
    for r in results:
        for text in r.loop_stops[:3]:
            print(f"   {r.name}: {text}")


@dataclass
class Budget:
    """CPU cost of one control period with the four loops, in simulated time (no waiting)."""

    periods: int
    steps: int
    cpu_s: float
    parts: list[tuple[str, float]]  # (what, share of the profiled time) with --profile
    top: list[str]  # the profile's heaviest functions by own time

    @property
    def per_period_us(self) -> float:
        return 1e6 * self.cpu_s / self.periods


# what a period's time goes to: (label, file suffix, function) cumulative times in the profile
_PARTS = (
    ("nodes: NodeHost.poll (samples, plant, Feedback encode, demand decode)", "gateway/sim/host.py", "poll"),
    ("  node sample SimulatedNode._step", "gateway/sim/node.py", "_step"),
    ("  plant ModelPlant.step", "gateway/sim/plant.py", "step"),
    ("gateway: GatewayService.tick", "gateway/service/service.py", "tick"),
    ("  control step LiveLoops.on_feedback", "gateway/control/loops.py", "on_feedback"),
    ("    observers + PIP ControlStep.step", "actuator/control/loop.py", "step"),
    ("  housekeeping LiveLoops.tick", "gateway/control/loops.py", "tick"),
    ("frames: Protocol.encode (cantools)", "gateway/can/protocol.py", "encode"),
    ("frames: Protocol.decode (cantools)", "gateway/can/protocol.py", "decode"),
    ("bus: VirtualBus.send (deepcopy per frame)", "can/interfaces/virtual.py", "send"),
    ("bus: VirtualBus recv", "can/bus.py", "recv"),
)


def budget(seconds: float, seed: int, profile: bool = False, top: int = 15) -> Budget:
    """The four loops in simulated time (`gateway.runtime.run_simulated`: a node sample, a tick a period)."""
    clock = SimClock(datetime(2025, 1, 1, tzinfo=UTC))
    ch = f"bench-live-sim-{seed}"
    with tempfile.TemporaryDirectory(prefix="ema-live-loop-") as tmp:
        gw = _gateway(ch, Path(tmp), sim=True, seed=seed, clock=clock)
        loops = gw.loops
        assert loops is not None
        counter = _LogCounter()
        with quiet_gateway_log(counter):
            running = lambda: sum(lp.state == "running" for lp in loops.loops.values()) == N_ACTUATORS  # noqa: E731
            gw.run(running, max_s=10.0)
            gw.run(lambda: False, max_s=WARMUP_S)
            steps0 = sum(lp.timing.steps for lp in loops.loops.values() if lp.timing is not None)
            prof = cProfile.Profile() if profile else None
            c0 = time.process_time()
            if prof is not None:
                prof.enable()
            t_sim = clock.monotonic()
            gw.run(lambda: False, max_s=seconds)
            sim = clock.monotonic() - t_sim
            if prof is not None:
                prof.disable()
            cpu = time.process_time() - c0
            steps = sum(lp.timing.steps for lp in loops.loops.values() if lp.timing is not None) - steps0
        gw.close()
    parts: list[tuple[str, float]] = []
    heaviest: list[str] = []
    if prof is not None:
        stats = pstats.Stats(prof)
        table: dict[tuple[str, int, str], tuple[Any, ...]] = stats.stats  # type: ignore[attr-defined]
        total = sum(v[2] for v in table.values())
        for label, suffix, func in _PARTS:
            cum = sum(v[3] for (f, _, fn), v in table.items() if f.endswith(suffix) and fn == func)
            parts.append((label, cum / total))
        for (f, line, fn), v in sorted(table.items(), key=lambda kv: -kv[1][2])[:top]:
            short = f.split("site-packages/")[-1].replace(str(Path(__file__).resolve().parents[1]) + "/", "")
            heaviest.append(f"{100 * v[2] / total:5.1f} %  {v[1]:>8} calls  {short}:{line}({fn})")
    return Budget(round(sim / DT), steps, cpu, parts, heaviest)


def report_budget(b: Budget, profiled: Budget | None) -> None:
    """Print the software budget and, if profiled, where it goes."""
    print(
        f"\n6. software budget, simulated time (no waits, no stalls): {b.periods} periods, {b.steps} control "
        f"steps:\n   {b.per_period_us:.0f} us CPU per 1 ms period for {N_ACTUATORS} actuators "
        f"({100 * b.per_period_us / (1e6 * DT):.0f} % of the period; "
        f"{b.per_period_us / N_ACTUATORS:.0f} us per actuator, nodes' simulation included)"
    )
    if profiled is None:
        return
    print("   where it goes (cProfile, shares of the profiled time; parts overlap as they nest):")
    for label, share in profiled.parts:
        print(f"   {100 * share:5.1f} %  ~{share * b.per_period_us:4.0f} us/period  {label}")
    print("   heaviest functions by own time:")
    for line in profiled.top:
        print(f"   {line}")


# --- starvation: SIGSTOP bursts or a CPU hog, with and without the degraded mode ----------------

# A child that stops this process (SIGSTOP) for 50-200 ms every 0.5-1.5 s, and always lets it go.
_STOPPER = """
import os, random, signal, sys, time
pid, seed, lo, hi = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3]), float(sys.argv[4])
rng = random.Random(seed)
bursts = 0
try:
    while True:
        time.sleep(rng.uniform(0.5, 1.5))
        os.kill(pid, signal.SIGSTOP)
        time.sleep(rng.uniform(lo, hi))
        os.kill(pid, signal.SIGCONT)
        bursts += 1
        print(bursts, flush=True)
except (KeyboardInterrupt, ProcessLookupError):
    pass
finally:
    try:
        os.kill(pid, signal.SIGCONT)
    except ProcessLookupError:
        pass
"""
_HOG = "while True: pass"
# the degraded mode out of reach: the loop as it was before it had one
UNGUARDED = HealthLimits(degrade=False)


class _Track:
    """A loop view that keeps, per step, the position demand and reading, and the degraded state."""

    def __init__(self, loops: list[LiveLoops]) -> None:
        self.loops = loops
        self.rows: dict[str, list[tuple[float, float, bool]]] = {}

    def add_actuator(self, actuator: str) -> None:
        self.rows.setdefault(actuator, [])

    def record(self, actuator: str, t: float, x_demand: float, reading: Any, out: Any) -> None:
        lp = next(lp for lp in self.loops[0].loops.values() if lp.name == actuator)
        degraded = lp.health is not None and lp.health.degraded
        self.rows[actuator].append((x_demand, reading[2], degraded))

    def record_timing(
        self, actuator: str, t: float, period_s: float, lateness_s: float, compute_s: float
    ) -> None:
        pass

    def event(self, actuator: str, t: float, text: str, level: str = "INFO") -> None:
        pass


@dataclass
class Starved:
    """The figures of one starved run."""

    name: str
    wall: float
    bursts: int
    steps: int
    missed: int
    degraded_s: float  # loop-seconds degraded, summed over the loops
    episodes: int
    flags: int  # FDIA sensor flags raised (none is injected: all false)
    excursion: float  # largest distance of the position outside the profile's range [m]
    stops: int


def run_starved(kind: str, guarded: bool, seconds: float, seed: int, burst: tuple[float, float]) -> Starved:
    """Four loops on the real clock, starved by ``kind`` (sigstop | hog), with the degraded mode or not."""
    name = f"{kind}/{'degraded mode' if guarded else 'unguarded'}"
    ch = f"bench-starve-{random.Random(seed).getrandbits(32):08x}-{kind}-{guarded}"
    holder: list[LiveLoops] = []
    track = _Track(holder)
    config = LoopConfig() if guarded else LoopConfig(health=UNGUARDED)
    stops: list[str] = []
    tmp = tempfile.TemporaryDirectory(prefix="ema-live-starve-")
    gw = _gateway(ch, Path(tmp.name) / "spool", seed=seed, loops=config, view=track)
    boot = gw.clock.monotonic()
    loops = gw.loops
    assert loops is not None
    holder.append(loops)
    counter = _LogCounter()
    child: subprocess.Popen[str] | None = None
    hogs: list[subprocess.Popen[bytes]] = []
    phase: dict[str, float] = {}

    def stop() -> bool:
        nonlocal child
        now = time.monotonic()
        if "end" in phase:
            return now >= phase["end"]
        if now - boot > 30.0:
            raise RuntimeError(f"{name}: the four loops did not start within 30 s")
        if sum(lp.state == "running" for lp in loops.loops.values()) < N_ACTUATORS:
            return False
        for lp in loops.loops.values():  # the measurement starts now
            lp.timing = LoopTiming(lp.dt)
        for rows in track.rows.values():
            rows.clear()
        counter.flags = 0
        if kind == "sigstop":
            args = [str(os.getpid()), str(seed), str(burst[0]), str(burst[1])]
            child = subprocess.Popen(
                [sys.executable, "-c", _STOPPER, *args], stdout=subprocess.PIPE, text=True
            )
        else:
            hogs.extend(subprocess.Popen([sys.executable, "-c", _HOG]) for _ in range(os.cpu_count() or 2))
        phase["start"], phase["end"] = now, now + seconds
        return False

    try:
        with quiet_gateway_log(counter):
            gw.run(stop)
    finally:
        bursts = 0
        if child is not None:
            child.send_signal(signal.SIGINT)  # it sends SIGCONT on its way out
            out, _ = child.communicate(timeout=10)
            bursts = len(out.split())
        for h in hogs:
            h.terminate()
            h.wait(timeout=10)
    wall = time.monotonic() - phase["start"]
    for lp in loops.loops.values():
        if lp.state != "running":
            stops.append(lp.name)
    timings = [lp.timing for lp in loops.loops.values() if lp.timing is not None]
    healths = [lp.health for lp in loops.loops.values() if lp.health is not None]
    lo, hi = min(0.0, config.setpoint.amplitude_m), max(0.0, config.setpoint.amplitude_m)
    out_of_range = [max(x - hi, lo - x, 0.0) for rows in track.rows.values() for _, x, _ in rows]
    gw.close()
    tmp.cleanup()
    return Starved(
        name=name,
        wall=wall,
        bursts=bursts if kind == "sigstop" else len(hogs),
        steps=sum(t.steps for t in timings),
        missed=sum(t.missed for t in timings),
        degraded_s=sum(h.degraded_samples for h in healths) * DT,
        episodes=sum(h.episodes for h in healths),
        flags=counter.flags,
        excursion=max(out_of_range, default=0.0),
        stops=len(stops),
    )


def report_starved(results: list[Starved]) -> None:
    """Print the starvation table."""
    print(
        "\nstarved loops: 4 healthy actuators (no sensor fault injected: every flag is false); bursts:"
        "\n   SIGSTOPs of this process (sigstop) or hog processes (hog); missed deadlines; loop-seconds"
        "\n   degraded (of 4 x the run) and episodes; FDIA sensor flags; the largest distance of the"
        "\n   position outside the profile's range (0-1 mm; a step overshoots 0.16 mm) [mm]; loops not"
        "\n   running at the end"
    )
    print(
        f"   {'run':<26} {'wall s':>6} {'bursts':>6} {'steps':>7} {'missed':>7} {'%':>6}  "
        f"{'degraded s':>10} {'%':>5} {'episodes':>8}  {'flags':>5}  {'out mm':>6}  {'off':>3}"
    )
    for r in results:
        print(
            f"   {r.name:<26} {r.wall:>6.1f} {r.bursts:>6} {r.steps:>7} {r.missed:>7} "
            f"{_pct(r.missed, r.steps):>6.2f}  {r.degraded_s:>10.2f} "
            f"{_pct(r.degraded_s, N_ACTUATORS * r.wall):>5.1f} {r.episodes:>8}  {r.flags:>5}  "
            f"{1e3 * r.excursion:>6.2f}  {r.stops:>3}"
        )


CONFIGS: tuple[tuple[str, str], ...] = (
    ("sleep", "off"),
    ("spin", "off"),
    ("sleep", "save"),
    ("spin", "save"),
    ("spin", "serve"),
)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=30.0, help="measured time per configuration (30 s)")
    parser.add_argument("--quick", action="store_true", help="5 s per configuration (a smoke run)")
    parser.add_argument("--no-serve", action="store_true", help="skip the configuration with a Rerun server")
    parser.add_argument(
        "--configs",
        default=",".join(f"{w}/{v}" for w, v in CONFIGS),
        help="comma list of WAIT/VIEW to run, WAIT sleep|spin, VIEW off|save|serve (all five)",
    )
    parser.add_argument(
        "--profile", action="store_true", help="also say where a period's CPU goes (cProfile, simulated time)"
    )
    parser.add_argument(
        "--gc-freeze", action="store_true", help="experiment: gc.freeze() when the measurement starts"
    )
    parser.add_argument(
        "--view-nice", type=int, default=0, help="experiment: run the Rerun view's processes at this niceness"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of the nodes' sensor noise (0)")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    parser.add_argument(
        "--starve",
        choices=("sigstop", "hog", "both"),
        help="instead: starve the loops (SIGSTOP bursts from a child, or a CPU hog of one spinning "
        "process per CPU) with the degraded mode and without it, and compare",
    )
    parser.add_argument(
        "--burst-ms", default="50,200", help="--starve sigstop: range of the stops' lengths [ms] (50,200)"
    )
    args = parser.parse_args()
    seconds = 5.0 if args.quick else args.seconds
    if args.starve:
        lo, _, hi = args.burst_ms.partition(",")
        try:
            burst = (float(lo) / 1e3, float(hi or lo) / 1e3)
        except ValueError:
            parser.error(f"--burst-ms takes LO,HI in ms, got {args.burst_ms!r}")
        kinds = ("sigstop", "hog") if args.starve == "both" else (args.starve,)
        load = os.getloadavg()
        print(
            f"starved live loops: {N_ACTUATORS} actuators at 1 kHz, {seconds:g} s per run; "
            f"{os.cpu_count()} CPUs, load {load[0]:.2f} {load[1]:.2f} at start; "
            f"stops of {1e3 * burst[0]:g}-{1e3 * burst[1]:g} ms"
        )
        starved = []
        for kind in kinds:
            for guarded in (False, True):
                sr = run_starved(kind, guarded, seconds, args.seed, burst)
                print(f"   {sr.name}: {sr.flags} false flag(s), {sr.episodes} degraded", flush=True)
                starved.append(sr)
        report_starved(starved)
        if args.json:
            args.json.write_text(json.dumps([vars(x) for x in starved], indent=2))
        return 0
    configs = []
    for item in args.configs.split(","):
        wait, _, view = item.strip().partition("/")
        if wait not in ("sleep", "spin") or view not in ("off", "save", "serve"):
            parser.error(
                f"--configs item {item!r} is not WAIT/VIEW with WAIT sleep|spin, VIEW off|save|serve"
            )
        if not (args.no_serve and view == "serve"):
            configs.append((wait, view))
    exp = Experiment(args.gc_freeze, args.view_nice)
    load = os.getloadavg()
    print(
        f"live loop: {N_ACTUATORS} actuators at 1 kHz in closed loop over a virtual CAN bus, "
        f"{seconds:g} s per configuration; {os.cpu_count()} CPUs, load {load[0]:.2f} {load[1]:.2f} at start; "
        f"experiments: {exp.describe()}"
    )
    results = []
    for wait, view in configs:
        r = run_config(wait, view, seconds, args.seed, exp)
        print(
            f"   {r.name:<12} {r.steps} steps, {r.missed} missed ({_pct(r.missed, r.steps):.2f} %), "
            f"{sum(st.duration > STALL_S for st in r.stalls)} stalls > 2 ms, {r.misses_outside} misses "
            f"outside them, {r.misses_outside_any} while the loop ran",
            flush=True,
        )
        results.append(r)
    report(results)
    report_budget(budget(10.0, args.seed), budget(5.0, args.seed, profile=True) if args.profile else None)
    if args.json:
        figures = [
            {
                "config": r.name,
                "steps": r.steps,
                "missed": r.missed,
                "misses_outside_stalls": r.misses_outside,
                "misses_while_running": r.misses_outside_any,
                "lateness_ms": {f"p{q * 100:g}": _q_ms(r.lateness, q) for q in (0.5, 0.9, 0.99, 0.999, 1.0)},
                "period_mean_ms": 1e3 * r.period_mean,
                "period_std_ms": 1e3 * r.period_std,
                "node_late": r.node_late,
                "node_samples": r.node_samples,
                "stalls": sum(st.duration > STALL_S for st in r.stalls),
                "gap_total_ms": 1e3 * sum(st.duration for st in r.stalls),
                "cpu_process": r.cpu,
                "cpu_view": r.cpu_children,
            }
            for r in results
        ]
        args.json.write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
