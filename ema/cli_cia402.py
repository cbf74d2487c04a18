"""``ema gateway --profile cia402``: the gateway on CiA 402 drives, with optional simulated drives.

The options and settings are those of ``ema gateway`` (bus, spool, backend, schedule, --once,
--simulate with its stories and sensor faults); the profile adds the EDS, the vendor table, the
drive config file and the CST test's excitation. ``--sim-time`` runs the SYNC cycle in lock-step:
the simulated drives' physics advance one period per SYNC, so a test takes the CPU time it needs,
not its duration.
"""

from __future__ import annotations

import argparse
import logging
import math
import random
import sys
import time
from pathlib import Path
from typing import Any

__all__ = ["add_options", "check_options", "run_cia402"]

log = logging.getLogger("gateway")

# Options of the DBC profile that a CiA 402 drive cannot support, and why (said when given).
_NOT_WITH_CIA402 = (
    (
        "closed_loop",
        "--closed-loop is not available with --profile cia402: the live loop is the gateway's own "
        "position controller, which sends a current demand every control period in the EMA "
        "protocol's ControlDemand frames and reads its Feedback frames; a CiA 402 drive closes its "
        "position loop itself (cyclic synchronous position, mode 8). Use --profile dbc for the live "
        "loop (docs/control.md); for a drive in CSP, identify its logged loop data as ema.loop/1 "
        "(ema identify-loop, POST /api/v1/loop-tests: docs/closed-loop-identification.md)",
    ),
    (
        "rerun",
        "--rerun is not available with --profile cia402: the live view shows the gateway's closed "
        "loops (--closed-loop), which this profile does not run. To look at a CiA 402 test, use the "
        "dashboard's signals of the test, or keep its frames with --save-can DIR and read them "
        "with ema analyze --can-log FILE",
    ),
)


# The profile's own options and their defaults (None on the command line: "not given").
_DEFAULTS: dict[str, Any] = {
    "cst_amplitude": 1.0,
    "cst_bandwidth": 10.0,
    "cst_offset": 0.0,
    "sim_modes": "voltage,cst",
}


def add_options(g: Any) -> None:
    """The profile's options (group "CiA 402 drives")."""
    c = g.add_argument_group(
        "CiA 402 drives (--profile cia402)",
        "Standard CANopen servo drives through the canopen stack: found by their heartbeats, named "
        "from 0x1018, configured by SDO, sampled on SYNC through PDOs. See docs/gateway.md.",
    )
    c.add_argument(
        "--profile",
        choices=("dbc", "cia402"),
        default="dbc",
        help="the protocol on the bus: dbc (the EMA protocol, gateway/ema.dbc) or cia402 (default dbc)",
    )
    c.add_argument("--eds", metavar="FILE", help="the drives' EDS (default gateway/ema-drive.eds)")
    c.add_argument(
        "--vendors",
        metavar="FILE",
        help="vendor table of manufacturer objects (default gateway/cia402/vendors.toml)",
    )
    c.add_argument(
        "--drive-config", metavar="FILE", help="per-actuator constants CiA 402 does not define (TOML)"
    )
    c.add_argument(
        "--cst-amplitude",
        type=float,
        default=None,
        metavar="A",
        help="CST test: RMS of the current demand (1 A)",
    )
    c.add_argument(
        "--cst-bandwidth", type=float, default=None, metavar="HZ", help="CST test: noise bandwidth (10 Hz)"
    )
    c.add_argument("--cst-offset", type=float, default=None, metavar="A", help="CST test: DC offset (0 A)")
    c.add_argument(
        "--sim-modes",
        default=None,
        metavar="M,..",
        help="modes the simulated drives offer: voltage,cst (default) or cst alone (the mechanical test)",
    )


