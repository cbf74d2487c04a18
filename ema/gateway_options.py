"""From the options of ``ema gateway`` to a `gateway.app.GatewayPlan`: the test, the simulated
fleet and its sensor faults, the live loops. A bad option is a ValueError naming it, in one line.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

__all__ = ["fleet_from_args", "loop_config_from_args", "plan_from_args"]


def loop_config_from_args(args: argparse.Namespace) -> Any:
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


def _with_faults(fleet: list[Any], specs: list[str], first_node: int = 0) -> list[Any]:
    """The simulated fleet with the ``--sensor-fault`` faults on their nodes (``node=`` is the
    node id on the bus: the fleet's ``node_id`` + ``first_node``, 1 for CiA 402 drives)."""
    from dataclasses import replace

    faults: dict[int, list[Any]] = {}
    for text in specs:
        node, fault = _sensor_fault(text)
        match = [c for c in fleet if node in (str(c.node_id + first_node), c.actuator_id)]
        if not match:
            names = ", ".join(f"{c.node_id + first_node} ({c.actuator_id})" for c in fleet)
            raise ValueError(f"--sensor-fault node={node}: no simulated node has that id; they are {names}")
        faults.setdefault(match[0].node_id, []).append(fault)
    return [replace(c, faults=(*c.faults, *faults.get(c.node_id, ()))) for c in fleet]


def plan_from_args(args: argparse.Namespace) -> Any:
    """The run the options ask for (ValueError: a bad option, in one line)."""
    from actuator.identification import PerturbationDesign
    from gateway.app import GatewayPlan
    from gateway.can import TestPlan
    from gateway.control import LoopTestPlan
    from gateway.service import LoopSchedule, ServiceConfig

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
    config = ServiceConfig(
        plan=TestPlan(args.duration, args.rate, design),
        test_every_s=None if args.test_every <= 0 else args.test_every,
        first_test_after_s=0.0,
        max_parallel=args.max_parallel,
        can_log_dir=Path(args.save_can) if args.save_can else None,
        can_log_format=args.can_log_format,
        rerun=args.rerun,
        loop_tests=LoopSchedule(loop_plan, None if every <= 0 else every),
    )
    fleet = fleet_from_args(args)
    return GatewayPlan(
        service=config,
        fleet=tuple(fleet),
        loops=loop_config_from_args(args),
        sim_time=bool(args.sim_time),
        seed=args.seed,
        rerun=args.rerun or "off",
        spin=args.loop_wait == "spin",
    )


def fleet_from_args(args: argparse.Namespace) -> list[Any]:
    """The simulated fleet of ``--simulate N`` (empty without it), with its ``--sensor-fault`` faults."""
    from gateway.sim import simulated_fleet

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
        # a CiA 402 simulated drive is node node_id + 1 (`gateway.cia402.sim_drive`)
        first = 1 if getattr(args, "profile", "dbc") == "cia402" else 0
        fleet = _with_faults(fleet, args.sensor_fault, first)
    return fleet
