"""Gateway benchmarks: decode and capture throughput, 8 actuators at 1 kHz live, CAN vs direct.

Run: ``.venv/bin/python bench/gateway.py [--realtime 8 16] [--seeds 10] [--cia402 4] [--parts 1,2,3,4]``.

1. **Throughput** (simulated time): the frames of N simultaneous 4 s, 1 kHz tests are generated
   once, then fed to the gateway service; its CPU time per frame (decode, integrity checks,
   record assembly, spooling) gives the frames/s one core decodes and so the largest number of
   1 kHz actuators one core can capture at once.
2. **Real time**: N simulated actuators on a virtual bus (their own thread, on the system clock),
   the gateway reading through python-can's Notifier, all N tests at once: frames lost (none
   allowed), wall time, and the CPU the gateway's threads used against the nodes' thread.
3. **CAN vs direct**: the same simulated test analysed from the record captured over CAN and from
   the node's own unrounded readings: the difference, in standard deviations of the estimate, is
   the effect of the protocol's quantisation.
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actuator.identification.record_parser import parse_record
from actuator.identification.records import analyze_record
from actuator.model.params import PARAMETER_NAMES
from gateway.app import Gateway, GatewayPlan
from gateway.can import NodeIdentity, TestAssembly, TestPlan, build_record
from gateway.can import protocol as wire
from gateway.can.protocol import Protocol
from gateway.clock import Clock, SimClock, SystemClock
from gateway.runtime import run_realtime
from gateway.service import ServiceConfig
from gateway.settings import GatewaySettings
from gateway.sim import NodeConfig, SimulatedNode
from gateway.sim.fleet import simulated_fleet

PROTO = Protocol.load()


def _frames_of_tests(
    nodes: list[SimulatedNode], commands: list[can.Message], plan: TestPlan
) -> list[can.Message]:
    """The frames the nodes send while each runs the test the gateway commanded."""
    by_node = {node.node_id: node for node in nodes}
    for msg in commands:
        decoded = PROTO.decode(msg)
        if decoded is not None and decoded.node in by_node:
            by_node[decoded.node].receive(decoded)
    frames: list[can.Message] = []
    t = 0.5
    while t < 0.5 + plan.duration_s + 0.1:
        t += 0.01
        batch: list[can.Message] = []
        for node in nodes:
            batch += node.advance(t)
        frames += sorted(batch, key=lambda m: m.timestamp)
    return frames


def throughput(n: int = 8) -> dict[str, float]:
    """Gateway CPU per frame on pre-generated traffic (no node simulation in the timing)."""
    plan = TestPlan(duration_s=4.0)
    nodes = [SimulatedNode(c, PROTO) for c in simulated_fleet(n, seed=1)]
    head = [m for node in nodes for m in node.advance(0.5)]
    commands: list[can.Message] = []
    with tempfile.TemporaryDirectory() as tmp:
        clock = SimClock()
        cfg = ServiceConfig(plan=plan, max_parallel=n)
        # no bus traffic: the commands the service sends are taken by the tap, the frames fed in
        bus = can.Bus(interface="virtual", channel=f"bench-{random.getrandbits(32):08x}")
        gw = _gateway(
            Path(tmp), GatewayPlan(service=cfg, sim_time=True, seed=0), clock, (bus, None), commands.append
        )
        svc = gw.service
        svc.tick(head)
        clock.advance(0.5)
        svc.tick()  # starts the n captures; the nodes then answer the commands it sent (each its seed)
        body = _frames_of_tests(nodes, commands, plan)
        chunks = [body[k : k + 500] for k in range(0, len(body), 500)]
        t0 = time.process_time()
        for chunk in chunks:
            clock.advance(0.01)
            svc.tick(chunk)
        clock.advance(0.2)
        svc.tick()
        cpu = time.process_time() - t0
        assert len(svc.records) == n, (len(svc.records), svc.attempt_failures)
        gw.close()
        bus.shutdown()
    data = sum(1 for m in body if m.arbitration_id & ~0xF == 0x280)
    per_frame = cpu / len(body)
    return {
        "frames": len(body),
        "test_data_frames": data,
        "cpu_s": cpu,
        "frames_per_cpu_s": len(body) / cpu,
        "capture_cpu_s_per_test": cpu / n,
        "actuators_1khz_per_core": 1.0 / (per_frame * (data / n / plan.duration_s + 10)),
    }


def _gateway(
    spool: Path,
    plan: GatewayPlan,
    clock: Clock,
    buses: tuple[can.BusABC, can.BusABC | None],
    tap: Callable[[can.Message], None] | None = None,
) -> Gateway:
    """The gateway as ``ema gateway`` builds it (`gateway.app`), without a backend."""
    return Gateway(GatewaySettings(spool_dir=spool), plan, clock=clock, backend=None, buses=buses, tap=tap)


def realtime(n: int, duration_s: float = 4.0) -> dict[str, Any]:
    """N nodes testing at once on the real clock; the gateway on its Notifier."""
    ch = f"bench-{random.getrandbits(32):08x}"
    gw_bus = can.Bus(interface="virtual", channel=ch)
    node_bus = can.Bus(interface="virtual", channel=ch)
    clock = SystemClock()
    stop = threading.Event()
    node_cpu = {"s": 0.0}

    with tempfile.TemporaryDirectory() as tmp:
        cfg = ServiceConfig(plan=TestPlan(duration_s=duration_s), max_parallel=n, max_attempts=1)
        plan = GatewayPlan(service=cfg, fleet=simulated_fleet(n, seed=2), seed=0)
        gw = _gateway(Path(tmp), plan, clock, (gw_bus, node_bus))
        svc, host, nodes = gw.service, gw.host, gw.nodes
        assert host is not None

        def run_nodes() -> None:  # the nodes in a thread of their own: their CPU is told apart
            t0 = time.thread_time()
            while not stop.is_set():
                host.poll(clock.monotonic())
                time.sleep(0.0005)
            node_cpu["s"] = time.thread_time() - t0

        svc.once = True
        thread = threading.Thread(target=run_nodes, daemon=True)
        thread.start()
        t_start = time.monotonic()
        cpu0 = time.process_time()
        run_realtime(svc, gw_bus, lambda: time.monotonic() - t_start > 0.5)
        svc.start_once()
        t_tests = time.monotonic()
        run_realtime(svc, gw_bus, lambda: svc.once_done or time.monotonic() - t_tests > duration_s + 10)
        wall = time.monotonic() - t_tests
        stop.set()
        thread.join()
        cpu = time.process_time() - cpu0
        gw.close()
    gw_bus.shutdown()
    node_bus.shutdown()
    sent = sum(node.tests_run for node in nodes)
    return {
        "n": n,
        "records": len(svc.records),
        "tests_completed_by_nodes": sent,
        "failures": svc.attempt_failures,
        "wall_s": wall,
        "cpu_total_s": cpu,
        "cpu_nodes_s": node_cpu["s"],
        "cpu_gateway_s": cpu - node_cpu["s"],
        "frames_sent": host.frames_sent,
    }


def capture_test(config: NodeConfig, plan: TestPlan) -> tuple[dict[str, Any], SimulatedNode]:
    """One test of a simulated node, its frames assembled into a record as the gateway does; and
    the node (its ``last_test`` holds its own unrounded readings)."""
    node = SimulatedNode(config, PROTO)
    frames = node.advance(0.5)
    ident = [PROTO.decode(f).payload for f in frames]  # type: ignore[union-attr]
    node.receive(wire.Decoded(config.node_id, plan.command(), 0.5))
    asm = TestAssembly(plan, PROTO)
    t = 0.5
    while not asm.finished:
        t += 0.05
        for f in node.advance(t):
            d = PROTO.decode(f)
            assert d is not None
            asm.add(d.payload)
    idp = next(p for p in ident if isinstance(p, wire.Identity))
    cp = next(p for p in ident if isinstance(p, wire.Constants))
    nid = NodeIdentity.from_frames(config.node_id, idp, cp)
    return build_record(nid, plan, asm.signals(), datetime.now(UTC)), node


def fidelity(seeds: int = 10) -> dict[str, Any]:
    """Estimates from the CAN record against those from the node's own readings, same test."""
    diffs: dict[str, list[float]] = {p: [] for p in PARAMETER_NAMES}
    rel: dict[str, list[float]] = {p: [] for p in PARAMETER_NAMES}
    for seed in range(seeds):
        plan = TestPlan(duration_s=4.0, seed=seed)
        can_rec, node = capture_test(NodeConfig(node_id=0, serial_number=1, seed=seed), plan)
        tr = node.last_test
        assert tr is not None
        direct = dict(can_rec)
        direct["signals"] = {"u": tr.u.tolist(), "i": tr.i.tolist(), "w": tr.w.tolist(), "x": tr.x.tolist()}
        a = analyze_record(parse_record(can_rec))
        b = analyze_record(parse_record(direct))
        assert a.accepted and b.accepted
        for p in PARAMETER_NAMES:
            diffs[p].append((a.parameters[p] - b.parameters[p]) / b.std[p])
            rel[p].append((a.parameters[p] - b.parameters[p]) / b.parameters[p])
    return {
        p: {
            "mean_abs_std": float(np.mean(np.abs(diffs[p]))),
            "max_abs_std": float(np.max(np.abs(diffs[p]))),
            "max_abs_rel_pct": 100 * float(np.max(np.abs(rel[p]))),
        }
        for p in PARAMETER_NAMES
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--realtime", type=int, nargs="*", default=[8, 16], metavar="N")
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--cia402", type=int, default=4, metavar="N", help="CiA 402 drives at once (0: skip)")
    ap.add_argument("--parts", default="1,2,3,4", metavar="P,..", help="which parts to run (default all)")
    args = ap.parse_args()
    parts = {p.strip() for p in args.parts.split(",")}
    dbc_per_drive: dict[int, float] = {}
    if "1" in parts:
        _throughput()
    if "2" in parts:
        for n in args.realtime:
            dbc_per_drive[n] = _realtime(n)
    if "3" in parts:
        _fidelity(args.seeds)
    if "4" in parts and args.cia402:
        from bench.gateway_cia402 import report

        n = args.cia402
        if n not in dbc_per_drive:
            rt = realtime(n)
            dbc_per_drive[n] = rt["cpu_gateway_s"] / n / rt["wall_s"]
        report(n, dbc_per_drive[n])


def _throughput() -> None:
    th = throughput(8)
    print("1. throughput (8 simultaneous 4 s tests at 1 kHz, gateway side only)")
    print(
        f"   {th['frames']:.0f} frames ({th['test_data_frames']:.0f} test data) in {th['cpu_s']:.2f} s CPU: "
        f"{th['frames_per_cpu_s']:,.0f} frames/s per core"
    )
    print(f"   capture of one 4 s test: {th['capture_cpu_s_per_test']:.3f} s CPU")
    n_core = th["actuators_1khz_per_core"]
    print(f"   largest number of 1 kHz actuators one core decodes and captures at once: {n_core:.0f}")


def _realtime(n: int) -> float:
    """Part 2 for N nodes; returns the gateway's CPU per node [fraction of a core]."""
    rt = realtime(n)
    lost = "none lost" if rt["records"] == n and not rt["failures"] else f"FAILURES {rt['failures']}"
    print(
        f"2. real time, {n} actuators at 1 kHz at once: {rt['records']}/{n} records, {lost}; "
        f"{rt['wall_s']:.2f} s wall for the 4 s tests"
    )
    print(
        f"   CPU: gateway {rt['cpu_gateway_s']:.2f} s ({100 * rt['cpu_gateway_s'] / rt['wall_s']:.0f} % "
        f"of a core, with python-can's reading and the loop's idle polling), simulated nodes "
        f"{rt['cpu_nodes_s']:.2f} s"
    )
    return float(rt["cpu_gateway_s"] / n / rt["wall_s"])


def _fidelity(seeds: int) -> None:
    fi = fidelity(seeds)
    print(f"3. CAN record vs the node's own readings, same test ({seeds} seeds): |difference| in std")
    for p, v in fi.items():
        print(
            f"   {p:<3} mean {v['mean_abs_std']:.3f} std, max {v['max_abs_std']:.3f} std "
            f"({v['max_abs_rel_pct']:.4f} % of the value)"
        )


if __name__ == "__main__":
    main()
