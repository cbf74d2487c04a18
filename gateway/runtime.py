"""Run loops: the service (and any simulated nodes) on real time or on simulated time.

`run_realtime` is the loop of a live gateway: a python-can `Notifier` thread reads the bus into a
`BufferedReader` (so frames are queued while the loop is busy), and the loop hands them to the
service about every millisecond. `run_simulated` advances a `SimClock` in small steps and polls
the simulated nodes and the service in turn: no sleeping, the same code paths, as fast as the CPU
allows, and deterministic for a given seed.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import can

from gateway.clock import SimClock, SystemClock
from gateway.node import NodeHost
from gateway.service import GatewayService

__all__ = ["run_realtime", "run_simulated"]


def _drain_reader(reader: can.BufferedReader, first_timeout: float) -> list[can.Message]:
    frames = []
    msg = reader.get_message(timeout=first_timeout)
    while msg is not None:
        frames.append(msg)
        msg = reader.get_message(timeout=0.0)
    return frames


def run_realtime(
    service: GatewayService,
    bus: can.BusABC,
    stop: Callable[[], bool],
    *,
    host: NodeHost | None = None,
    clock: SystemClock | None = None,
    period_s: float = 0.001,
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
        Longest wait for a frame per loop [s].

    Raises
    ------
    can.CanError
        If the bus fails in a way that does not go away (the caller reports it).
    """
    clock = clock or SystemClock()
    reader = can.BufferedReader()
    notifier = can.Notifier(bus, [reader], timeout=0.1)
    try:
        while not stop():
            if host is not None:
                host.poll(clock.monotonic())
            wait = 0.0 if host is not None else period_s
            frames = _drain_reader(reader, wait)
            if notifier.exception is not None:
                raise notifier.exception
            service.tick(frames)
            if host is not None and not frames:
                time.sleep(period_s)  # the simulated nodes pace themselves on the clock
    finally:
        notifier.stop()


def run_simulated(
    service: GatewayService,
    bus: can.BusABC,
    host: NodeHost,
    clock: SimClock,
    stop: Callable[[], bool],
    *,
    step_s: float = 0.002,
    idle_step_s: float = 0.02,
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
    max_s : float, optional
        Upper bound of the run [simulated s].

    Returns
    -------
    float
        Simulated seconds the run took.
    """
    t0 = clock.monotonic()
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