def check_options(args: argparse.Namespace) -> str | None:
    """A usage problem of the profile's options, or None; with ``--profile cia402`` it first fills
    in the defaults of the profile's own options left out (None marks them "not given", so that
    the DBC profile can refuse them rather than ignore them)."""
    if args.profile != "cia402":
        for opt in ("eds", "vendors", "drive_config", *_DEFAULTS):
            if getattr(args, opt) is not None:  # given, and the DBC profile would ignore it
                return f"--{opt.replace('_', '-')} is for --profile cia402"
        return None
    for opt, default in _DEFAULTS.items():
        if getattr(args, opt) is None:
            setattr(args, opt, default)
    for attr, why in _NOT_WITH_CIA402:
        # "--rerun off" asks for nothing: accepted, as on the DBC profile
        if getattr(args, attr) and getattr(args, attr) != "off":
            return why
    modes = [m.strip() for m in args.sim_modes.split(",") if m.strip()]
    if not modes or any(m not in ("voltage", "cst") for m in modes):
        return f"--sim-modes takes voltage and/or cst, got {args.sim_modes!r}"
    # the DBC profile's TestPlan.check refuses these before the bus; a drive would refuse each step
    for opt in ("amplitude", "bandwidth", "offset", "cst_amplitude", "cst_bandwidth", "cst_offset"):
        if not math.isfinite(getattr(args, opt)):
            return f"--{opt.replace('_', '-')} must be a finite number, got {getattr(args, opt)}"
    if not (args.cst_amplitude > 0 and args.cst_bandwidth > 0):
        return "--cst-amplitude and --cst-bandwidth must be above 0"
    from gateway.cia402.drive_test import interpolation_period

    period_us = 1e6 / args.rate
    if interpolation_period(1.0 / args.rate) is None:
        lo, hi = _expressible_near(period_us)
        return (
            f"--rate {args.rate:g} Hz: a CiA 402 drive is given its cycle in whole microseconds (0x1006) "
            f"and its interpolation period as at most 255 times a power of ten seconds (0x60C2), and "
            f"1e6/{args.rate:g} is {period_us:.6g} us; use a rate such as {1e6 / lo:.7g} ({lo} us) "
            f"or {1e6 / hi:.7g} ({hi} us)"
        )
    for opt in ("bandwidth", "cst_bandwidth"):
        if 2 * getattr(args, opt) >= args.rate:
            return f"--{opt.replace('_', '-')} must be below half the rate ({args.rate / 2:g} Hz)"
    return None


