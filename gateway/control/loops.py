"""The live position loop over CAN: one `actuator.control.loop.ControlStep` per closed-loop actuator.

The gateway closes the loop the way the paper does: the node's drive runs its own fast current
loop, the gateway sends it a current demand. Each Feedback frame (current, speed, position at the
node's control rate) is answered at once with a ControlDemand whose counter echoes the feedback's;
the drive latches a demand at its next sample, so the loop is designed with one sample of demand
delay (`ControlStep(demand_delay=1)`).

What `LiveLoops` does for each actuator it controls:

* **Engage** when the service says the node is free (off, at rest, no test due): design the loop
  (from the backend's latest accepted estimate when there is one, else from the nameplate: the
  reference actuator with the node's own constants and limits), send a first demand of 0 A, then
  follow the feedback. The demand first returns the actuator to ``home`` at ``return_speed``
  (a perturbation test leaves it about a centimetre away), then runs the position profile.
* **Release** for a perturbation test (the service asks): demand Off; the node coasts to rest and
  the test runs; the loop engages again afterwards.
* **Re-design** when the backend's latest accepted estimate changes (polled every
  ``estimate_poll_s``): gains and observers from the estimate (`design_from_estimate`), bumpless.
  Designs are computed as jobs, off the loop's thread: one takes about 20 ms.
* **Time** every step: the period between feedback frames, the lateness of the demand (send time
  minus the feedback's reception time) and the compute time. A demand misses its deadline when it
  leaves more than one control period after its feedback, or after the next feedback arrived.
  Figures go to the log every ``report_every_s`` and, per step, to the Rerun view.
* **Stop** a loop whose feedback stops for ``feedback_timeout_s`` (the node went silent or turned
  its drive off on a demand time-out), and engage it again when the node is free.
* **Ride out stalls.** After a stall only the newest feedback of a node gets a demand (the others
  still step the observers and the law); the observers are always told the demand that really
  acted; a jump of the drive's sample counter (frames lost, or the watchdog had the drive off)
  restarts the observers and the law bumplessly from the readings, the profile going on.
* **Degrade** when it cannot keep its period (`DeadlineHealth`, `HealthLimits`: too many missed
  deadlines over the last 200 samples, or one feedback that waited over 50 ms): logged once, FDIA
  decisions suspended (no flag raised or cleared: irregular samples are no evidence against a
  sensor), and every feedback answered with 0 V in voltage mode, the drive's own short-circuit
  brake, which needs no timing and keeps the feedback coming. Once the period has been kept for
  the recovery window (500 samples), the observers and the law restart from the readings and the
  demand returns home from where the actuator stopped.
"""

from __future__ import annotations

import logging
import math
import re
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import Future
from dataclasses import dataclass, field
from typing import Any, Protocol

import can

from actuator.control.loop import ControlStep, LoopDesign, LoopOutput, design_from_estimate, design_loop
from actuator.control.scenario import Setpoint, setpoint_value
from actuator.model.params import PARAMETER_NAMES, REFERENCE, DriveLimits
from gateway.can import protocol as wire
from gateway.can.capture import NodeIdentity
from gateway.can.protocol import Protocol as Wire
from gateway.clock import Clock
from gateway.control.loop_test import LoopTestRun
from gateway.jobs import Jobs
from gateway.service.uploader import Estimate

__all__ = [
    "DeadlineHealth",
    "EstimateSource",
    "HealthLimits",
    "LiveLoops",
    "LoopConfig",
    "LoopTiming",
    "LoopView",
    "TimingSummary",
    "parse_selection",
]

log = logging.getLogger("gateway")

_ACTUATOR_ID = re.compile(r"^EMA-\d{4}$")
SELECTION_GRACE_S = 5.0  # [s] after start, actuators named but not found are reported
LATENESS_BIN_S = 50e-6  # the lateness histogram's bin [s]
LATENESS_BINS = 20000  # up to 1 s; later ones share the last bin


def parse_selection(text: str) -> tuple[str, ...]:
    """Parse ``--closed-loop``: ``all``, or a comma list of actuator ids (EMA-0001) and node ids (0-15).

    Raises
    ------
    ValueError
        Naming the item that is neither.
    """
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    if not items:
        raise ValueError("--closed-loop needs 'all' or a list such as EMA-0001,EMA-0002 or 0,1")
    if items == ("all",):
        return items
    for s in items:
        if not (_ACTUATOR_ID.match(s) or (s.isdigit() and 0 <= int(s) < wire.MAX_NODES)):
            raise ValueError(
                f"--closed-loop item {s!r} is neither an actuator id like EMA-0001 nor a node id "
                f"0-{wire.MAX_NODES - 1} (or give 'all')"
            )
    return items


