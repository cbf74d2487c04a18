"""A live loop that cannot keep its period (gateway.control.DeadlineHealth): degraded, not accusing.

The starvation is deliberate and deterministic, on simulated time over the virtual bus (the rig of
tests/gateway/test_live_loop.py): the gateway's tick is held back for bursts of 50-200 ms while the
nodes keep their clock (frames queue on the bus, as in a gateway process stopped by SIGSTOP with the
drives outside it), or the nodes are held too and catch up at once (the whole process stopped, as
the in-process simulation of ``ema gateway --simulate`` is), or the gateway ticks at random late
times for seconds (a CPU hog). The actuators have no sensor fault. Oracles: the rule of
`HealthLimits` itself (counted by hand), the bursts' times, the demands on the bus, and the plant's
own position.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from gateway.can import protocol as wire
from gateway.control import DeadlineHealth, HealthLimits, LoopConfig
from tests.gateway.test_live_loop import LoopRig, Steps, node

BRAKE_BOUND_M = 0.3e-3  # travel allowed once the brake acts: it stops the shaft within ~40 ms [m]


class TimedSteps(Steps):
    """The test view, keeping the events' times."""

    def __init__(self) -> None:
        super().__init__()
        self.timed: list[tuple[float, str]] = []

    def event(self, actuator: str, t: float, text: str, level: str = "INFO") -> None:
        super().event(actuator, t, text, level)
        self.timed.append((t, text))


class Starvation:
    """Holds the gateway (and optionally the nodes) back on the rig's simulated clock.

    ``held(now)`` says whether the gateway may not run at ``now``; frames that arrive meanwhile
    wait and are handed over all together when it runs again.
    """

    def __init__(self, rig: LoopRig, held: Callable[[float], bool], nodes_too: bool = False) -> None:
        self.rig = rig
        self.held = held
        self.pending: list[Any] = []
        self.demands: list[tuple[float, tuple[int, float, float]]] = []  # (time, (mode, V, A)) sent
        tick, poll, send = rig.service.tick, rig.host.poll, rig.loops._send

        def starved_tick(frames: Any = ()) -> None:
            self.pending.extend(frames)
            if self.held(rig.clock.monotonic()):
                return
            batch, self.pending = self.pending, []
            tick(batch)

        def starved_poll(now: float) -> int:
            return 0 if self.held(now) else poll(now)

        def recorded_send(msg: Any) -> None:
            d = rig.proto.decode(msg)
            if d is not None and isinstance(d.payload, wire.ControlDemand):
                p = d.payload
                self.demands.append((rig.clock.monotonic(), (p.mode, p.voltage_demand, p.current_demand)))
            send(msg)

        rig.service.tick = starved_tick  # type: ignore[method-assign]
        rig.loops._send = recorded_send
        if nodes_too:
            rig.host.poll = starved_poll  # type: ignore[method-assign]


def bursts(spans: list[tuple[float, float]]) -> Callable[[float], bool]:
    """Held during each (start, length) [s, simulated clock]."""
    return lambda now: any(a <= now < a + d for a, d in spans)


@pytest.fixture
def rigs(tmp_path: Path) -> Iterator[Callable[..., LoopRig]]:
    """Rigs of one healthy node, with a view that keeps the events' times."""
    made: list[LoopRig] = []

    def make(config: LoopConfig | None = None) -> LoopRig:
        rig = LoopRig(tmp_path / f"rig{len(made)}", [node()], config=config)
        rig.view = rig.loops.view = TimedSteps()
        made.append(rig)
        return rig

    yield make
    for r in made:
        r.close()


def episodes(rig: LoopRig) -> list[tuple[float, float | None]]:
    """(degraded at, recovered at or None) in the view's time."""
    view = rig.view
    assert isinstance(view, TimedSteps)
    out: list[tuple[float, float | None]] = []
    for t, text in view.timed:
        if text.startswith("loop degraded"):
            out.append((t, None))
        elif text.startswith("loop recovered"):
            assert out and out[-1][1] is None, "a recovery without a degradation"
            out[-1] = (out[-1][0], t)
    return out


def view_time(rig: LoopRig, monotonic: float) -> float:
    """The view's time of a simulated-clock instant."""
    return monotonic + rig.clock.start.timestamp() - rig.loops._t0


def no_flags(c: dict[str, np.ndarray]) -> bool:
    return not (c["f_i"].any() or c["f_w"].any() or c["f_x"].any())


# --- the rule -------------------------------------------------------------------------------------


