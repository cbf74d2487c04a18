"""The gateway's one composition root: everything a gateway run wires together, built in one place.

`Gateway` opens the bus (and a second connection for simulated nodes on it), the spool, the
backend client, the job workers, the live loops and their Rerun view, and the service, from the
settings (`gateway.settings.GatewaySettings`) and a `GatewayPlan`; `Gateway.run` runs it on real
or simulated time (`gateway.runtime`) and `Gateway.close` releases all of it. ``ema gateway``, the
benchmarks (``bench/live_loop.py``) and the tests build their gateway here, so that what they run
is what users run. Measurement hooks go in through ``observer`` (`gateway.observer.RunObserver`),
never by overriding product classes.
"""

from __future__ import annotations

import random
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any, Literal

import can

from gateway.can import Protocol, open_bus
from gateway.clock import Clock, SimClock, SystemClock
from gateway.control import EstimateSource, LiveLoops, LoopConfig, LoopView
from gateway.jobs import InlineJobs, Jobs, ThreadJobs
from gateway.observer import RunObserver
from gateway.runtime import run_realtime, run_simulated
from gateway.service import Backend, GatewayService, ServiceConfig, Spool
from gateway.settings import GatewaySettings
from gateway.sim import NodeConfig, NodeHost, SimulatedNode

__all__ = ["Gateway", "GatewayPlan", "ViewStartError"]


# The order of closing: the loops stop (and say their figures) before their view, whose worker
# goes next; the buses before the service's worker, whose backend client goes last.
_LOOPS, _VIEW, _LOOP_JOBS, _BUSES, _SERVICE_JOBS, _BACKEND = range(6)


class ViewStartError(RuntimeError):
    """The live Rerun view could not be started; the message says why."""


@dataclass(frozen=True)
class GatewayPlan:
    """What a gateway run does, beyond its settings.

    Attributes
    ----------
    service : ServiceConfig
        Tests, schedule, CAN logs (the service's own configuration).
    fleet : sequence of NodeConfig
        Simulated actuators to put on the bus (empty: a real bus).
    loops : LoopConfig, optional
        The live position loops (``--closed-loop``); None: no loops.
    sim_time : bool
        Run on simulated time (needs a fleet): deterministic, as fast as the CPU allows.
    seed : int, optional
        Seed of the service's random draws (test seeds, uids, upload jitter).
    rerun : str
        The live view of the loops: ``off``, ``serve``, ``save:FILE``... (`live_view.view.parse_mode`).
    spin : bool
        On real time, wait by spinning rather than sleeping (``--loop-wait spin``).
    upload : bool
        False: no backend at all, the records stay in the spool (benchmarks).
    """

    service: ServiceConfig = field(default_factory=ServiceConfig)
    fleet: Sequence[NodeConfig] = ()
    loops: LoopConfig | None = None
    sim_time: bool = False
    seed: int | None = None
    rerun: str = "off"
    spin: bool = False
    upload: bool = True


