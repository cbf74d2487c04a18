"""``ema gateway``: the CAN gateway, with optional simulated actuators on a virtual bus.

Progress is logged in plain words on stderr, stamped with the gateway's clock (the simulated one
under ``--sim-time``). Errors a user can cause (a bus that will not open, a bad option) are one
line and a non-zero exit status.
"""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from collections.abc import Callable
from datetime import UTC, datetime
from typing import Any

from ema.cli_args import finite, positive
from ema.gateway_options import fleet_from_args, plan_from_args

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


def _start(args: argparse.Namespace) -> tuple[Any, Callable[[], None]]:
    """The gateway of ``gateway.app``, with the log on its clock; and what undoes the logging."""
    from gateway.app import Gateway, ViewStartError
    from gateway.clock import SimClock, SystemClock

    settings = _settings(args)
    try:
        plan = plan_from_args(args)
    except ValueError as exc:
        raise _UsageError(str(exc)) from None
    clock = SimClock(datetime.now(UTC).replace(microsecond=0)) if plan.sim_time else SystemClock()
    undo_logging = _setup_logging(clock, args.verbose - args.quiet)
    try:
        gw = Gateway(settings, plan, clock=clock)
    except ValueError as exc:
        undo_logging()
        raise _UsageError(str(exc)) from None
    except ViewStartError as exc:
        undo_logging()
        raise _GatewayError(str(exc)) from None
    except BaseException:
        undo_logging()
        raise
    _announce(gw, args)
    return gw, undo_logging


def _announce(gw: Any, a: argparse.Namespace) -> None:
    s, fleet = gw.settings, gw.plan.fleet
    where = f"{s.can_interface}:{s.can_channel}" + (f" at {s.can_bitrate} bit/s" if s.can_bitrate else "")
    sims = ""
    if fleet:
        stories = ", ".join(f"{c.serial_number:04d} {c.story.describe()}" for c in fleet)
        when = "simulated" if gw.sim else "real"
        sims = f"; {len(fleet)} simulated actuator(s) on {when} time ({stories})"
    log.info("gateway on %s%s", where, sims)
    key = "with a gateway key" if gw.backend.has_key else "WITHOUT an API key (tests stay in the spool)"
    log.info("backend %s %s; spool %s", s.backend_url, key, gw.spool.dir)
    if len(gw.spool):
        log.info("%d item(s) from earlier runs wait in the spool", len(gw.spool))
    if gw.loops is not None:
        c = gw.loops.config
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
    if gw.view is not None and getattr(gw.view, "url", None):
        log.info("Rerun viewer: %s", gw.view.url)
    elif a.rerun and a.rerun.startswith("save:"):
        log.info("recording the live loops to %s", a.rerun[5:])
    elif a.rerun and a.rerun != "off" and gw.loops is None:
        log.warning("--rerun %s shows the closed loops: give --closed-loop too", a.rerun)


class _UsageError(Exception):
    """A bad option: exit status 2."""


def _once(gw: Any, discover_s: float) -> int:
    svc = gw.service
    svc.once = True  # no scheduled tests while listening: the one test each starts after
    gw.run(lambda: False, max_s=discover_s)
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
    gw.run(lambda: svc.once_done, max_s=limit)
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
        gw, undo_logging = _start(args)
    except _UsageError as exc:
        raise _usage(args, str(exc)) from None
    except (BusOpenError, _GatewayError, OSError) as exc:
        print(f"ema gateway: {exc}", file=sys.stderr)
        return 1
    previous = _on_sigterm(gw)
    try:
        if args.once:
            return _once(gw, args.discover)
        gw.run(lambda: False, max_s=args.run_for)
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
        undo_logging()


def _cia402(args: argparse.Namespace) -> int:
    """``--profile cia402``: the same settings, fleet and logging, the CiA 402 service."""
    from ema.cli_cia402 import run_cia402
    from gateway.can.bus import BusOpenError
    from gateway.clock import SystemClock

    try:
        settings = _settings(args)
        fleet = fleet_from_args(args)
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


def _on_sigterm(gw: Any) -> Any:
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


# The gateway's number options: the types every subcommand shares.
_positive_float = positive(float)
_finite_float = finite(float)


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
        type=_finite_float,
        default=1.0 / 24,
        metavar="DAYS",
        help="days of ageing per hour (1/24: real time)",
    )
    sim.add_argument(
        "--start-age",
        type=_finite_float,
        default=0.0,
        metavar="DAYS",
        help="age of the actuators at start [days]",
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
        type=_finite_float,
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
        type=_finite_float,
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