def test_the_health_rule_degrades_and_recovers_at_its_documented_limits() -> None:
    lim = HealthLimits(window=200, degrade_missed=0.2, degrade_wait_s=0.05, recover_samples=500,
                       recover_missed=0.05, recover_wait_s=0.02)  # fmt: skip
    h = DeadlineHealth(lim)
    for k in range(200):  # 40 of 200 missed: at the limit, not above it
        assert not h.step(0, int(k % 5 == 4), 0.0005)
    assert not h.degraded
    assert h.step(0, 1, 0.002)  # the 41st miss within the window
    assert h.degraded and h.reason.startswith("41 of the last 200 samples")
    # recovery: 500 samples degraded, at most 25 of the last 500 missed, none waited over 20 ms
    for k in range(499):
        assert not h.step(0, int(k < 10), 0.0005)
    assert h.step(0, 0, 0.0005) and not h.degraded
    assert h.episodes == 1 and h.degraded_samples == 500

    h = DeadlineHealth(lim)
    assert not h.step(0, 0, 0.050)  # a feedback that waited 50 ms: at the limit
    assert h.step(0, 0, 0.051) and h.degraded and "waited 51 ms" in h.reason
    for _ in range(300):
        h.step(0, 0, 0.0005)
    h.step(0, 0, 0.021)  # a wait over 20 ms restarts the recovery window
    for _ in range(499):
        assert not h.step(0, 0, 0.0005)
    assert h.step(0, 0, 0.0005) and not h.degraded

    h = DeadlineHealth(lim)
    assert not h.step(40, 0, 0.0005)  # 40 samples with no feedback (a gap) are 40 misses
    assert h.step(1, 0, 0.0005) and h.degraded
    with pytest.raises(ValueError, match="recover_missed <= degrade_missed"):
        HealthLimits(recover_missed=0.3)


# --- starved loops on simulated time ------------------------------------------------------------


@pytest.mark.parametrize("nodes_too", [False, True], ids=["gateway-stopped", "process-stopped"])
def test_a_starved_loop_degrades_lets_the_drive_hold_raises_no_flag_and_recovers(
    rigs: Callable[..., LoopRig], nodes_too: bool
) -> None:
    rig = rigs()
    spans = [(2.0, 0.08), (3.5, 0.15), (5.0, 0.2)]  # SIGSTOP-like bursts, under and over the watchdog
    starve = Starvation(rig, bursts(spans), nodes_too)
    rig.run(7.0)
    c = rig.view.columns()
    assert no_flags(c)  # not one sensor accused
    got = episodes(rig)
    assert len(got) == len(spans)
    for (a, d), (down, up) in zip(spans, got, strict=True):
        start, end = view_time(rig, a), view_time(rig, a + d)
        # degraded from the first sample of the burst (its feedback waited the whole burst) ...
        assert start <= down <= start + 2e-3
        # ... and recovered once the last 500 samples hold at most 25 misses and no wait over
        # 20 ms: every sample of the burst was missed (late, stale, or not sent by a drive its
        # watchdog turned off), so 475 ms after the burst's end
        assert up is not None and end + 0.47 <= up <= end + 0.49
        # while degraded, every demand sent brakes the drive (0 V), none drives it
        sent = [m for t, m in starve.demands if down <= view_time(rig, t) < up]
        assert sent and all(m == (wire.DemandMode.VOLTAGE, 0.0, 0.0) for m in sent)
        # the drive holds: once the brake acts, the actuator stays put until the loop resumes
        t = c["t"]
        held = (t >= end + 0.002) & (t < up)
        assert np.ptp(c["x"][held]) < BRAKE_BOUND_M
    lp = rig.loops.loops[0]
    assert lp.state == "running" and not rig.loops.degraded(0)
    assert lp.health is not None and lp.health.episodes == 3
    # control resumed: the loop went home and tracks its profile again
    tail = c["t"] > c["t"][-1] - 0.3
    assert np.max(np.abs(c["x"][tail] - c["x_d"][tail])) < 0.2e-3
    assert sum(m[0] == wire.DemandMode.CURRENT for t, m in starve.demands if t > 6.5) > 400


def test_a_cpu_hog_keeps_the_loop_degraded_while_it_lasts_and_an_unguarded_loop_loses_its_actuator(
    rigs: Callable[..., LoopRig],
) -> None:
    """From 2 s to 4 s the gateway runs only at random times up to 80 ms apart (91 % and more of
    the deadlines missed, as in the demo that raised the issue). Guarded, the loop degrades within
    the first 200 samples, brakes, and resumes after; a twin with the degraded mode out of reach
    keeps closing the loop with stale demands and throws the actuator millimetres off."""
    hog = (2.0, 4.0)

    def hogged(seed: int) -> Callable[[float], bool]:
        rng = random.Random(seed)
        nxt = [0.0]

        def held(now: float) -> bool:
            if not hog[0] <= now < hog[1] or now >= nxt[0]:
                nxt[0] = now + rng.uniform(0.0, 0.08)
                return False
            return True

        return held

    unguarded = LoopConfig(health=HealthLimits(degrade=False))  # measures, never degrades
    guarded_rig, twin = rigs(), rigs(unguarded)
    for r in (guarded_rig, twin):
        Starvation(r, hogged(7))
        r.run(5.5)
    g, u = guarded_rig.view.columns(), twin.view.columns()
    assert no_flags(g)
    (down, up), *more = episodes(guarded_rig)
    assert not more
    start, end = view_time(guarded_rig, hog[0]), view_time(guarded_rig, hog[1])
    assert start - 2e-3 <= down < start + 0.2  # a long wait, or 41 misses of 200 samples
    assert up is not None and end + 0.5 - 0.022 <= up <= end + 1.0
    t = g["t"]
    during = (t >= down + 0.1) & (t < end)
    assert np.ptp(g["x"][during]) < BRAKE_BOUND_M  # braked, at rest, while the hog runs
    tu = u["t"]
    # the twin: the same hog, no degraded mode: far off its demand
    err_twin = np.abs(u["x"] - u["x_d"])[(tu >= start) & (tu < end)]
    assert err_twin.max() > 1.5e-3
    assert twin.loops.loops[0].health is not None and twin.loops.loops[0].health.episodes == 0