@dataclass(frozen=True)
class HealthLimits:
    """The deadline-health rule of a loop, in samples of the drive's control clock.

    A loop is **degraded** as soon as, when a step starts, more than ``degrade_missed`` of the
    last ``window`` samples missed their deadline, or the feedback of this step has waited more
    than ``degrade_wait_s`` (half the drive's 100 ms demand watchdog: the drive has run that long
    on a stale demand). It **recovers** once it has been degraded for ``recover_samples`` samples
    and, over the last ``recover_samples`` samples, at most ``recover_missed`` of them missed their
    deadline and no feedback waited more than ``recover_wait_s``.

    A sample misses its deadline when its demand left more than one period after its feedback,
    when a newer feedback was already waiting (no demand sent), when the next feedback arrived
    before it left, or when its feedback never came (a gap in the drive's sample counter).

    Parameters
    ----------
    window : int
        Samples over which the missed fraction is taken to degrade [samples].
    degrade_missed : float
        Missed fraction over ``window`` above which the loop degrades.
    degrade_wait_s : float
        A feedback that waited longer than this for its step degrades the loop at once [s].
    recover_samples : int
        The recovery window [samples].
    recover_missed : float
        Largest missed fraction over the recovery window to recover.
    recover_wait_s : float
        Longest wait of a feedback over the recovery window to recover [s].
    degrade : bool
        False: the loop measures its health but never degrades (the loop as it was before it had
        a degraded mode, for comparison).
    """

    window: int = 200
    degrade_missed: float = 0.2
    degrade_wait_s: float = 0.05
    recover_samples: int = 500
    recover_missed: float = 0.05
    recover_wait_s: float = 0.02
    degrade: bool = True

    def __post_init__(self) -> None:
        if self.window < 1 or self.recover_samples < 1:
            raise ValueError("the health windows must hold at least one sample")
        if not (0.0 <= self.recover_missed <= self.degrade_missed < 1.0):
            raise ValueError("need 0 <= recover_missed <= degrade_missed < 1")
        if not (0.0 < self.recover_wait_s <= self.degrade_wait_s):
            raise ValueError("need 0 < recover_wait_s <= degrade_wait_s")


@dataclass(frozen=True)
class LoopConfig:
    """How the live loops run.

    Parameters
    ----------
    select : tuple of str
        ``("all",)`` or actuator ids and node ids (see `parse_selection`).
    setpoint : Setpoint
        The position profile, about ``home`` [m, s].
    home_m : float
        Operating position the loop returns to after engaging [m].
    return_speed_m_s : float
        Speed of that return [m/s].
    wn_hz, zeta, third_pole_factor : float
        Closed-loop specification (`actuator.control.pip.design_pip`).
    accommodate : bool
        Feed reconstructions to the controller while a sensor is flagged.
    estimate_poll_s : float
        How often to ask the backend for each actuator's latest accepted estimate [s].
    report_every_s : float
        Period of the timing lines in the log [s].
    feedback_timeout_s : float
        A running loop without feedback this long is stopped [s].

    engage_timeout_s : float
        An engaged node that sends no feedback this long is given up on (tried again later) [s].
    health : HealthLimits
        When the loop declares itself degraded, and when it recovers (`DeadlineHealth`).
    """

    select: tuple[str, ...] = ("all",)
    setpoint: Setpoint = field(default_factory=Setpoint)
    home_m: float = 0.0
    return_speed_m_s: float = 0.005
    wn_hz: float = 2.0
    zeta: float = 0.5
    third_pole_factor: float = 10.0
    accommodate: bool = True
    estimate_poll_s: float = 5.0
    report_every_s: float = 10.0
    feedback_timeout_s: float = 0.05
    engage_timeout_s: float = 0.5
    health: HealthLimits = field(default_factory=HealthLimits)

    def selects(self, ident: NodeIdentity) -> bool:
        """Whether this actuator runs in closed loop."""
        return (
            self.select == ("all",) or ident.actuator_id in self.select or str(ident.node_id) in self.select
        )


