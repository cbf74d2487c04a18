"""``ema gateway``: the CAN gateway, with optional simulated actuators on a virtual bus.

Progress is logged in plain words on stderr, stamped with the gateway's clock (the simulated one
under ``--sim-time``). Errors a user can cause (a bus that will not open, a bad option) are one
line and a non-zero exit status.
"""

from __future__ import annotations

import argparse
import logging
import math
import random
import signal
import sys
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

__all__ = ["register"]

log = logging.getLogger("gateway")


class _GatewayError(Exception):
    """A one-line problem to report with exit status 1."""


class _ClockFormatter(logging.Formatter):
    def __init__(self, clock: Any) -> None:
        super().__init__("%(message)s")
        self.clock = clock

    def format(self, record: logging.LogRecord) -> str:
        stamp = self.clock.utcnow().strftime("%H:%M:%S.%f")[:-3]
        return f"{stamp} {super().format(record)}"


def _setup_logging(clock: Any, verbosity: int) -> Callable[[], None]:
    """Log the gateway's progress on stderr; returns what undoes it."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_ClockFormatter(clock))
    logger = logging.getLogger("gateway")
    saved = (logger.level, logger.propagate)
    logger.addHandler(handler)
    logger.propagate = False
    logger.setLevel(logging.DEBUG if verbosity > 0 else logging.INFO if verbosity == 0 else logging.WARNING)

    def undo() -> None:
        logger.removeHandler(handler)
        logger.setLevel(saved[0])
        logger.propagate = saved[1]

    return undo


def _settings(args: argparse.Namespace) -> Any:
    from pydantic import SecretStr, ValidationError

    from gateway.settings import GatewaySettings

    overrides: dict[str, Any] = {}
    for opt, name in (
        ("can_interface", "can_interface"),
        ("can_channel", "can_channel"),
        ("can_bitrate", "can_bitrate"),
        ("backend", "backend_url"),
        ("spool", "spool_dir"),
    ):
        value = getattr(args, opt)
        if value is not None:
            overrides[name] = value
    if args.api_key:
        overrides["api_key"] = SecretStr(args.api_key)
    try:
        return GatewaySettings(**overrides)
    except ValidationError as exc:
        err = exc.errors()[0]
        raise _GatewayError(f"bad setting {'.'.join(map(str, err['loc']))}: {err['msg']}") from None


def _loop_config(args: argparse.Namespace) -> Any:
    """The closed-loop settings (``--closed-loop`` and the ``--loop-*`` options), or None."""
    if not args.closed_loop:
        return None
    from actuator.control import Setpoint
    from gateway.control import LoopConfig, parse_selection

    return LoopConfig(
        select=parse_selection(args.closed_loop),
        setpoint=Setpoint(args.loop_profile, args.loop_amplitude * 1e-3, args.loop_period),
        wn_hz=args.loop_wn_hz,
        zeta=args.loop_zeta,
        accommodate=not args.no_accommodation,
        design_from=args.loop_design_from,
    )


_FAULT_KEYS = {"node", "sensor", "kind", "start", "end", "magnitude", "every"}


def _sensor_fault(text: str) -> tuple[str, Any]:
    """Parse ``node=1,sensor=velocity,kind=loss,start=20,end=24[,magnitude=M][,every=S]``."""
    from actuator.model.drive import FAULT_KINDS, SENSORS, SensorFault, fault_magnitude

    example = "node=1,sensor=velocity,kind=loss,start=20,end=24,every=30"
    fields: dict[str, str] = {}
    for part in text.split(","):
        key, sep, value = part.partition("=")
        if not sep or key.strip() not in _FAULT_KEYS:
            raise ValueError(
                f"--sensor-fault {text!r}: {part!r} is not one of {sorted(_FAULT_KEYS)}=VALUE; e.g. {example}"
            )
        fields[key.strip()] = value.strip()
    missing = [k for k in ("node", "sensor", "kind", "start") if k not in fields]
    if missing:
        raise ValueError(f"--sensor-fault {text!r} needs {', '.join(missing)}; e.g. {example}")
    if fields["sensor"] not in SENSORS:
        raise ValueError(
            f"--sensor-fault sensor must be one of {', '.join(SENSORS)}, got {fields['sensor']!r}"
        )
    if fields["kind"] not in FAULT_KINDS:
        raise ValueError(
            f"--sensor-fault kind must be one of {', '.join(FAULT_KINDS)}, got {fields['kind']!r}"
        )
    try:
        numbers = {k: float(fields[k]) for k in ("start", "end", "magnitude", "every") if k in fields}
    except ValueError:
        raise ValueError(
            f"--sensor-fault {text!r}: start, end, magnitude and every are numbers (s, s, unit, s)"
        ) from None
    start, end = numbers["start"], numbers.get("end", float("inf"))
    if not 0 <= start < end:
        raise ValueError(f"--sensor-fault needs 0 <= start < end, got start={start:g}, end={end:g}")
    every = numbers.get("every", float("inf"))
    if math.isfinite(every) and not every > end - start:
        raise ValueError(f"--sensor-fault every={every:g} must be longer than the fault ({end - start:g} s)")
    try:
        magnitude = fault_magnitude(fields["kind"], numbers.get("magnitude"))
    except ValueError as exc:
        raise ValueError(f"--sensor-fault {exc}") from None
    fault = SensorFault(fields["sensor"], fields["kind"], start, end, magnitude, every)
    return fields["node"], fault


def _with_faults(fleet: list[Any], specs: list[str]) -> list[Any]:
    """The simulated fleet with the ``--sensor-fault`` faults on their nodes."""
    from dataclasses import replace

    faults: dict[int, list[Any]] = {}
    for text in specs:
        node, fault = _sensor_fault(text)
        match = [c for c in fleet if node in (str(c.node_id), c.actuator_id)]
        if not match:
            names = ", ".join(f"{c.node_id} ({c.actuator_id})" for c in fleet)
            raise ValueError(f"--sensor-fault node={node}: no simulated node has that id; they are {names}")
        faults.setdefault(match[0].node_id, []).append(fault)
    return [replace(c, faults=(*c.faults, *faults.get(c.node_id, ()))) for c in fleet]


def _config(args: argparse.Namespace) -> Any:
    from actuator.identification.perturbation import PerturbationDesign
    from gateway.can import TestPlan
    from gateway.control.loop_test import LoopTestPlan
    from gateway.service.loop_schedule import LoopSchedule
    from gateway.service.service import ServiceConfig

    design = PerturbationDesign(args.signal, args.amplitude, args.bandwidth, args.offset)
    loop_plan = LoopTestPlan(
        duration_s=args.loop_test_duration,
        step_m=args.loop_test_step * 1e-3,
        noise_rms_a=args.loop_test_noise,
        band_m=args.loop_test_band * 1e-3,
    )
    try:
        loop_plan.check(args.rate)
    except ValueError as exc:
        raise ValueError(f"the closed-loop test (--loop-test-*): {exc}") from None
    every = args.loop_test_every
    return ServiceConfig(
        plan=TestPlan(args.duration, args.rate, design),
        test_every_s=None if args.test_every <= 0 else args.test_every,
        first_test_after_s=0.0,
        max_parallel=args.max_parallel,
        can_log_dir=Path(args.save_can) if args.save_can else None,
        can_log_format=args.can_log_format,
        rerun=args.rerun,
        loop_tests=LoopSchedule(loop_plan, None if every <= 0 else every),
    )


class _Gateway:
    """Everything one ``ema gateway`` run wires together."""

    def __init__(self, args: argparse.Namespace) -> None:
        from gateway.clock import SimClock, SystemClock

        self.args = args
        self.settings = _settings(args)
        self.sim = bool(args.sim_time)
        self.clock: Any = SimClock(datetime.now(UTC).replace(microsecond=0)) if self.sim else SystemClock()
        self.undo_logging = _setup_logging(self.clock, args.verbose - args.quiet)
        try:
            self._wire(args)
        except BaseException:
            self.undo_logging()
            raise

    def _wire(self, args: argparse.Namespace) -> None:
        from gateway.can.bus import open_bus
        from gateway.can.protocol import Protocol
        from gateway.jobs import InlineJobs, ThreadJobs
        from gateway.service.service import GatewayService
        from gateway.service.spool import Spool
        from gateway.service.uploader import Backend
        from gateway.sim import NodeHost, SimulatedNode
        from gateway.sim.fleet import simulated_fleet

        s = self.settings
        proto = Protocol.load()
        try:
            config = _config(args)
            config.plan.check(proto)
            fleet = (
                simulated_fleet(
                    args.simulate,
                    seed=args.seed or 0,
                    stories=args.story.split(","),
                    ageing_rate=args.age_rate * 24,
                    age_days=args.start_age,
                    thermal=args.thermal,
                )
                if args.simulate
                else []
            )
            if args.sensor_fault:
                if not fleet:
                    raise ValueError("--sensor-fault acts on simulated actuators: give --simulate N")
                fleet = _with_faults(fleet, args.sensor_fault)
            loop_config = _loop_config(args)
        except ValueError as exc:
            raise _UsageError(str(exc)) from None
        self.spool = Spool(s.spool_dir)
        key = s.api_key.get_secret_value() if s.api_key else None
        self.backend = Backend(s.backend_url, key)
        self.bus = open_bus(s, preserve_timestamps=self.sim)
        self.node_bus = None
        self.host = None
        if fleet:
            self.node_bus = open_bus(s, preserve_timestamps=self.sim)
            now = self.clock.monotonic()
            nodes = [SimulatedNode(cfg, proto, boot_at=now) for cfg in fleet]
            offset = self.clock.utcnow().timestamp() - now
            self.host = NodeHost(self.node_bus, nodes, proto, epoch_offset=offset if self.sim else 0.0)
        self.jobs: Any = InlineJobs() if self.sim else ThreadJobs()
        self.view: Any = None
        self.loops = None
        if loop_config is not None:
            self.loops = self._loops(proto, loop_config)
        self.service = GatewayService(
            proto,
            self.bus.send,
            self.clock,
            self.spool,
            self.backend,
            config,
            self.jobs,
            random.Random(args.seed),
            loops=self.loops,
        )
        self.stopping = False
        self._announce(fleet)

    def _loops(self, proto: Any, config: Any) -> Any:
        """The live loops, with their own job worker (a design must not wait behind an upload)."""
        from gateway.control import LiveLoops
        from gateway.jobs import InlineJobs, ThreadJobs
        from live_view.process import RerunProcess
        from live_view.view import RerunView, parse_mode

        try:
            parsed = parse_mode(self.args.rerun or "off")
        except ValueError as exc:
            raise _UsageError(str(exc)) from None
        if parsed.kind != "off":
            # on simulated time the view is written in step (deterministic); live, a child
            # process sends it, so that logging never holds up the loop
            self.view = self._view_or_fail(
                (lambda: RerunView(parsed, ())) if self.sim else (lambda: RerunProcess(parsed))
            )
        self.loop_jobs: Any = InlineJobs() if self.sim else ThreadJobs()
        wall = (lambda: self.clock.utcnow().timestamp()) if self.sim else None
        return LiveLoops(
            proto,
            self.bus.send,
            self.clock,
            config,
            self.loop_jobs,
            estimates=self.backend,
            view=self.view,
            wall=wall,
        )

    def _view_or_fail(self, make: Callable[[], Any]) -> Any:
        try:
            return make()
        except (RuntimeError, OSError) as exc:
            raise _GatewayError(f"cannot start the Rerun view: {exc}") from None

    def _announce(self, fleet: list[Any]) -> None:
        s, a = self.settings, self.args
        where = f"{s.can_interface}:{s.can_channel}" + (f" at {s.can_bitrate} bit/s" if s.can_bitrate else "")
        sims = ""
        if fleet:
            stories = ", ".join(f"{c.serial_number:04d} {c.story.describe()}" for c in fleet)
            when = "simulated" if self.sim else "real"
            sims = f"; {len(fleet)} simulated actuator(s) on {when} time ({stories})"
        log.info("gateway on %s%s", where, sims)
        key = "with a gateway key" if self.backend.has_key else "WITHOUT an API key (tests stay in the spool)"
        log.info("backend %s %s; spool %s", s.backend_url, key, self.spool.dir)
        if len(self.spool):
            log.info("%d item(s) from earlier runs wait in the spool", len(self.spool))
        if self.loops is not None:
            c = self.loops.config
            which = "every actuator" if c.select == ("all",) else ", ".join(c.select)
            sp = c.setpoint
            log.info(
                "closed loop on %s: PIP at %g Hz, zeta %g, %s of %g mm every %g s; FDIA %s",
                which,
                c.wn_hz,
                c.zeta,
                sp.kind,
                1e3 * sp.amplitude_m,
                sp.period_s,
                "accommodating" if c.accommodate else "detecting only",
            )
        if self.view is not None and getattr(self.view, "url", None):
            log.info("Rerun viewer: %s", self.view.url)
        elif a.rerun and a.rerun.startswith("save:"):
            log.info("recording the live loops to %s", a.rerun[5:])
        elif a.rerun and a.rerun != "off" and self.loops is None:
            log.warning("--rerun %s shows the closed loops: give --closed-loop too", a.rerun)

    def loop(self, stop: Callable[[], bool], max_s: float | None = None) -> None:
        """Run the service until ``stop()`` (or ``max_s`` on the gateway's clock, or a signal)."""
        from gateway.runtime import run_realtime, run_simulated

        t0 = self.clock.monotonic()

        def done() -> bool:
            late = max_s is not None and self.clock.monotonic() - t0 >= max_s
            return self.stopping or late or stop()

        if self.sim:
            assert self.host is not None
            run_simulated(self.service, self.bus, self.host, self.clock, done)
        else:
            run_realtime(self.service, self.bus, done, host=self.host, spin=self.args.loop_wait == "spin")

    def close(self) -> None:
        if self.loops is not None:
            self.loops.close()
        if self.view is not None:
            self.view.close()
        if hasattr(getattr(self, "loop_jobs", None), "shutdown"):
            self.loop_jobs.shutdown()
        for bus in (self.bus, self.node_bus):
            if bus is not None:
                bus.shutdown()
        if hasattr(self.jobs, "shutdown"):
            self.jobs.shutdown()
        self.backend.close()
        self.undo_logging()


class _UsageError(Exception):
    """A bad option: exit status 2."""


def _once(gw: _Gateway, discover_s: float) -> int:
    svc = gw.service
    svc.once = True  # no scheduled tests while listening: the one test each starts after
    gw.loop(lambda: False, max_s=discover_s)
    found = [st for st in svc.nodes.values() if st.identity is not None]
    if not found:
        s = gw.settings
        raise _GatewayError(
            f"no actuator answered on {s.can_interface}:{s.can_channel} within {discover_s:g} s"
        )
    log.info("once: %d actuator(s) found: %s", len(found), ", ".join(st.name for st in found))
    svc.start_once()
    plan, cfg = svc.config.plan, svc.config
    rounds = -(-len(found) // cfg.max_parallel)
    limit = rounds * cfg.max_attempts * (plan.duration_s + 5.0) + 30.0
    gw.loop(lambda: svc.once_done, max_s=limit)
    if not svc.once_done:
        log.warning("once: gave up waiting after %.0f s", limit)
    report = svc.drain_now()
    failed = sum(st.failures for st in found)
    waiting = len(gw.spool)
    log.info(
        "once: %d test(s) captured, %d failed; %d uploaded; %d item(s) in the spool",
        len(svc.records),
        failed,
        len(svc.uploaded),
        waiting,
    )
    if waiting and report is not None and report.error:
        print(
            f"ema gateway: {report.error}: {waiting} item(s) kept in the spool {gw.spool.dir}; "
            "they go up on the next run",
            file=sys.stderr,
        )
    return 0


def cmd_gateway(args: argparse.Namespace) -> int:
    """Run the gateway (``--once``: test every actuator found once, upload, exit)."""
    from ema.cli_cia402 import check_options
    from gateway.can.bus import BusOpenError

    if args.sim_time and not args.simulate:
        raise _usage(args, "--sim-time runs simulated actuators: give --simulate N")
    problem = check_options(args)
    if problem:
        raise _usage(args, problem)
    if args.once and args.closed_loop:
        raise _usage(args, "--once tests and exits; drop --closed-loop (or --once)")
    if args.loop_test_every > 0 and not args.closed_loop:
        raise _usage(args, "--loop-test-every runs on the live loops: give --closed-loop too")
    if args.simulate and (args.can_interface or "virtual") != "virtual":
        raise _usage(
            args, "--simulate puts the actuators on a virtual bus: drop --can-interface or use virtual"
        )
    if args.profile == "cia402":
        return _cia402(args)
    try:
        gw = _Gateway(args)
    except _UsageError as exc:
        raise _usage(args, str(exc)) from None
    except (BusOpenError, _GatewayError, OSError) as exc:
        print(f"ema gateway: {exc}", file=sys.stderr)
        return 1
    previous = _on_sigterm(gw)
    try:
        if args.once:
            return _once(gw, args.discover)
        gw.loop(lambda: False, max_s=args.run_for)
        log.info("stopped; %d item(s) wait in the spool %s", len(gw.spool), gw.spool.dir)
        return 0
    except _GatewayError as exc:
        print(f"ema gateway: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        log.info("interrupted; %d item(s) wait in the spool %s", len(gw.spool), gw.spool.dir)
        return 0
    except Exception as exc:  # python-can raises CanError subclasses on a failing bus
        import can

        if isinstance(exc, can.CanError):
            print(f"ema gateway: the CAN bus failed: {exc}", file=sys.stderr)
            return 1
        raise
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
        gw.close()


def _cia402(args: argparse.Namespace) -> int:
    """``--profile cia402``: the same settings, fleet and logging, the CiA 402 service."""
    from ema.cli_cia402 import run_cia402
    from gateway.can.bus import BusOpenError
    from gateway.clock import SystemClock
    from gateway.sim.fleet import simulated_fleet

    try:
        settings = _settings(args)
        fleet = (
            simulated_fleet(
                args.simulate,
                seed=args.seed or 0,
                stories=args.story.split(","),
                ageing_rate=args.age_rate * 24,
                age_days=args.start_age,
            )
            if args.simulate
            else []
        )
        if args.sensor_fault:
            if not fleet:
                raise ValueError("--sensor-fault acts on simulated actuators: give --simulate N")
            fleet = _with_faults(fleet, args.sensor_fault)
    except ValueError as exc:
        raise _usage(args, str(exc)) from None
    except _GatewayError as exc:
        print(f"ema gateway: {exc}", file=sys.stderr)
        return 1
    undo = _setup_logging(SystemClock(), args.verbose - args.quiet)
    try:
        return run_cia402(args, settings, fleet)
    except BusOpenError as exc:
        print(f"ema gateway: {exc}", file=sys.stderr)
        return 1
    finally:
        undo()


def _on_sigterm(gw: _Gateway) -> Any:
    """Stop the loop cleanly on SIGTERM (docker stop); returns the previous handler."""

    def stop(signum: int, frame: Any) -> None:
        gw.stopping = True

    try:
        return signal.signal(signal.SIGTERM, stop)
    except ValueError:  # not the main thread (tests): the spool makes a hard stop safe anyway
        return None


def _usage(args: argparse.Namespace, text: str) -> Exception:
    from ema.cli_args import UsageError

    return UsageError(text)


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text}")
    return v


def _count(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"cannot be negative, got {text}")
    return v


def _positive_int(text: str) -> int:
    v = _count(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {text}")
    return v


def register(sub: Any) -> None:
    """Add ``gateway`` to the ``ema`` parser."""
    g = sub.add_parser(
        "gateway",
        help="run the CAN gateway: find actuators, run perturbation tests, upload (store and forward)",
        description="Find the actuators on a CAN bus, run perturbation tests on a schedule and when the "
        "backend asks, upload the records (kept in a spool until the backend confirms them). "
        "Settings also come from EMA_CAN_INTERFACE, EMA_CAN_CHANNEL, EMA_CAN_BITRATE, EMA_BACKEND_URL, "
        "EMA_API_KEY and EMA_SPOOL_DIR.",
    )
    bus = g.add_argument_group("bus")
    bus.add_argument("--can-interface", metavar="I", help="python-can interface (default virtual; socketcan)")
    bus.add_argument("--can-channel", metavar="C", help="channel (default ema; can0 for socketcan)")
    bus.add_argument("--can-bitrate", type=_count, metavar="B", help="bit/s, where the interface sets it")
    sim = g.add_argument_group("simulation")
    sim.add_argument(
        "--simulate", type=_count, default=0, metavar="N", help="N simulated actuators in-process"
    )
    sim.add_argument(
        "--story",
        default="healthy",
        metavar="S,..",
        help="health stories, one for all or one per node: healthy, friction[:PCT_PER_DAY], "
        "winding[:R_PCT:L_PCT] (default healthy)",
    )
    sim.add_argument(
        "--thermal",
        default="none",
        metavar="T",
        help="temperature of the simulated actuators: none (no sensor), day (a -10..60 C day: ambient "
        "cycle and self-heating at work) or day:MEAN_C:AMPLITUDE_K:WORK_RISE_K (default none)",
    )
    sim.add_argument(
        "--age-rate",
        type=float,
        default=1.0 / 24,
        metavar="DAYS",
        help="days of ageing per hour (1/24: real time)",
    )
    sim.add_argument(
        "--start-age", type=float, default=0.0, metavar="DAYS", help="age of the actuators at start [days]"
    )
    sim.add_argument(
        "--sim-time", action="store_true", help="run on simulated time, as fast as the CPU allows"
    )
    sim.add_argument(
        "--seed", type=int, default=None, help="seed of the simulated fleet and the test excitations"
    )
    up = g.add_argument_group("upload")
    up.add_argument("--backend", metavar="URL", help="backend URL (default http://127.0.0.1:8000)")
    up.add_argument("--api-key", metavar="K", help="a gateway key (default: EMA_API_KEY)")
    up.add_argument("--spool", metavar="DIR", help="store-and-forward directory (default data/spool)")
    tests = g.add_argument_group("tests")
    tests.add_argument("--once", action="store_true", help="test every actuator found once, upload, exit")
    tests.add_argument(
        "--discover",
        type=_positive_float,
        default=1.0,
        metavar="S",
        help="with --once: listen S s for actuators (1)",
    )
    tests.add_argument(
        "--test-every",
        type=float,
        default=86400.0,
        metavar="S",
        help="seconds between tests of an actuator (86400; 0: on request only)",
    )
    tests.add_argument("--duration", type=_positive_float, default=4.0, metavar="S", help="test length (4 s)")
    tests.add_argument(
        "--rate", type=_positive_float, default=1000.0, metavar="HZ", help="sample rate (1000)"
    )
    tests.add_argument("--signal", choices=("noise", "prbs"), default="noise", help="excitation")
    tests.add_argument("--amplitude", type=_positive_float, default=2.0, metavar="V", help="RMS (2 V)")
    tests.add_argument(
        "--bandwidth", type=_positive_float, default=100.0, metavar="HZ", help="noise bandwidth (100 Hz)"
    )
    tests.add_argument("--offset", type=float, default=2.0, metavar="V", help="DC offset (2 V)")
    tests.add_argument("--max-parallel", type=_positive_int, default=4, metavar="N", help="tests at once (4)")
    tests.add_argument("--save-can", metavar="DIR", help="save each test's raw CAN frames in DIR")
    tests.add_argument("--can-log-format", choices=("blf", "asc"), default="blf", help="format of those logs")
    loop = g.add_argument_group(
        "closed loop",
        "Run the PIP position loop with the FDIA observer bank at the nodes' control rate (1 kHz), "
        "over CAN: the gateway answers each Feedback frame with a current demand. A loop hands its "
        "actuator over for each perturbation test and re-designs itself from the backend's latest "
        "accepted estimate when it changes.",
    )
    loop.add_argument(
        "--closed-loop",
        metavar="WHICH",
        help="'all', or actuator ids and node ids, e.g. EMA-0001,EMA-0002 or 0,1",
    )
    loop.add_argument(
        "--loop-profile", choices=("steps", "sine", "hold"), default="steps", help="position demand (steps)"
    )
    loop.add_argument(
        "--loop-amplitude",
        type=_positive_float,
        default=1.0,
        metavar="MM",
        help="step or sine amplitude (1 mm)",
    )
    loop.add_argument(
        "--loop-period", type=_positive_float, default=4.0, metavar="S", help="profile period (4 s)"
    )
    loop.add_argument(
        "--loop-wn-hz", type=_positive_float, default=2.0, metavar="HZ", help="natural frequency (2 Hz)"
    )
    loop.add_argument(
        "--loop-zeta", type=_positive_float, default=0.5, metavar="Z", help="damping ratio (0.5)"
    )
    loop.add_argument(
        "--no-accommodation",
        action="store_true",
        help="FDIA detects and flags only; the controller keeps the measured signals",
    )
    loop.add_argument(
        "--loop-wait",
        choices=("sleep", "spin"),
        default="sleep",
        help="between samples: sleep, or spin (wakes within microseconds; takes a core)",
    )
    loop.add_argument(
        "--loop-design-from",
        choices=("tests", "loop-tests"),
        default="tests",
        help="re-design each loop from the latest accepted perturbation test (tests, the default) "
        "or closed-loop identification (loop-tests: J, D, Kt from its mass, friction, force/A)",
    )
    loop.add_argument(
        "--loop-test-every",
        type=float,
        default=0.0,
        metavar="S",
        help="seconds between closed-loop identification tests of an actuator under --closed-loop: "
        "steps plus noise on the current demand, the loop stays closed, the record goes up as "
        "ema.loop/1 (0: none, the default)",
    )
    loop.add_argument(
        "--loop-test-duration", type=_positive_float, default=10.0, metavar="S", help="its length (10 s)"
    )
    loop.add_argument(
        "--loop-test-step", type=_positive_float, default=2.0, metavar="MM", help="steps about home (2 mm)"
    )
    loop.add_argument(
        "--loop-test-noise",
        type=float,
        default=0.5,
        metavar="A",
        help="RMS of the noise added to the current demand (0.5 A, 50 Hz band)",
    )
    loop.add_argument(
        "--loop-test-band",
        type=_positive_float,
        default=4.0,
        metavar="MM",
        help="the position stays within home +/- this; the noise is muted near the edge (4 mm)",
    )
    loop.add_argument(
        "--rerun",
        metavar="MODE",
        help="live view of the loops: serve (web viewer on loopback; its URL is logged), "
        "save:FILE.rrd, or off (default)",
    )
    sim.add_argument(
        "--sensor-fault",
        action="append",
        default=[],
        metavar="SPEC",
        help="a sensor fault on a simulated node, times in seconds from start, e.g. "
        "node=1,sensor=velocity,kind=loss,start=20,end=24,every=30 (kinds: loss, stuck, bias, "
        "drift, noise, gain; magnitude=M in the sensor's unit); repeatable",
    )
    from ema.cli_cia402 import add_options

    add_options(g)
    g.add_argument("--run-for", type=_positive_float, metavar="S", help="stop after S seconds")
    g.add_argument("-v", "--verbose", action="count", default=0, help="more detail")
    g.add_argument("-q", "--quiet", action="count", default=0, help="warnings only")
    g.set_defaults(func=cmd_gateway)