class Gateway:
    """One gateway: bus, simulated nodes, spool, backend, live loops, view and service.

    Parameters
    ----------
    settings : GatewaySettings
        Bus, backend, key and spool directory.
    plan : GatewayPlan
        What the run does.
    clock : Clock, optional
        The gateway's clock (default: a `SimClock` at the current second on simulated time, else
        the system's).
    backend : Backend or None, optional
        The backend client, the caller's to close (default: one of the gateway's own, from the
        settings; None: spool only).
    buses : (can.BusABC, can.BusABC or None), optional
        The gateway's bus and the nodes' connection, opened (and shut) by the caller: tests that
        put a bridge between them; default: both opened from the settings.
    tap : callable, optional
        Called with every frame the gateway sends, before it goes on the bus (tests record them).
    observer : RunObserver, optional
        Measurement hooks (`gateway.observer`).
    view : LoopView, optional
        A view of the loops of the caller's own, instead of the Rerun view of ``plan.rerun``.
    estimates : EstimateSource or None, optional
        Where the live loops get their estimates from (default: the backend; None: nameplate
        designs only).
    epoch_frames : bool, optional
        Whether the simulated nodes stamp their frames with epoch seconds (default: on simulated
        time, as the live loops' time base is the clock's UTC time) or with the clock's monotonic
        seconds (False: tests that write frames by hand on that time base).

    Raises
    ------
    ValueError
        A plan the protocol or the view cannot carry out (the message names the option).
    ViewStartError
        The Rerun view did not start.
    gateway.can.BusOpenError
        The bus did not open.
    """

    def __init__(
        self,
        settings: GatewaySettings,
        plan: GatewayPlan,
        *,
        clock: Clock | None = None,
        backend: Backend | Literal["settings"] | None = "settings",
        buses: tuple[can.BusABC, can.BusABC | None] | None = None,
        tap: Callable[[can.Message], None] | None = None,
        observer: RunObserver | None = None,
        view: LoopView | None = None,
        estimates: EstimateSource | Literal["backend"] | None = "backend",
        epoch_frames: bool | None = None,
    ) -> None:
        self.settings = settings
        self.plan = plan
        self.sim = plan.sim_time
        self.clock: Any = clock or (
            SimClock(datetime.now(UTC).replace(microsecond=0)) if self.sim else SystemClock()
        )
        self.observer = observer
        self.view: Any = view
        self._epoch_frames = self.sim if epoch_frames is None else epoch_frames
        self._estimates = estimates
        self.stopping = False
        self.proto = Protocol.load()
        plan.service.plan.check(self.proto)
        self._closers: list[tuple[int, Callable[[], None]]] = []  # (order of closing, close)
        try:
            self._wire(backend, buses, tap)
        except BaseException:
            self.close()
            raise

    def _wire(
        self,
        backend: Backend | Literal["settings"] | None,
        buses: tuple[can.BusABC, can.BusABC | None] | None,
        tap: Callable[[can.Message], None] | None,
    ) -> None:
        s, plan = self.settings, self.plan
        self.spool = Spool(s.spool_dir)
        if backend == "settings":  # the gateway's own client: closed with it
            key = s.api_key.get_secret_value() if s.api_key else None
            backend = Backend(s.backend_url, key) if plan.upload else None
            if backend is not None:
                self._closers.append((_BACKEND, backend.close))
        self.backend: Backend | None = backend
        if buses is None:
            self.bus = open_bus(s, preserve_timestamps=self.sim)
            self._closers.append((_BUSES, self.bus.shutdown))
            self.node_bus = open_bus(s, preserve_timestamps=self.sim) if plan.fleet else None
            if self.node_bus is not None:
                self._closers.append((_BUSES, self.node_bus.shutdown))
        else:
            self.bus, self.node_bus = buses
        self.send: Callable[[can.Message], None] = self.bus.send
        if tap is not None:
            bus_send = self.bus.send

            def send(msg: can.Message) -> None:
                tap(msg)
                bus_send(msg)

            self.send = send
        self.nodes: list[SimulatedNode] = []
        self.host: NodeHost | None = None
        if plan.fleet:
            assert self.node_bus is not None, "a fleet needs the nodes' bus connection"
            now = self.clock.monotonic()
            self.nodes = [
                SimulatedNode(c, self.proto, boot_at=now, observer=self.observer) for c in plan.fleet
            ]
            offset = self.clock.utcnow().timestamp() - now if self._epoch_frames else 0.0
            self.host = NodeHost(self.node_bus, self.nodes, self.proto, epoch_offset=offset)
        self.jobs: Jobs = self._jobs(_SERVICE_JOBS)
        self.loops = self._loops(plan.loops) if plan.loops is not None else None
        self.service = GatewayService(
            self.proto,
            self.send,
            self.clock,
            self.spool,
            self.backend,
            plan.service,
            self.jobs,
            random.Random(plan.seed),
            loops=self.loops,
        )

    def _jobs(self, order: int) -> Jobs:
        """A worker: in the caller's thread on simulated time (deterministic), else a thread."""
        if self.sim:
            return InlineJobs()
        jobs = ThreadJobs()
        self._closers.append((order, jobs.shutdown))
        return jobs

    def _loops(self, config: LoopConfig) -> LiveLoops:
        """The live loops, with their own job worker (a design must not wait behind an upload)."""
        from live_view.process import RerunProcess
        from live_view.view import RerunView, parse_mode

        parsed = parse_mode(self.plan.rerun or "off")
        if parsed.kind != "off" and self.view is None:
            # on simulated time the view is written in step (deterministic); live, a child
            # process sends it, so that logging never holds up the loop
            try:
                self.view = RerunView(parsed, ()) if self.sim else RerunProcess(parsed)
            except (RuntimeError, OSError) as exc:
                raise ViewStartError(f"cannot start the Rerun view: {exc}") from None
            self._closers.append((_VIEW, self.view.close))
        view: LoopView | None = self.view
        wall = (lambda: self.clock.utcnow().timestamp()) if self.sim else None
        loops = LiveLoops(
            self.proto,
            self.send,
            self.clock,
            config,
            self._jobs(_LOOP_JOBS),
            estimates=self.backend if self._estimates == "backend" else self._estimates,
            view=view,
            wall=wall,
            observer=self.observer,
        )
        self._closers.append((_LOOPS, loops.close))
        return loops

    def run(self, stop: Callable[[], bool], max_s: float | None = None) -> None:
        """Run until ``stop()`` is true, ``max_s`` passed on the gateway's clock, or `stopping` is set."""
        t0 = self.clock.monotonic()

        def done() -> bool:
            late = max_s is not None and self.clock.monotonic() - t0 >= max_s
            return self.stopping or late or stop()

        if self.sim:
            assert self.host is not None
            run_simulated(self.service, self.bus, self.host, self.clock, done)
        else:
            run_realtime(
                self.service, self.bus, done, host=self.host, spin=self.plan.spin, observer=self.observer
            )

    def close(self) -> None:
        """Stop the loops and the view, shut the workers and the buses, close the backend client."""
        closers, self._closers = self._closers, []
        for _, close in sorted(closers, key=lambda c: c[0]):  # stable: the buses in opening order
            close()