class DeadlineHealth:
    """Whether a loop keeps its period: the rule of `HealthLimits` over sliding windows.

    Constant memory and a few operations per step: a ring of per-sample miss counts.

    Parameters
    ----------
    limits : HealthLimits
        The rule.

    Attributes
    ----------
    degraded : bool
        The loop's state now.
    episodes : int
        Times it degraded.
    degraded_samples : int
        Samples it spent degraded [samples].
    reason : str
        Why it degraded last (for the log).
    """

    def __init__(self, limits: HealthLimits) -> None:
        self.limits = limits
        self._size = max(limits.window, limits.recover_samples)
        self._ring = [0] * self._size
        self._i = 0
        self._seen = 0
        self._in_window = 0  # misses over the last `window` samples
        self._in_recovery = 0  # misses over the last `recover_samples` samples
        self._clean = 0  # samples since a feedback waited more than recover_wait_s
        self._held = 0  # samples since the loop degraded
        self.degraded = False
        self.episodes = 0
        self.degraded_samples = 0
        self.reason = ""

    def _push(self, misses: int) -> None:
        lim, ring, size, i = self.limits, self._ring, self._size, self._i
        if self._seen >= lim.window:
            self._in_window -= ring[(i - lim.window) % size]
        if self._seen >= lim.recover_samples:
            self._in_recovery -= ring[(i - lim.recover_samples) % size]
        ring[i] = misses
        self._in_window += misses
        self._in_recovery += misses
        self._i = (i + 1) % size
        self._seen += 1

    def step(self, skipped: int, misses: int, waited: float) -> bool:
        """Take one step; True when the state changed (see `degraded`).

        Parameters
        ----------
        skipped : int
            Samples of the drive's clock with no feedback since the previous step (each missed).
        misses : int
            Deadlines this step counts missed: its own (late already, or stale), and the
            previous step's if this feedback arrived before that demand left.
        waited : float
            How long this step's feedback waited before the step started [s].
        """
        lim = self.limits
        for _ in range(min(skipped, self._size)):
            self._push(1)
        self._push(misses)
        n = skipped + 1
        self._clean = 0 if waited > lim.recover_wait_s else self._clean + n
        if not self.degraded:
            if not lim.degrade:
                return False
            if self._in_window > lim.degrade_missed * lim.window:
                self.reason = (
                    f"{self._in_window} of the last {lim.window} samples missed their deadline "
                    f"(limit {100 * lim.degrade_missed:.0f} %)"
                )
            elif waited > lim.degrade_wait_s:
                self.reason = (
                    f"a feedback waited {1e3 * waited:.0f} ms for its step "
                    f"(limit {1e3 * lim.degrade_wait_s:.0f} ms)"
                )
            else:
                return False
            self.degraded = True
            self.episodes += 1
            self._held = 0
            return True
        self._held += n
        self.degraded_samples += n
        if (
            self._held >= lim.recover_samples
            and self._clean >= lim.recover_samples
            and self._in_recovery <= lim.recover_missed * lim.recover_samples
        ):
            self.degraded = False
            return True
        return False

    def describe_recovery(self) -> str:
        """Why the loop recovered (for the log)."""
        lim = self.limits
        return (
            f"{self._in_recovery} of the last {lim.recover_samples} samples missed their deadline "
            f"(limit {100 * lim.recover_missed:.0f} %), none waited over {1e3 * lim.recover_wait_s:.0f} ms"
        )


class EstimateSource(Protocol):
    """Where the latest accepted estimates come from (`gateway.service.uploader.Backend`)."""

    def latest_estimate(self, actuator_id: str) -> Estimate | None:
        """The newest accepted estimate of an actuator, or None."""
        ...


class LoopView(Protocol):
    """What the loops send to the live view (`live_view.process.RerunProcess`, `RerunView`)."""

    def add_actuator(self, actuator: str) -> None:
        """Give the actuator its tab."""
        ...

    def record(
        self, actuator: str, t: float, x_demand: float, reading: tuple[float, float, float], out: LoopOutput
    ) -> None:
        """One control step."""
        ...

    def record_timing(
        self, actuator: str, t: float, period_s: float, lateness_s: float, compute_s: float
    ) -> None:
        """The timing of one step."""
        ...

    def event(self, actuator: str, t: float, text: str, level: str = "INFO") -> None:
        """A text event."""
        ...


@dataclass(frozen=True)
class TimingSummary:
    """Loop timing over a window or a whole run (times in seconds).

    Attributes
    ----------
    steps, missed : int
        Control steps, and those whose demand missed its deadline.
    period_mean, period_std : float
        Mean and standard deviation (jitter) of the interval between feedback frames.
    lateness_p50, lateness_p99, lateness_max : float
        Demand send time minus feedback reception time.
    compute_mean : float
        Mean compute time of a step (observers and PIP).
    """

    steps: int
    missed: int
    period_mean: float
    period_std: float
    lateness_p50: float
    lateness_p99: float
    lateness_max: float
    compute_mean: float

    @property
    def missed_fraction(self) -> float:
        """Missed deadlines per step."""
        return self.missed / self.steps if self.steps else 0.0

    def describe(self) -> str:
        """One line for the log."""
        if not self.steps:
            return "no steps"
        return (
            f"{self.steps} steps, period {1e3 * self.period_mean:.3f} ms +/- {1e3 * self.period_std:.3f}, "
            f"lateness p50 {1e3 * self.lateness_p50:.2f} ms p99 {1e3 * self.lateness_p99:.2f} ms "
            f"max {1e3 * self.lateness_max:.2f} ms, compute {1e6 * self.compute_mean:.0f} us, "
            f"{self.missed} missed deadline(s) ({100 * self.missed_fraction:.2f} %)"
        )


