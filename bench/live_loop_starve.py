"""The starved loops of ``bench/live_loop.py --starve``: the degraded mode under SIGSTOPs or a CPU hog.

The four loops on the real clock while a child process stops this one with SIGSTOP in bursts, or
while one spinning process per CPU hogs the machine; each with the degraded mode
(`gateway.control.DeadlineHealth`) and without it.
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bench.live_loop_rig import DT, N_ACTUATORS, LogCounter, build_gateway, pct, quiet_gateway_log
from gateway.control import HealthLimits, LiveLoops, LoopConfig, LoopTiming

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
    gw = build_gateway(ch, Path(tmp.name) / "spool", seed=seed, loops=config, view=track)
    boot = gw.clock.monotonic()
    loops = gw.loops
    assert loops is not None
    holder.append(loops)
    counter = LogCounter()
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
            f"{pct(r.missed, r.steps):>6.2f}  {r.degraded_s:>10.2f} "
            f"{pct(r.degraded_s, N_ACTUATORS * r.wall):>5.1f} {r.episodes:>8}  {r.flags:>5}  "
            f"{1e3 * r.excursion:>6.2f}  {r.stops:>3}"
        )
