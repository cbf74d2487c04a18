"""The cia402 profile's figures for ``bench/gateway.py``: 4 CiA 402 drives at 1 kHz at once.

1. **Real time**: N simulated CiA 402 drives (``canopen.LocalNode``, their own network thread)
   and the gateway's `Cia402Service` on one virtual bus, all N tests at once at 1 kHz with the
   SYNC paced by the wall clock: records, samples lost (none allowed), late SYNCs, and the CPU of
   the gateway's threads against the drives' threads, per drive, beside the DBC profile's.
   **Frames**: a tap on the bus (a third listener, as a logger would be) keeps every frame; the
   tests are read back from it (`gateway.cia402.log_reader`) and, per drive, its SYNCs, demands
   and TPDOs counted against one of each per sample: a frame lost anywhere on the way (not sent,
   not delivered, answered after the next SYNC) shows as a missing TPDO, and the read-back
   records must equal the live ones sample for sample.
2. **Against the DBC profile**: each record's test (its unit, its seed) is run again on the DBC
   profile's simulated node and captured through `gateway.can.capture`; the estimates of the two
   records differ by |a - b| / std, which must stay below 0.2.
"""

from __future__ import annotations

import os
import random
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import can

from actuator.identification.perturbation import PerturbationDesign
from actuator.identification.record_parser import parse_record
from actuator.identification.records import analyze_record
from actuator.model.params import PARAMETER_NAMES
from bench.gateway import capture_test
from gateway.can.capture import TestPlan
from gateway.can.protocol import Protocol
from gateway.cia402.drive_test import CiaPlan
from gateway.cia402.service import Cia402Config, Cia402Service
from gateway.cia402.sim_drive import DriveHost, SimulatedDrive
from gateway.service.spool import Spool
from gateway.sim.fleet import simulated_fleet
from gateway.sim.node import NodeConfig

PROTO = Protocol.load()


def _thread_cpu(native_ids: list[int]) -> float:
    """CPU seconds (user + system) of these threads of this process, from /proc."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for tid in native_ids:
        try:
            fields = Path(f"/proc/self/task/{tid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        total += (int(fields[11]) + int(fields[12])) / tick
    return total


def _drive_threads(host: DriveHost) -> list[int]:
    notifier = host.network.notifier
    readers = getattr(notifier, "_readers", [])
    threads = [t for t in readers if isinstance(t, threading.Thread)] + [host._watchdog]
    return [t.native_id for t in threads if t.native_id is not None]


def realtime(n: int = 4, duration_s: float = 4.0, seed: int = 3) -> dict[str, Any]:
    """N CiA 402 drives tested at once at 1 kHz on the real clock."""
    ch = f"bench-cia-{random.getrandbits(32):08x}"
    fleet = simulated_fleet(n, seed=seed)
    host = DriveHost(can.Bus(interface="virtual", channel=ch), [SimulatedDrive(c) for c in fleet])
    drive_ids = _drive_threads(host)
    tap = can.Bus(interface="virtual", channel=ch)  # queues every frame (unbounded) for `frames`
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Cia402Config(
            plan=CiaPlan(duration_s=duration_s, rate_hz=1000.0),
            test_every_s=None,
            max_parallel=n,
            max_attempts=1,
        )
        cpu0, drives0 = time.process_time(), _thread_cpu(drive_ids)
        svc = Cia402Service(
            can.Bus(interface="virtual", channel=ch), Spool(Path(tmp)), None, cfg, rng=random.Random(seed)
        )
        try:
            svc.once = True
            t0 = time.monotonic()
            while len([d for d in svc.drives.values() if d.ident]) < n and time.monotonic() - t0 < 10:
                svc.tick()
                time.sleep(0.02)
            svc.start_once()
            t1 = time.monotonic()
            while not svc.once_done and time.monotonic() - t1 < duration_s + 30:
                svc.tick()
                time.sleep(0.02)
            wall = time.monotonic() - t1
            stats = svc.cycle.stats
        finally:
            drive_cpu = _thread_cpu(drive_ids) - drives0
            svc.close()
            cpu = time.process_time() - cpu0
            host.close()
    heard = _drain(tap)
    lost = sum(r["capture"]["lost_samples"] for r in svc.records)
    return {
        "frames": frame_counts(heard, svc.records),
        "n": n,
        "records": svc.records,
        "failures": svc.attempt_failures,
        "lost": lost,
        "wall_s": wall,
        "cpu_gateway_s": cpu - drive_cpu,
        "cpu_drives_s": drive_cpu,
        "cycles": stats.cycles,
        "late": stats.late,
        "worst_late_ms": 1e3 * stats.worst_late_s,
        "fleet": fleet,
    }


def _drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(timeout=0)) is not None:
        out.append(msg)
    bus.shutdown()
    return out


def frame_counts(frames: list[can.Message], live: list[dict[str, Any]]) -> dict[str, Any]:
    """What the tap heard of each test: per drive its samples (SYNCs with its demand), the TPDO
    frames it answered with, the samples missing a TPDO, exact copies, and whether the tests read
    back from the frames equal the live records (every sample of i, w, x and the demand)."""
    from gateway.cia402.drive_config import load_drive_config
    from gateway.cia402.eds import load_eds
    from gateway.cia402.log_reader import tests_from_cia402_log
    from gateway.cia402.vendors import load_vendors

    frames = sorted(frames, key=lambda m: m.timestamp)
    back = tests_from_cia402_log(frames, load_eds(), load_vendors(), load_drive_config(None))
    by_id = {r["actuator_id"]: r for r in live}
    out: dict[str, Any] = {"sync": sum(1 for m in frames if m.arbitration_id == 0x080), "drives": {}}
    for t in back:
        rec = t.record
        if rec is None or t.actuator_id not in by_id:
            out["drives"][t.actuator_id or f"node {t.node_id}"] = {"error": t.failure}
            continue
        n = rec["capture"]["samples"]
        # the test's frames: from its first SYNC to the SYNC after its last (two TPDOs a sample)
        syncs = [m.timestamp for m in frames if m.arbitration_id == 0x080 and m.timestamp >= t.started]
        end = syncs[n] if len(syncs) > n else float("inf")
        ids = (0x180 + t.node_id, 0x280 + t.node_id)
        tpdo = sum(1 for m in frames if m.arbitration_id in ids and t.started <= m.timestamp < end)
        same = rec["signals"] == by_id[t.actuator_id]["signals"]
        out["drives"][t.actuator_id] = {
            "samples": n,
            "missing": rec["capture"]["lost_samples"],
            "repeated": rec["capture"]["repeated_frames"],
            "tpdo_heard": tpdo,
            "same_as_live": same,
        }
    return out


def dbc_record(
    config: NodeConfig, seed: int, duration_s: float, design: PerturbationDesign
) -> dict[str, Any]:
    """The same test (unit, seed, excitation) on the DBC profile's simulated node, from its frames."""
    return capture_test(config, TestPlan(duration_s=duration_s, seed=seed, design=design))[0]