class LoopTiming:
    """Timing statistics of one loop: a lateness histogram and running sums (constant memory).

    Parameters
    ----------
    period_s : float
        The control period: the deadline of a demand after its feedback [s].
    """

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.hist = [0] * LATENESS_BINS
        self.steps = self.missed = 0
        self._n_period = 0
        self._sum_p = self._sum_p2 = self._sum_c = 0.0
        self._max = 0.0

    def add(self, period: float | None, lateness: float, compute: float, missed: bool) -> None:
        """Count one step [s]."""
        self.steps += 1
        self.missed += missed
        b = int(lateness / LATENESS_BIN_S) if lateness > 0 else 0
        self.hist[min(b, LATENESS_BINS - 1)] += 1
        self._max = max(self._max, lateness)
        self._sum_c += compute
        if period is not None:
            self._n_period += 1
            self._sum_p += period
            self._sum_p2 += period * period

    def late_again(self) -> None:
        """The previous step's demand left after the next feedback arrived: count it missed."""
        self.missed += 1

    def _quantile(self, q: float) -> float:
        target = q * self.steps
        seen = 0
        for b, n in enumerate(self.hist):
            seen += n
            if seen >= target and n:
                return min((b + 1) * LATENESS_BIN_S, self._max)  # the bin's upper edge
        return 0.0

    def summary(self) -> TimingSummary:
        """The figures so far."""
        n = self._n_period
        mean = self._sum_p / n if n else 0.0
        var = max(0.0, self._sum_p2 / n - mean * mean) if n else 0.0
        return TimingSummary(
            self.steps,
            self.missed,
            mean,
            math.sqrt(var),
            self._quantile(0.5),
            self._quantile(0.99),
            self._max,
            self._sum_c / self.steps if self.steps else 0.0,
        )


@dataclass
class _Loop:
    """One actuator's loop."""

    ident: NodeIdentity
    state: str = "off"  # off | designing | engaging | running
    step: ControlStep | None = None
    design: LoopDesign | None = None
    design_from: str = "nameplate"
    refusing: str | None = None  # the estimate a design job is working on
    refused: str | None = None  # an estimate no design could be made from: not tried again
    design_job: Future[tuple[LoopDesign, str]] | None = None
    estimate_job: Future[Estimate | None] | None = None
    next_estimate_at: float = 0.0
    engaged_at: float = 0.0
    heard_at: float = 0.0
    k: int = 0  # samples since the loop engaged
    counter: int | None = None
    start_x: float = 0.0
    home_at_k: int = 0
    last_rx: float | None = None
    last_tx: float = 0.0
    last_missed: bool = False
    flags: tuple[bool, bool, bool] = (False, False, False)
    sent: deque[tuple[float, float]] = field(default_factory=lambda: deque(maxlen=16))  # (send time, A)
    timing: LoopTiming | None = None
    window: LoopTiming | None = None
    health: DeadlineHealth | None = None
    hold_x: float = 0.0  # the position demand when the loop degraded [m]
    loop_test: LoopTestRun | None = None  # a closed-loop identification test in progress
    degraded_at: float = 0.0  # reception time of the feedback it degraded at [s]

    @property
    def name(self) -> str:
        return self.ident.actuator_id

    @property
    def dt(self) -> float:
        return 1.0 / self.ident.control_rate_hz


_SENSORS = ("current", "velocity", "position")


