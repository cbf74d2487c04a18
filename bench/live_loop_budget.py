"""The software budget of ``bench/live_loop.py``: the four loops in simulated time, CPU per period.

No waiting and no stalls (`gateway.runtime.run_simulated`); with ``profile``, where a period's
CPU goes (cProfile).
"""

from __future__ import annotations

import cProfile
import pstats
import tempfile
import time
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from bench.live_loop_rig import DT, N_ACTUATORS, WARMUP_S, LogCounter, build_gateway, quiet_gateway_log
from gateway.clock import SimClock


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
        gw = build_gateway(ch, Path(tmp), sim=True, seed=seed, clock=clock)
        loops = gw.loops
        assert loops is not None
        counter = LogCounter()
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
