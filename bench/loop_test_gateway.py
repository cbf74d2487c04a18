"""Benchmark of the closed-loop identification test as the gateway runs it (section 4.1, in the product).

Simulated nodes (the 500 Hz PI current loop of `gateway.sim`, the reference sensor noise) on a
virtual CAN bus, the gateway's live PIP loop and its loop-test kind (`gateway.control.loop_test`,
the defaults of ``ema gateway --loop-test-every``: 10 s, +/-2 mm steps, 0.5 A RMS of 50 Hz noise,
band +/-4 mm), simulated time. Per seed (one node, its own noise seed and the test's): the record
the gateway spooled is identified (`actuator.identification.closed_loop`) and compared with the
load parameters as the loop sees them through the node's current loop
(`actuator.control.loop_experiment.effective_load_parameters`, the oracle of the simulator study).

Prints per parameter the mean error [%], its spread, the share within 2 reported std, the largest
excursion from home against the band, and the wall time per simulated second.

Run: ``.venv/bin/python bench/loop_test_gateway.py [--seeds 10]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from datetime import UTC, datetime
from pathlib import Path

os.environ.setdefault("RERUN_ANALYTICS", "0")
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import can
import numpy as np

from actuator.control.loop_experiment import effective_load_parameters
from actuator.identification.records import identify_record
from actuator.model.params import REFERENCE
from contract.loop_record import parse_loop_record
from gateway.app import Gateway, GatewayPlan
from gateway.clock import SimClock
from gateway.control import LoopConfig, LoopTestPlan
from gateway.service import ServiceConfig
from gateway.service.loop_schedule import LoopSchedule
from gateway.settings import GatewaySettings
from gateway.sim import NodeConfig
from gateway.sim.stories import Healthy

NAMES = ("mass_kg", "viscous_Ns_per_m", "coulomb_N", "offset_N")


def one_test(seed: int, spool_dir: Path, plan: LoopTestPlan) -> tuple[dict, float, float]:
    """Run one closed-loop test over the bus; returns the record, its max |x - home| and wall time."""
    clock = SimClock(datetime(2026, 6, 1, tzinfo=UTC))
    channel = f"bench-loop-{seed}-{os.getpid()}"
    gw_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    node_bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    schedule = LoopSchedule(plan=plan, every_s=3600.0, first_after_s=1.0)
    gw_plan = GatewayPlan(
        service=ServiceConfig(test_every_s=None, loop_tests=schedule),
        fleet=[NodeConfig(node_id=0, serial_number=1, story=Healthy(REFERENCE), seed=seed)],
        loops=LoopConfig(),
        sim_time=True,
        seed=seed,
        upload=False,
    )
    # the gateway as `ema gateway --closed-loop --sim-time` builds it (gateway.app)
    gw = Gateway(
        GatewaySettings(spool_dir=spool_dir), gw_plan, clock=clock, backend=None, buses=(gw_bus, node_bus)
    )
    sched = gw.service.loop_tests
    assert sched is not None
    t0 = time.perf_counter()
    try:
        gw.run(lambda: bool(sched.records or sched.failures), max_s=plan.duration_s + 5)
    finally:
        gw.close()
        gw_bus.shutdown()
        node_bus.shutdown()
    seconds = time.perf_counter() - t0
    if not sched.records:
        raise RuntimeError(f"seed {seed}: no record ({sched.failures})")
    rec = sched.records[0]
    x = np.asarray(rec["signals"]["x"], dtype=float)
    return rec, float(np.max(np.abs(x))), seconds


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=10, help="tests, one seed each (10)")
    args = parser.parse_args()
    plan = LoopTestPlan()
    truth = effective_load_parameters(REFERENCE)
    errors, z, excursions, walls = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.seeds):
            rec, excursion, seconds = one_test(seed, Path(tmp) / f"spool{seed}", plan)
            r = identify_record(parse_loop_record(rec))
            if not r.accepted:
                print(f"seed {seed}: refused: {r.reasons}")
                continue
            errors.append([r.parameters[k] - truth[k] for k in NAMES])
            z.append([(r.parameters[k] - truth[k]) / r.std[k] for k in NAMES])
            excursions.append(excursion)
            walls.append(seconds)
    e, zz = np.array(errors), np.array(z)
    print(
        f"== the gateway's closed-loop test over CAN: {len(errors)} of {args.seeds} accepted, "
        f"{plan.duration_s:g} s, steps +/-{1e3 * plan.step_m:g} mm, {plan.noise_rms_a:g} A rms "
        f"({plan.noise_bandwidth_hz:g} Hz), band +/-{1e3 * plan.band_m:g} mm =="
    )
    print("oracle: the reference's load parameters through the node's 500 Hz current loop")
    print(f"{'':<26}" + "".join(f"{k:>18}" for k in NAMES))
    print(f"{'truth':<26}" + "".join(f"{truth[k]:>18.6g}" for k in NAMES))
    # in % where the truth is not zero (mass, viscous friction), else in N (no Coulomb, no offset)
    scale = np.array([abs(truth[k]) / 100 if truth[k] else 1.0 for k in NAMES])
    unit = ["%" if truth[k] else "N" for k in NAMES]
    for label, values in (("mean error", e.mean(0) / scale), ("error spread", e.std(0) / scale)):
        cells = "".join(f"{v:>16.4g} {u}" for v, u in zip(values, unit, strict=True))
        print(f"{label + ' [% or N]':<26}{cells}")
    print(f"{'mean error / std':<26}" + "".join(f"{v:>18.2f}" for v in zz.mean(axis=0)))
    print(f"{'within 2 std':<26}" + "".join(f"{100 * v:>17.0f}%" for v in np.mean(np.abs(zz) <= 2, axis=0)))
    print(
        f"largest |x - home|: {1e3 * max(excursions):.2f} mm (band {1e3 * plan.band_m:g} mm); "
        f"wall time per test {np.median(walls):.1f} s median for {plan.duration_s + 1:g} s simulated"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