class LiveLoops:
    """The closed loops of one gateway.

    Parameters
    ----------
    proto : Protocol
        The CAN protocol.
    send : callable
        Puts a frame on the bus (raises ``can.CanError``).
    clock : Clock
        The gateway's clock (time-outs, polls, reports).
    config : LoopConfig
        Which actuators, the profile and the specification.
    jobs : Jobs
        Where designs and estimate requests run.
    estimates : EstimateSource, optional
        The backend (None: nameplate designs only).
    view : LoopView, optional
        The live view (Rerun).
    wall : callable, optional
        Time base of the frames' timestamps [s] (``time.time`` on a live bus; on simulated time
        the clock's UTC time).
    """

    def __init__(
        self,
        proto: Wire,
        send: Callable[[can.Message], None],
        clock: Clock,
        config: LoopConfig,
        jobs: Jobs,
        *,
        estimates: EstimateSource | None = None,
        view: LoopView | None = None,
        wall: Callable[[], float] | None = None,
    ) -> None:
        self.proto = proto
        self._send = send
        self.clock = clock
        self.config = config
        self.jobs = jobs
        self.estimates = estimates
        self.view = view
        self.wall = wall or time.time
        self.loops: dict[int, _Loop] = {}
        self._next_report = clock.monotonic() + config.report_every_s
        self._nameplates: dict[tuple[Any, ...], LoopDesign] = {}
        self._t0 = self.wall()  # the view's time axis starts when the gateway does
        self._demand_range = proto.limits("ControlDemand", "current_demand")
        self._started = clock.monotonic()
        self._selection_checked = False

    # --- what the service asks ----------------------------------------------------------------

    def selects(self, ident: NodeIdentity) -> bool:
        """Whether the actuator runs in closed loop."""
        return self.config.selects(ident)

    def check_selection(self, found: list[NodeIdentity], now: float) -> None:
        """Once, a few seconds after start: say which actuators named in ``--closed-loop`` never
        answered (a typo, or a node not on this bus)."""
        if (
            self._selection_checked
            or now < self._started + SELECTION_GRACE_S
            or self.config.select == ("all",)
        ):
            return
        self._selection_checked = True
        names = {i.actuator_id for i in found} | {str(i.node_id) for i in found}
        missing = [s for s in self.config.select if s not in names]
        if missing:
            log.warning(
                "--closed-loop names %s, not found on the bus after %.0f s (found: %s)",
                ", ".join(missing),
                SELECTION_GRACE_S,
                ", ".join(sorted(i.actuator_id for i in found)) or "none",
            )

    def holds(self, node_id: int) -> bool:
        """Whether a loop drives the node now (or has just asked it to)."""
        lp = self.loops.get(node_id)
        return lp is not None and lp.state in ("engaging", "running")

    @property
    def active(self) -> bool:
        """Any loop running or engaging."""
        return any(lp.state in ("engaging", "running") for lp in self.loops.values())

    def engage(self, ident: NodeIdentity, now: float) -> None:
        """The node is free: start its loop (after its design is ready)."""
        lp = self.loops.get(ident.node_id)
        if lp is None or lp.ident != ident:
            lp = self.loops[ident.node_id] = _Loop(ident)
            lp.timing = LoopTiming(lp.dt)
            lp.window = LoopTiming(lp.dt)
            lp.health = DeadlineHealth(self.config.health)
            if self.view is not None:
                self.view.add_actuator(lp.name)
        if lp.state != "off":
            return
        if lp.design is None:
            if lp.design_job is None:
                lp.refusing = None
                lp.design_job = self.jobs.submit(lambda: (self._nameplate_design(ident), "nameplate"))
            lp.state = "designing"
            return
        self._start(lp, now)

    def release(self, node_id: int, why: str) -> None:
        """Stop the node's loop and turn its drive off (for a test, or because it went silent)."""
        lp = self.loops.get(node_id)
        if lp is None or lp.state not in ("engaging", "running"):
            return
        self._demand(lp, wire.DemandMode.OFF, 0.0, 0)
        self._stop(lp, f"loop of {lp.name} released: {why}")

    def close(self) -> None:
        """Turn every driven node off and log the run's timing."""
        for node_id in list(self.loops):
            self.release(node_id, "the gateway stops")
        for lp in self.loops.values():
            if lp.timing is not None and lp.timing.steps:
                log.info("loop of %s over the run: %s", lp.name, lp.timing.summary().describe())
            h = lp.health
            if h is not None and h.episodes:
                log.info(
                    "loop of %s was degraded %d time(s), %.1f s in all",
                    lp.name,
                    h.episodes,
                    h.degraded_samples * lp.dt,
                )

    def summaries(self) -> dict[str, TimingSummary]:
        """Each loop's timing over the run, by actuator id."""
        return {lp.name: lp.timing.summary() for lp in self.loops.values() if lp.timing is not None}

    def degraded(self, node_id: int) -> bool:
        """Whether the node's loop is degraded now (it cannot keep its period)."""
        lp = self.loops.get(node_id)
        return lp is not None and lp.health is not None and lp.health.degraded and self.holds(node_id)

    def loop_test_ready(self, node_id: int) -> bool:
        """Whether a closed-loop test can start: the loop runs, keeps its period, is home."""
        lp = self.loops.get(node_id)
        return (
            lp is not None
            and lp.state == "running"
            and lp.loop_test is None
            and lp.k >= lp.home_at_k
            and not self.degraded(node_id)
        )

    def start_loop_test(self, node_id: int, run: LoopTestRun) -> None:
        """Run the closed-loop identification test `run` on the node's loop (see `loop_test_ready`)."""
        lp = self.loops[node_id]
        lp.loop_test = run
        self._event(lp, f"closed-loop test started ({run.plan.duration_s:g} s, the loop stays closed)")

    def finished_loop_tests(self) -> list[LoopTestRun]:
        """The loop tests that ended (recorded whole or aborted) since the last call."""
        out = []
        for lp in self.loops.values():
            run = lp.loop_test
            if run is not None and (run.done or run.failure is not None):
                lp.loop_test = None
                out.append(run)
        return out

    # --- the hot path -------------------------------------------------------------------------

    def on_feedback(
        self, node_id: int, fb: wire.Feedback, msg: can.Message, now: float, answer: bool = True
    ) -> None:
        """One control step: answer a feedback frame with a demand, now.

        ``answer=False``: a newer feedback of the node is already here (the gateway fell behind):
        the observers and the law take the sample, but no demand is sent; it would be too late.

        Before the step, the loop's deadline health (`DeadlineHealth`) takes the sample: a loop
        that cannot keep its period is degraded (FDIA decisions suspended, the drive braked at
        0 V) until it keeps it again for the recovery window, then restarts from the readings.
        """
        lp = self.loops.get(node_id)
        if lp is None or lp.state not in ("engaging", "running") or lp.step is None:
            return
        timing, window, health = lp.timing, lp.window, lp.health
        assert timing is not None and window is not None and health is not None
        rx = msg.timestamp
        misses = 0
        if lp.last_rx is not None and rx < lp.last_tx and not lp.last_missed:
            timing.late_again()  # this feedback was waiting before the last demand left
            window.late_again()
            misses += 1
        skipped = 0
        if lp.state == "running" and lp.counter is not None and lp.last_rx is not None:
            skipped = self._skipped(lp, fb)
        waited = self.wall() - rx
        misses += (not answer) or waited > lp.dt
        if lp.state == "engaging":
            lp.state = "running"
            lp.start_x = fb.position
            lp.k = 0
            dist = abs(self.config.home_m - fb.position)
            lp.home_at_k = math.ceil(dist / self.config.return_speed_m_s / lp.dt)
            lp.hold_x = fb.position
            text = f"loop engaged at {1e3 * fb.position:.2f} mm ({lp.design_from} design)"
            if health.degraded:
                text += ", degraded: braked until the period is kept again"
            log.info("%s: %s", lp.name, text)
            self._event(lp, text)
        else:
            lp.k += skipped + 1 if lp.counter is not None else 1
        lp.counter = fb.counter
        lp.heard_at = now
        if health.step(skipped, misses, waited):
            if health.degraded:
                self._degrade(lp, rx)
            else:
                self._resume(lp, fb, rx)
        elif skipped and not health.degraded:
            # the observers need every sample: without them, they start again on the
            # readings, and the law from the demand the drive follows (no bump); the
            # position profile goes on where it is
            gap = f"{skipped} feedback sample(s) missing"
            log.warning("%s: %s: observers and law start again from the readings", lp.name, gap)
            self._event(lp, f"{gap}: observers restarted", "WARN")
            lp.step.reset(self._acting(lp, rx))
            lp.flags = (False, False, False)
        degraded = health.degraded
        x_d = lp.hold_x if degraded else self._demand_at(lp)
        test = lp.loop_test if lp.loop_test is not None and lp.loop_test.failure is None else None
        if test is not None:
            if degraded or skipped:
                test.abort("the loop degraded" if degraded else f"{skipped} feedback sample(s) lost")
                test = None
            else:
                x_d = test.position_demand()
        c0 = time.perf_counter()
        # degraded: the observers run on for the view, their decisions suspended; the law's
        # output is not sent
        out = lp.step.step(fb.current, fb.speed, fb.position, x_d, 0.0 if degraded else self._acting(lp, rx))
        compute = time.perf_counter() - c0
        demand = 0.0 if degraded else out.i_demand
        if test is not None and not test.done:
            # the sample's demand is the one the drive latched; the injection acts from the next
            test.add(self._acting(lp, rx), fb.position, x_d)
            limit = lp.ident.current_limit_a
            demand = min(max(demand + test.injection(fb.position), -limit), limit)
        if answer:
            if degraded:  # the winding shorted through the bridge: a brake that needs no timing
                self._demand(lp, wire.DemandMode.VOLTAGE, 0.0, fb.counter)
            else:
                self._demand(lp, wire.DemandMode.CURRENT, demand, fb.counter)
        tx = self.wall()
        if answer:
            lp.sent.append((tx, demand))
        lateness = tx - rx
        period = rx - lp.last_rx if lp.last_rx is not None else None
        missed = lateness > lp.dt or not answer
        lp.last_missed = missed
        timing.add(period, lateness, compute, missed)
        window.add(period, lateness, compute, missed)
        lp.last_rx, lp.last_tx = rx, tx
        t = lp.k * lp.dt
        if self.view is not None:
            tv = rx - self._t0
            self.view.record(lp.name, tv, x_d, (fb.current, fb.speed, fb.position), out)
            self.view.record_timing(lp.name, tv, period or lp.dt, lateness, compute)
        f = out.fdia
        flags = (f.fault_current, f.fault_velocity, f.fault_position)
        if flags != lp.flags:
            self._flags_changed(lp, flags, t)

    def _degrade(self, lp: _Loop, rx: float) -> None:
        """The loop cannot keep its period: say so once, freeze FDIA, brake the drive."""
        assert lp.step is not None and lp.health is not None
        lp.hold_x = self._demand_at(lp)
        lp.degraded_at = rx
        lp.step.suspend_fdia(True)
        text = (
            f"loop degraded: {lp.health.reason}; FDIA decisions frozen, the drive brakes (0 V) "
            "until the period is kept again"
        )
        log.warning("%s: %s", lp.name, text)
        self._event(lp, text, "WARN", rx)

    def _resume(self, lp: _Loop, fb: wire.Feedback, rx: float) -> None:
        """The period is kept again: observers and law start again from the readings (the law
        from 0 A, what the brake leaves), and the demand returns home from where the actuator is."""
        assert lp.step is not None and lp.health is not None
        lp.step.reset(0.0)
        lp.step.suspend_fdia(False)
        lp.flags = (False, False, False)
        lp.start_x = fb.position
        lp.k = 0
        dist = abs(self.config.home_m - fb.position)
        lp.home_at_k = math.ceil(dist / self.config.return_speed_m_s / lp.dt)
        text = (
            f"loop recovered after {rx - lp.degraded_at:.2f} s degraded ({lp.health.describe_recovery()}): "
            f"observers restarted, control resumes at {1e3 * fb.position:.2f} mm"
        )
        log.info("%s: %s", lp.name, text)
        self._event(lp, text, at=rx)

    @staticmethod
    def _skipped(lp: _Loop, fb: wire.Feedback) -> int:
        """Samples missing before this feedback (0 when they are consecutive). The counter is the
        index of the sample on the drive's clock: it jumps over frames lost and over samples the
        drive took with no feedback (its watchdog turned it off). Frames that come late but all
        together after a stall are consecutive: the observers take them as they are."""
        assert lp.counter is not None
        return (fb.counter - lp.counter - 1) % 256

    @staticmethod
    def _acting(lp: _Loop, rx: float) -> float:
        """The demand the drive latched at this feedback's sample: the last one sent before it [A].

        A demand that left after the feedback of the next sample came too late for that sample;
        the one before it acted once more. Telling the observers so keeps a late demand from
        looking like a current-sensor fault.
        """
        if not lp.sent:
            return 0.0
        acting = lp.sent[0][1]  # nothing older is known: the oldest is the best guess
        for tx, u in lp.sent:
            if tx >= rx:
                break
            acting = u
        return acting

    def _demand_at(self, lp: _Loop) -> float:
        """Position demand [m]: back home at the return speed, then the profile about home."""
        home = self.config.home_m
        if lp.k < lp.home_at_k:
            frac = lp.k / lp.home_at_k
            return lp.start_x + (home - lp.start_x) * frac
        return home + setpoint_value(self.config.setpoint, (lp.k - lp.home_at_k) * lp.dt)

    def _flags_changed(self, lp: _Loop, flags: tuple[bool, bool, bool], t: float) -> None:
        for name, old, new in zip(_SENSORS, lp.flags, flags, strict=True):
            if new and not old:
                log.warning("%s: %s sensor fault flagged; the loop uses its reconstruction", lp.name, name)
                self._event(lp, f"{name} sensor fault flagged", "WARN")
            elif old and not new:
                log.info("%s: %s sensor healthy again; its reading is used again", lp.name, name)
                self._event(lp, f"{name} sensor healthy again")
        lp.flags = flags

    # --- housekeeping -------------------------------------------------------------------------

    def tick(self, now: float) -> None:
        """Collect designs and estimates, poll the backend, stop loops that lost their node, report."""
        for lp in self.loops.values():
            self._collect(lp, now)
            if lp.state == "running" and now - lp.heard_at > self.config.feedback_timeout_s:
                self._stop(
                    lp, f"no feedback from {lp.name} for {1e3 * (now - lp.heard_at):.0f} ms: loop stopped"
                )
            elif lp.state == "engaging" and now - lp.engaged_at > self.config.engage_timeout_s:
                self._stop(lp, f"{lp.name} sent no feedback after its first demand: loop not started")
            self._poll_estimate(lp, now)
        if now >= self._next_report:
            self._next_report = now + self.config.report_every_s
            self._report()

    def _collect(self, lp: _Loop, now: float) -> None:
        if lp.design_job is not None and lp.design_job.done():
            job, lp.design_job = lp.design_job, None
            try:
                design, source = job.result()
            except Exception as exc:  # a design that cannot be made: keep what runs
                log.warning(
                    "cannot design the loop of %s: %s; it keeps its %s design", lp.name, exc, lp.design_from
                )
                if lp.refusing is not None:
                    lp.refused = lp.refusing
                if lp.state == "designing":
                    lp.state = "off"
                return
            self._apply(lp, design, source, now)
        if lp.estimate_job is not None and lp.estimate_job.done():
            ejob, lp.estimate_job = lp.estimate_job, None
            try:
                estimate = ejob.result()
            except Exception as exc:
                log.debug("cannot fetch the estimate of %s: %s", lp.name, exc)
                return
            fresh = estimate is not None and estimate.test_uid not in (lp.design_from, lp.refused)
            if estimate is not None and fresh and lp.design_job is None:
                ident = lp.ident
                lp.refusing = estimate.test_uid
                lp.design_job = self.jobs.submit(
                    lambda: (self._estimate_design(ident, estimate), estimate.test_uid)
                )

    def _apply(self, lp: _Loop, design: LoopDesign, source: str, now: float) -> None:
        old = lp.design_from
        lp.design, lp.design_from = design, source
        if lp.step is None:
            lp.step = ControlStep(design, accommodate=self.config.accommodate, demand_delay=1)
        else:
            lp.step.redesign(design)
        if source != "nameplate":
            p = design.params
            g = design.pip
            log.info(
                "%s: loop re-designed from test %s (was %s): R %.3g ohm, L %.3g H, D %.3g, J %.3g, "
                "Kt %.3g; gains kw %.3g kx %.3g ki %.3g",
                lp.name,
                source,
                old,
                p.R,
                p.L,
                p.D,
                p.J,
                p.Kt,
                g.k_w,
                g.k_x,
                g.k_i,
            )
            self._event(lp, f"re-designed from test {source}")
        if lp.state == "designing":
            lp.state = "off"  # the service engages it at its next tick if the node is still free

    def _poll_estimate(self, lp: _Loop, now: float) -> None:
        if self.estimates is None or lp.estimate_job is not None or now < lp.next_estimate_at:
            return
        lp.next_estimate_at = now + self.config.estimate_poll_s
        source, aid = self.estimates, lp.name
        lp.estimate_job = self.jobs.submit(lambda: source.latest_estimate(aid))

    def _report(self) -> None:
        for lp in self.loops.values():
            w = lp.window
            if w is not None and w.steps:
                log.info("loop of %s: %s", lp.name, w.summary().describe())
                lp.window = LoopTiming(lp.dt)

    # --- designs ------------------------------------------------------------------------------

    def _spec(self, ident: NodeIdentity) -> dict[str, Any]:
        c = self.config
        return {
            "dt": 1.0 / ident.control_rate_hz,
            "wn_hz": c.wn_hz,
            "zeta": c.zeta,
            "third_pole_factor": c.third_pole_factor,
            "constants": ident.constants,
            "limits": DriveLimits(ident.supply_v, ident.current_limit_a),
        }

    def _nameplate_design(self, ident: NodeIdentity) -> LoopDesign:
        """The reference actuator's parameters with the node's own constants and limits (cached)."""
        key = (ident.constants, ident.supply_v, ident.current_limit_a, ident.control_rate_hz)
        if key not in self._nameplates:
            self._nameplates[key] = design_loop(REFERENCE, **self._spec(ident))
        return self._nameplates[key]

    def _estimate_design(self, ident: NodeIdentity, estimate: Estimate) -> LoopDesign:
        """The design from an estimate; ValueError naming what makes it unusable."""
        try:
            params = {k: float(estimate.parameters[k]) for k in PARAMETER_NAMES}
            std = {k: float(estimate.std.get(k, 0.0)) for k in PARAMETER_NAMES}
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"the estimate of test {estimate.test_uid} is incomplete ({exc})") from None
        bad = [f"{k}={v:g}" for k, v in params.items() if not (math.isfinite(v) and v > 0)]
        bad += [f"std {k}={v:g}" for k, v in std.items() if not (math.isfinite(v) and v >= 0)]
        if bad:
            raise ValueError(f"the estimate of test {estimate.test_uid} is not physical: {', '.join(bad)}")
        return design_from_estimate(params, std, **self._spec(ident))

    # --- frames and events --------------------------------------------------------------------

    def _start(self, lp: _Loop, now: float) -> None:
        assert lp.design is not None
        if lp.step is None:
            lp.step = ControlStep(lp.design, accommodate=self.config.accommodate, demand_delay=1)
        lp.step.reset()
        lp.sent.clear()
        lp.counter = None
        lp.last_rx = None
        lp.flags = (False, False, False)
        # the health is the gateway's, not the engagement's: a loop that engages while its
        # gateway still cannot keep the period starts degraded, braked, until it recovers
        assert lp.health is not None
        lp.step.suspend_fdia(lp.health.degraded)
        lp.engaged_at = lp.heard_at = now
        if self._demand(lp, wire.DemandMode.CURRENT, 0.0, 0):
            lp.sent.append((self.wall(), 0.0))
            lp.state = "engaging"

    def _stop(self, lp: _Loop, text: str) -> None:
        lp.state = "off"
        if lp.loop_test is not None:
            lp.loop_test.abort(f"the loop stopped ({text})")
        log.info("%s", text)
        self._event(lp, text)

    def _demand(self, lp: _Loop, mode: wire.DemandMode, current: float, counter: int) -> bool:
        lo, hi = self._demand_range
        current = min(max(current, lo), hi)
        payload = wire.ControlDemand(mode=int(mode), counter=counter, current_demand=current)
        try:
            # unchecked (a third of an encode's cost): the demand was clipped into its signal above
            msg = self.proto.encode(payload, lp.ident.node_id, timestamp=self.wall(), check=False)
            self._send(msg)
        except can.CanError as exc:
            log.warning("cannot send a demand to %s: %s", lp.name, exc)
            return False
        return True

    def _event(self, lp: _Loop, text: str, level: str = "INFO", at: float | None = None) -> None:
        """An event in the view, at ``at`` (a reception time [s]; default the last step's)."""
        if self.view is not None:
            t = at if at is not None else lp.last_rx if lp.last_rx is not None else self.wall()
            self.view.event(lp.name, t - self._t0, text, level)
