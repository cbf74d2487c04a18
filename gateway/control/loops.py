"""The live position loops of one gateway (`LiveLoops`): engage, release, re-design, time, stop,
ride out stalls and degrade, one `actuator.control.loop.ControlStep` per actuator.

What each of these does is told in the package's docstring (`gateway.control`).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable

import can

from actuator.control import setpoint_value
from actuator.control.loop import ControlStep
from gateway.can import NodeIdentity
from gateway.can import protocol as wire
from gateway.can.protocol import Protocol as Wire
from gateway.clock import Clock
from gateway.control.config import EstimateSource, LoopConfig, LoopView
from gateway.control.loop_test import LoopTestRun
from gateway.control.redesign import Redesigns
from gateway.control.state import LoopState
from gateway.control.timing import DeadlineHealth, LoopTiming, TimingSummary
from gateway.jobs import Jobs
from gateway.observer import RunObserver

__all__ = ["SELECTION_GRACE_S", "LiveLoops"]

log = logging.getLogger("gateway")
SELECTION_GRACE_S = 5.0  # [s] after start, actuators named but not found are reported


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
    observer : RunObserver, optional
        Told of every control step and every loop that stops (measurement only).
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
        observer: RunObserver | None = None,
    ) -> None:
        self.proto = proto
        self._send = send
        self.clock = clock
        self.config = config
        self.jobs = jobs
        self.estimates = estimates
        self.view = view
        self.observer = observer
        self.wall = wall or time.time
        self.loops: dict[int, LoopState] = {}
        self._next_report = clock.monotonic() + config.report_every_s
        self.redesigns = Redesigns(config, jobs, estimates)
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
            lp = self.loops[ident.node_id] = LoopState(ident)
            lp.timing = LoopTiming(lp.dt)
            lp.window = LoopTiming(lp.dt)
            lp.health = DeadlineHealth(self.config.health)
            if self.view is not None:
                self.view.add_actuator(lp.name)
        if lp.state != "off":
            return
        if lp.design is None:
            self.redesigns.nameplate(lp)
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
        if self.observer is None:
            self._take_feedback(node_id, fb, msg, now, answer)
            return
        lp = self.loops.get(node_id)
        timing = lp.timing if lp is not None else None
        missed0 = timing.missed if timing is not None else 0
        tx0 = lp.last_tx if lp is not None else None
        self._take_feedback(node_id, fb, msg, now, answer)
        if lp is not None and timing is not None and lp.last_tx != tx0:
            self.observer.control_step(node_id, msg.timestamp, lp.last_tx, timing.missed - missed0, answer)
        self.observer.checkpoint("step")

    def _take_feedback(
        self, node_id: int, fb: wire.Feedback, msg: can.Message, now: float, answer: bool
    ) -> None:
        """The control step of `on_feedback`."""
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
            skipped = lp.skipped(fb.counter)
        waited = self.wall() - rx
        misses += (not answer) or waited > lp.dt
        if lp.state == "engaging":
            lp.state = "running"
            self._return_home(lp, fb.position)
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
            lp.step.reset(lp.acting(rx))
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
        out = lp.step.step(fb.current, fb.speed, fb.position, x_d, 0.0 if degraded else lp.acting(rx))
        compute = time.perf_counter() - c0
        demand = 0.0 if degraded else out.i_demand
        if test is not None and not test.done:
            # the sample's demand is the one the drive latched; the injection acts from the next
            test.add(lp.acting(rx), fb.position, x_d)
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

    def _degrade(self, lp: LoopState, rx: float) -> None:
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

    def _resume(self, lp: LoopState, fb: wire.Feedback, rx: float) -> None:
        """The period is kept again: observers and law start again from the readings (the law
        from 0 A, what the brake leaves), and the demand returns home from where the actuator is."""
        assert lp.step is not None and lp.health is not None
        lp.step.reset(0.0)
        lp.step.suspend_fdia(False)
        lp.flags = (False, False, False)
        self._return_home(lp, fb.position)
        text = (
            f"loop recovered after {rx - lp.degraded_at:.2f} s degraded ({lp.health.describe_recovery()}): "
            f"observers restarted, control resumes at {1e3 * fb.position:.2f} mm"
        )
        log.info("%s: %s", lp.name, text)
        self._event(lp, text, at=rx)

    def _return_home(self, lp: LoopState, x: float) -> None:
        """Restart the position profile from ``x`` [m]: first back home at the return speed."""
        lp.start_x = x
        lp.k = 0
        dist = abs(self.config.home_m - x)
        lp.home_at_k = math.ceil(dist / self.config.return_speed_m_s / lp.dt)

    def _demand_at(self, lp: LoopState) -> float:
        """Position demand [m]: back home at the return speed, then the profile about home."""
        home = self.config.home_m
        if lp.k < lp.home_at_k:
            frac = lp.k / lp.home_at_k
            return lp.start_x + (home - lp.start_x) * frac
        return home + setpoint_value(self.config.setpoint, (lp.k - lp.home_at_k) * lp.dt)

    def _flags_changed(self, lp: LoopState, flags: tuple[bool, bool, bool], t: float) -> None:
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
            said = self.redesigns.collect(lp)
            if said is not None:
                self._event(lp, said)
            if lp.state == "running" and now - lp.heard_at > self.config.feedback_timeout_s:
                self._stop(
                    lp, f"no feedback from {lp.name} for {1e3 * (now - lp.heard_at):.0f} ms: loop stopped"
                )
            elif lp.state == "engaging" and now - lp.engaged_at > self.config.engage_timeout_s:
                self._stop(lp, f"{lp.name} sent no feedback after its first demand: loop not started")
            self.redesigns.poll(lp, now)
        if now >= self._next_report:
            self._next_report = now + self.config.report_every_s
            self._report()

    def _report(self) -> None:
        for lp in self.loops.values():
            w = lp.window
            if w is not None and w.steps:
                log.info("loop of %s: %s", lp.name, w.summary().describe())
                lp.window = LoopTiming(lp.dt)

    # --- frames and events --------------------------------------------------------------------

    def _start(self, lp: LoopState, now: float) -> None:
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

    def _stop(self, lp: LoopState, text: str) -> None:
        if self.observer is not None:
            self.observer.loop_stopped(lp.name, text)
        lp.state = "off"
        if lp.loop_test is not None:
            lp.loop_test.abort(f"the loop stopped ({text})")
        log.info("%s", text)
        self._event(lp, text)

    def _demand(self, lp: LoopState, mode: wire.DemandMode, current: float, counter: int) -> bool:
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

    def _event(self, lp: LoopState, text: str, level: str = "INFO", at: float | None = None) -> None:
        """An event in the view, at ``at`` (a reception time [s]; default the last step's)."""
        if self.view is not None:
            t = at if at is not None else lp.last_rx if lp.last_rx is not None else self.wall()
            self.view.event(lp.name, t - self._t0, text, level)