def against_dbc(rt: dict[str, Any]) -> tuple[dict[str, float], list[str]]:
    """Largest |cia402 - dbc| / std per parameter over the real-time run's records, and the
    records the analysis refused (with the reason: say it, do not compare them)."""
    worst = dict.fromkeys(PARAMETER_NAMES, 0.0)
    refused: list[str] = []
    for rec in rt["records"]:
        k = int(rec["actuator_id"].split("-")[1]) - 1
        cfg = rt["fleet"][k]
        ex = rec["excitation"]
        design = PerturbationDesign(ex["signal"], ex["amplitude_v"], ex["bandwidth_hz"], ex["offset_v"])
        ref = analyze_record(
            parse_record(dbc_record(cfg, ex["seed"], len(rec["signals"]["u"]) / 1000.0, design))
        )
        got = analyze_record(parse_record(rec))
        if not (ref.accepted and got.accepted):
            refused.append(f"{rec['actuator_id']}: {(got.reasons or ref.reasons)[0]}")
            continue
        for p in PARAMETER_NAMES:
            worst[p] = max(worst[p], abs(got.parameters[p] - ref.parameters[p]) / ref.std[p])
    return worst, refused


def report(n: int = 4, dbc_cpu_per_drive_s: float | None = None) -> None:
    """Print the figures."""
    rt = realtime(n)
    ok = len(rt["records"]) == n and not rt["failures"] and rt["lost"] == 0
    print(
        f"4. CiA 402, {n} drives tested at 1 kHz at once (canopen, SYNC paced in real time): "
        f"{len(rt['records'])}/{n} records, {rt['lost']} samples lost"
        f"{'' if ok else ' FAILED: ' + str(rt['failures'])}; "
        f"{rt['wall_s']:.2f} s wall for the 4 s tests; {rt['cycles']} SYNC cycles, {rt['late']} late by more "
        f"than half a period (worst {rt['worst_late_ms']:.1f} ms)"
    )
    fr = rt["frames"]
    drives = fr["drives"].values()
    missing = sum(d.get("missing", 0) for d in drives)
    frames_lost = sum(max(0, 2 * d["samples"] - d["tpdo_heard"]) for d in drives if "samples" in d)
    same = all(d.get("same_as_live") for d in drives) and len(fr["drives"]) == n
    late = "" if not missing else f" ({missing - frames_lost} null samples: answered after the next SYNC)"
    print(
        f"   frames on the bus (a tap, read back by gateway.cia402.log_reader): {fr['sync']} SYNC; "
        + ", ".join(
            f"{aid} {d['samples']} samples, {d['tpdo_heard']}/{2 * d['samples']} TPDO, {d['missing']} missing"
            if "samples" in d
            else f"{aid}: {d['error']}"
            for aid, d in sorted(fr["drives"].items())
        )
        + f"; {'no frame lost' if frames_lost == 0 else f'{frames_lost} TPDO frame(s) lost'}{late}"
        + f"; read-back records {'equal' if same else 'DIFFER from'} the live ones"
    )
    per = rt["cpu_gateway_s"] / n / rt["wall_s"]
    dbc = (
        f"; DBC profile {100 * dbc_cpu_per_drive_s:.1f} % of a core per drive" if dbc_cpu_per_drive_s else ""
    )
    print(
        f"   CPU per drive: gateway {100 * per:.1f} % of a core (canopen's notifier, the SYNC cycle, "
        f"the workers){dbc}; simulated drives "
        f"{100 * rt['cpu_drives_s'] / n / rt['wall_s']:.1f} % of a core each"
    )
    worst, refused = against_dbc(rt)
    flag = "" if max(worst.values()) < 0.2 else "  ABOVE 0.2"
    flag += "".join(f"; not compared, refused by the analysis: {r}" for r in refused)
    print(
        "   the same tests through the DBC profile: max |difference| "
        + ", ".join(f"{p} {v:.3f}" for p, v in worst.items())
        + f" std{flag}"
    )
