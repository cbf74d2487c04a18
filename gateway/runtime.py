"""Run loops: the service (and any simulated nodes) on real time or on simulated time.

`run_realtime` is the loop of a live gateway, in one thread: it reads the bus (the interface
queues frames while the loop is busy), hands the frames to the service at once, which answers a
Feedback frame with its demand in the same call, and waits for the next frame, or, with
simulated nodes in the process, for the next node sample. `run_simulated` advances a `SimClock`
in small steps and polls the simulated nodes and the service in turn: no sleeping, the same
code paths, as fast as the CPU allows, and deterministic for a given seed.
"""

from __future__ import annotations

import gc
import sys
import time
from collections.abc import Callable

import can

from gateway.clock import SimClock, SystemClock
from gateway.observer import RunObserver
from gateway.service.service import GatewayService
from gateway.sim import NodeHost

__all__ = ["run_realtime", "run_simulated"]


def _drain(bus: can.BusABC) -> list[can.Message]:
    frames = []
    while (msg := bus.recv(timeout=0.0)) is not None:
        frames.append(msg)
    return frames


def _wait_until(clock: SystemClock, t: float, spin: bool, observer: RunObserver | None = None) -> None:
    """Wait until ``clock.monotonic() >= t``: sleeping, or yielding the CPU but keeping it busy."""
    if observer is not None:
        observer.checkpoint("wait")
        observer.waiting(max(0.0, t - clock.monotonic()))
    while (left := t - clock.monotonic()) > 0:
        time.sleep(0 if spin else left)
    if observer is not None:
        observer.checkpoint("waited")


def run_realtime(
    service: GatewayService,
    bus: can.BusABC,
    stop: Callable[[], bool],
    *,
    host: NodeHost | None = None,
    clock: SystemClock | None = None,
    period_s: float = 0.001,
    spin: bool = False,
    observer: RunObserver | None = None,
) -> None:
    """Run until ``stop()`` is true (checked every loop).

    Parameters
    ----------
    service : GatewayService
        The gateway.
    bus : can.BusABC
        The gateway's bus.
    stop : callable
        Returns True to end the loop.
    host : NodeHost, optional
        Simulated nodes to run in this process (on their own virtual bus connection).
    clock : SystemClock, optional
        The clock the nodes run on (the service has its own).
    period_s : float
        Longest wait between two ticks of the service [s].
    spin : bool
        Wait by yielding the CPU in a busy loop rather than sleeping: a live loop then wakes
        within microseconds, and a virtual machine does not park its idle CPU; it costs a core.
    observer : RunObserver, optional
        Told where the loop is, before and after the nodes' poll, the tick and the wait.

    Raises
    ------
    can.CanError
        If the bus fails in a way that does not go away (the caller reports it).
    """
    clock = clock or SystemClock()
    saved = sys.getswitchinterval()
    if service.loops is not None:
        # the backend worker thread must not hold the interpreter for the default 5 ms
        sys.setswitchinterval(min(saved, 0.0005))
        # what exists at start lives for the run: out of the collector's way, shorter pauses
        gc.freeze()
    waiting: list[can.Message] = []
    try:
        while not stop():
            if host is not None:
                if observer is not None:
                    observer.checkpoint("poll")
                host.poll(clock.monotonic())
                if observer is not None:
                    observer.checkpoint("polled")
            frames = waiting + _drain(bus)
            if observer is not None:
                observer.checkpoint("tick")
            service.tick(frames)
            if observer is not None:
                observer.checkpoint("ticked")
            if host is not None:
                # the next sample or heartbeat of a node: a demand sent now reaches it before that
                _wait_until(clock, min(host.next_event(), clock.monotonic() + period_s), spin, observer)
                waiting = []
            else:
                msg = bus.recv(timeout=period_s)  # wakes as soon as a frame arrives
                waiting = [msg] if msg is not None else []
    finally:
        sys.setswitchinterval(saved)
        if service.loops is not None:
            gc.unfreeze()


def run_simulated(
    service: GatewayService,
    bus: can.BusABC,
    host: NodeHost,
    clock: SimClock,
    stop: Callable[[], bool],
    *,
    step_s: float = 0.002,
    idle_step_s: float = 0.02,
    loop_step_s: float = 0.001,
    max_s: float | None = None,
) -> float:
    """Run on simulated time until ``stop()`` is true or ``max_s`` simulated seconds passed.

    Parameters
    ----------
    service : GatewayService
        The gateway (on ``clock``).
    bus : can.BusABC
        The gateway's bus (``virtual``).
    host : NodeHost
        The simulated nodes.
    clock : SimClock
        Simulated time, shared by the nodes and the service.
    stop : callable
        Returns True to end the run.
    step_s, idle_step_s : float
        Time step while a test runs, and while none does [s] (the nodes step their physics at
        their own rates inside a step; the step only sets how often frames change hands).
    loop_step_s : float
        Time step with live loops: their nodes' control period [s].
    max_s : float, optional
        Upper bound of the run [simulated s].

    Returns
    -------
    float
        Simulated seconds the run took.
    """
    t0 = clock.monotonic()
    if service.loops is not None:
        # one node sample per step, and polls half-way between samples: each demand reaches its
        # node before the next sample, exactly as on a live bus that keeps its deadlines
        step_s = min(step_s, loop_step_s)
        phase = (clock.monotonic() / step_s) % 1.0  # nodes sample on multiples of the step
        clock.advance(((0.5 - phase) % 1.0) * step_s)
    while not stop():
        if max_s is not None and clock.monotonic() - t0 >= max_s:
            break
        clock.advance(step_s if service.busy else idle_step_s)
        host.poll(clock.monotonic())
        frames = []
        while (msg := bus.recv(timeout=0.0)) is not None:
            frames.append(msg)
        service.tick(frames)
    return clock.monotonic() - t0
