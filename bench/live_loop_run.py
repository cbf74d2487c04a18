"""One configuration of ``bench/live_loop.py``: the four loops on the real clock, measured.

`run_config` warms the loops up, measures them for the given time with the probe
(`bench.live_loop_probe`), and sorts the misses and the lateness into the shadows of the
machine's stalls and the rest (`Result`).
"""

from __future__ import annotations

import gc
import os
import random
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bench.live_loop_probe import (
    Probe,
    ProbeObserver,
    Stall,
    cpu_split,
    descendants,
    end_leftovers,
    processes,
    steal_time,
)
from bench.live_loop_rig import (
    DT,
    GAP_S,
    N_ACTUATORS,
    SETTLE_S,
    STALL_S,
    WARMUP_S,
    LogCounter,
    build_gateway,
    quiet_gateway_log,
)
from gateway.control import LoopTiming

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


def run_config(wait: str, view: str, seconds: float, seed: int, exp: Experiment = Experiment()) -> Result:
    """Run one configuration: ``wait`` sleep|spin, ``view`` off|save|serve."""
    name = f"{wait}/{view}"
    probe = Probe()
    ch = f"bench-live-{random.Random(seed).getrandbits(32):08x}-{name}"
    tmp = tempfile.TemporaryDirectory(prefix="ema-live-loop-")
    rrd = Path(tmp.name) / "live.rrd"
    rerun = "off" if view == "off" else "serve" if view == "serve" else f"save:{rrd}"
    gw = build_gateway(
        ch,
        Path(tmp.name) / "spool",
        rerun=rerun,
        spin=wait == "spin",
        seed=seed,
        observer=ProbeObserver(probe),
    )
    if gw.view is not None and exp.view_nice:
        for pid in descendants(processes()):
            os.setpriority(os.PRIO_PROCESS, pid, exp.view_nice)
    boot = gw.clock.monotonic()
    nodes, loops = gw.nodes, gw.loops
    assert loops is not None
    phase = _Phase()
    counter = LogCounter()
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
            base["procs"] = processes()
            base["steal"] = steal_time()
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
    cpu_kids, cpu_others = cpu_split(base["procs"], processes())
    steal = steal_time() - base["steal"]
    servers = descendants(processes()) if gw.view is not None else set()
    gw.close()
    rrd_bytes = None
    if view != "off":
        end_leftovers(servers)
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