def _expressible_near(period_us: float) -> tuple[int, int]:
    """The nearest cycle periods [us] below and above ``period_us`` that 0x60C2 can express
    (1-255 us, then steps of 10 us to 2550, of 100 us to 25.5 ms, of 1 ms to 255 ms)."""
    below, above = 1, 255_000
    for step in (1, 10, 100, 1000):
        lo, hi = int(period_us // step) * step, (int(period_us // step) + 1) * step
        if step <= lo <= 255 * step:
            below = max(below, lo)
        if hi <= 255 * step:
            above = min(above, hi)
    return below, above


def _config(args: argparse.Namespace) -> Any:
    from actuator.identification.perturbation import PerturbationDesign
    from gateway.cia402.drive_config import load_drive_config
    from gateway.cia402.drive_test import CiaPlan
    from gateway.cia402.eds import load_eds
    from gateway.cia402.service import Cia402Config
    from gateway.cia402.vendors import load_vendors

    eds = Path(args.eds) if args.eds else None
    load_eds(eds)  # a bad EDS is refused before anything touches the bus
    plan = CiaPlan(
        duration_s=args.duration,
        rate_hz=args.rate,
        voltage=PerturbationDesign(args.signal, args.amplitude, args.bandwidth, args.offset),
        current=PerturbationDesign(args.signal, args.cst_amplitude, args.cst_bandwidth, args.cst_offset),
    )
    return Cia402Config(
        plan=plan,
        test_every_s=None if args.test_every <= 0 else args.test_every,
        max_parallel=args.max_parallel,
        lockstep=bool(args.sim_time),
        eds=eds,
        vendors=load_vendors(args.vendors),
        drive_config=load_drive_config(args.drive_config),
        can_log_dir=Path(args.save_can) if args.save_can else None,
        can_log_format=args.can_log_format,
    )


def run_cia402(args: argparse.Namespace, settings: Any, fleet: list[Any]) -> int:
    """Run the gateway on the cia402 profile; returns the exit status."""
    from gateway.can.bus import open_bus
    from gateway.cia402.drive_config import DriveConfigError
    from gateway.cia402.eds import EdsError
    from gateway.cia402.service import Cia402Service, run
    from gateway.cia402.sim_drive import MODE_CST, MODE_VOLTAGE, DriveHost, SimulatedDrive
    from gateway.cia402.vendors import VendorTableError
    from gateway.clock import SystemClock
    from gateway.jobs import ThreadJobs
    from gateway.service.spool import Spool
    from gateway.service.uploader import Backend

    try:
        config = _config(args)
    except (EdsError, VendorTableError, DriveConfigError) as exc:
        print(f"ema gateway: {exc}", file=sys.stderr)
        return 1
    try:
        spool = Spool(settings.spool_dir)
    except OSError as exc:  # as the DBC profile's: a file, a directory that cannot be made
        print(f"ema gateway: {exc}", file=sys.stderr)
        return 1
    key = settings.api_key.get_secret_value() if settings.api_key else None
    backend = Backend(settings.backend_url, key)
    bus = open_bus(settings)
    host = None
    if fleet:
        modes = [MODE_VOLTAGE if m.strip() == "voltage" else MODE_CST for m in args.sim_modes.split(",")]
        drives = [SimulatedDrive(c, config.eds, modes) for c in fleet]
        # on simulated time the host may pause the SYNC master longer than a live bus would
        host = DriveHost(open_bus(settings), drives, watchdog_s=1.0 if args.sim_time else 0.25)
    jobs = ThreadJobs()
    service = Cia402Service(bus, spool, backend, config, jobs, SystemClock(), random.Random(args.seed))
    where = f"{settings.can_interface}:{settings.can_channel}"
    sims = (
        f"; {len(fleet)} simulated CiA 402 drive(s), SYNC in {'lock-step' if args.sim_time else 'real time'}"
    )
    log.info("gateway (cia402) on %s%s", where, sims if fleet else "")
    log.info(
        "backend %s %s; spool %s",
        settings.backend_url,
        "with a gateway key" if backend.has_key else "WITHOUT an API key (tests stay in the spool)",
        spool.dir,
    )
    try:
        if args.once:
            return _once(service, spool, args.discover, config)
        t0 = time.monotonic()
        run(service, lambda: args.run_for is not None and time.monotonic() - t0 >= args.run_for)
        log.info("stopped; %d item(s) wait in the spool %s", len(spool), spool.dir)
        return 0
    except KeyboardInterrupt:
        log.info("interrupted; %d item(s) wait in the spool %s", len(spool), spool.dir)
        return 0
    finally:
        service.close()
        if host is not None:
            host.close()
        jobs.shutdown()
        backend.close()


def _once(service: Any, spool: Any, discover_s: float, config: Any) -> int:
    from gateway.cia402.service import run

    service.once = True
    t0 = time.monotonic()
    run(service, lambda: time.monotonic() - t0 >= discover_s and not service.busy)
    found = [d for d in service.drives.values() if d.ident is not None]
    if not found:
        print(f"ema gateway: no CiA 402 drive answered within {discover_s:g} s", file=sys.stderr)
        return 1
    log.info("once: %d drive(s) found: %s", len(found), ", ".join(d.name for d in found))
    service.start_once()
    plan = config.plan
    rounds = -(-len(found) // config.max_parallel)
    limit = rounds * config.max_attempts * (plan.duration_s * 3 + 10.0) + 30.0
    t1 = time.monotonic()
    run(service, lambda: service.once_done or time.monotonic() - t1 > limit)
    if not service.once_done:
        log.warning("once: gave up waiting after %.0f s", limit)
    report = service.drain_now()
    failed = sum(d.failures for d in found)
    log.info(
        "once: %d test(s) captured, %d failed; %d uploaded; %d item(s) in the spool",
        len(service.records),
        failed,
        len(service.uploaded),
        len(spool),
    )
    if len(spool) and report is not None and report.error:
        print(
            f"ema gateway: {report.error}: {len(spool)} item(s) kept in the spool {spool.dir}; "
            "they go up on the next run",
            file=sys.stderr,
        )
    return 0
