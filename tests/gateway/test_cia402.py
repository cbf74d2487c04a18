"""The cia402 profile end to end on simulated drives (canopen.LocalNode) over a virtual bus.

The SYNC cycle runs in lock-step: the drives' physics advance one period per SYNC, so nothing
here depends on the wall clock beyond the SDO and heartbeat time-outs, which are generous.
Oracles: the simulated drive's true parameters, its state after the test, the reasons.
"""

from __future__ import annotations

import gc
import threading
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, replace

import can
import canopen
import pytest

from actuator.identification.perturbation import PerturbationDesign
from actuator.identification.record_parser import parse_record
from actuator.identification.records import analyze_record
from gateway.can.assembly import Failure
from gateway.cia402.drive_config import DriveConfig
from gateway.cia402.drive_test import CiaPlan, DriveTest
from gateway.cia402.eds import load_eds
from gateway.cia402.identity import DriveIdentity, read_identity
from gateway.cia402.sim_drive import MODE_CST, DriveHost, SimulatedDrive, Statusword
from gateway.cia402.sync_cycle import SyncCycle
from gateway.cia402.vendors import load_vendors
from gateway.sim.fleet import simulated_fleet

PLAN = CiaPlan(duration_s=1.2, rate_hz=500.0, seed=7)


@dataclass
class Bench:
    host: DriveHost
    net: canopen.Network
    cycle: SyncCycle

    def node(self, node_id: int) -> tuple[canopen.BaseNode402, DriveIdentity]:
        node = canopen.BaseNode402(node_id, load_eds(None, node_id))
        node.sdo.RESPONSE_TIMEOUT = 1.0
        self.net.add_node(node)
        node.nmt.wait_for_heartbeat(5)
        return node, read_identity(node, load_vendors(), DriveConfig())

    def drive(self, node_id: int) -> SimulatedDrive:
        return self.host.drives[node_id - 1]


def _bench(drives: list[SimulatedDrive]) -> Bench:
    channel = f"cia402-{uuid.uuid4().hex[:8]}"
    host = DriveHost(can.Bus(interface="virtual", channel=channel), drives, watchdog_s=1.0)
    net = canopen.Network(can.Bus(interface="virtual", channel=channel))
    net.NOTIFIER_CYCLE = 0.05
    net.connect()
    # lock-step: simulated time; a drive answer delayed by a loaded machine must not count as lost
    return Bench(host, net, SyncCycle(net, PLAN.rate_hz, lockstep=True, response_timeout_s=0.5))


@pytest.fixture
def bench() -> Iterator[Bench]:
    fleet = simulated_fleet(3, seed=1)
    b = _bench(
        [SimulatedDrive(fleet[0]), SimulatedDrive(fleet[1], modes=(MODE_CST,)), SimulatedDrive(fleet[2])]
    )
    yield b
    b.host.close()
    b.net.disconnect()


def test_voltage_test_gives_the_six_parameters_and_returns_the_drive_as_found(bench: Bench) -> None:
    node, ident = bench.node(1)
    assert (ident.actuator_id, ident.mode, ident.refused) == ("EMA-0001", "voltage", None)
    assert ident.constants.gear_ratio == pytest.approx(
        10.0
    ) and ident.constants.screw_lead_m == pytest.approx(0.005)
    before = {m: bytes(bench.drive(1).node.get_data(0x1A00 + m, 0)) for m in range(3)}
    test = DriveTest(node, ident, PLAN, bench.cycle, "PRE-OPERATIONAL")
    record = test.execute()
    assert isinstance(record, dict), record
    r = parse_record(record)
    assert r.actuator_id == "EMA-0001" and r.input == "voltage" and record["capture"]["lost_samples"] == 0
    assert record["drive"]["mode"] == "voltage" and record["temperature_c"] == pytest.approx(20.0)
    result = analyze_record(r)
    assert result.accepted, result.reasons
    true = bench.drive(1).params
    for k in ("R", "L", "D", "J", "Kt", "Ke"):
        # the simulated sensors are the DBC nodes' (noise, no unmodelled effect): within 5 std
        assert abs(result.parameters[k] - getattr(true, k)) < 5 * result.std[k] + 1e-3 * getattr(true, k), k
    # back as found: disabled, no mode, pre-operational, the PDO maps it had
    d = bench.drive(1)
    assert d.statusword == Statusword.SWITCH_ON_DISABLED and d.mode == 0
    assert d.node.nmt.state == "PRE-OPERATIONAL" and test.safe == "SWITCH ON DISABLED"
    assert {m: bytes(d.node.get_data(0x1A00 + m, 0)) for m in range(3)} == before


def test_a_cst_only_drive_gets_the_mechanical_test_and_r_l_ke_are_refused_with_a_reason(bench: Bench) -> None:
    node, ident = bench.node(2)
    assert ident.mode == "cst" and ident.known["Kt"] == pytest.approx(
        bench.drive(2).params.Kt, rel=2e-3
    )  # 0x6076 in mN m
    plan = replace(PLAN, current=PerturbationDesign("noise", 1.0, 10.0, 0.0))
    record = DriveTest(node, ident, plan, bench.cycle, "PRE-OPERATIONAL").execute()
    assert isinstance(record, dict), record
    r = parse_record(record)
    assert r.input == "current" and r.signals.u is None and r.signals.i_demand is not None
    result = analyze_record(r)
    assert result.accepted, result.reasons
    true = bench.drive(2).params
    # the drive's finite current loop (500 Hz) against the back emf costs ~1 % of J: a bias the
    # std does not cover, documented in docs/gateway.md
    assert result.parameters["J"] == pytest.approx(true.J, rel=0.02)
    assert result.parameters["D"] == pytest.approx(true.D, rel=0.02)
    assert abs(result.parameters["coulomb_Nm"]) < 5 * result.std["coulomb_Nm"] + 1e-4
    assert set(result.not_identified) == {"R", "L", "Ke"} and "R" not in result.parameters
    assert "not identifiable from a current-driven test" in result.not_identified["R"]
    assert result.to_json()["not_identified"]["L"]


def _fails(bench: Bench, node_id: int) -> tuple[Failure, DriveTest]:
    node, ident = bench.node(node_id)
    test = DriveTest(node, ident, PLAN, bench.cycle, "PRE-OPERATIONAL")
    out = test.execute()
    assert isinstance(out, Failure), "the test should have failed"
    return out, test


def test_an_emcy_during_the_test_fails_it_with_the_code_and_leaves_the_drive_disabled(bench: Bench) -> None:
    bench.drive(1).faults.emcy_at_sample = (300, 0x2310)
    failure, test = _fails(bench, 1)
    assert "EMCY 0x2310" in failure.reason
    assert not bench.drive(1).enabled and "FAULT" in test.safe
    # the gateway goes on with the others: the next drive's test on the same cycle is whole
    node, ident = bench.node(3)
    assert isinstance(DriveTest(node, ident, PLAN, bench.cycle, "PRE-OPERATIONAL").execute(), dict)


def test_a_drive_that_refuses_the_mode_or_the_enable_fails_without_retry_and_stays_disabled(
    bench: Bench,
) -> None:
    bench.drive(1).faults.refuse_modes = {-1}
    failure, _ = _fails(bench, 1)
    assert "refused mode of operation -1" in failure.reason and not failure.retry
    bench.drive(3).faults.refuse_enable = True
    failure, _test = _fails(bench, 3)
    assert "did not reach OPERATION ENABLED" in failure.reason and "SWITCHED ON" in failure.reason
    assert not failure.retry and bench.drive(3).statusword == Statusword.SWITCH_ON_DISABLED


def test_a_drive_silent_mid_test_fails_it_and_is_left_to_its_own_watchdog(bench: Bench) -> None:
    bench.drive(1).faults.silent_at_sample = 400
    node, ident = bench.node(1)
    node.sdo.RESPONSE_TIMEOUT = 0.2  # the SDO time-out the restore meets
    test = DriveTest(node, ident, PLAN, bench.cycle, "PRE-OPERATIONAL", gap_s=0.1)
    out = test.execute()
    assert isinstance(out, Failure) and "went silent mid-test" in out.reason
    assert "after sample 399" in out.reason  # the last sample it answered
    assert "could not be reached" in test.safe
    assert not bench.drive(1).enabled  # a silent drive disables itself


def test_the_cycle_keeps_the_objects_it_found_out_of_the_collector_while_it_runs(bench: Bench) -> None:
    # a full collection of this process took 50-125 ms and stalled the cycle past the drives'
    # answers; frozen, only the objects made during the test are collected
    node, ident = bench.node(1)
    assert gc.get_freeze_count() == 0
    test = DriveTest(node, ident, PLAN, bench.cycle, "PRE-OPERATIONAL")
    seen: list[int] = []
    runner = threading.Thread(target=lambda: seen.append(0) or test.execute())
    runner.start()
    while runner.is_alive():
        seen.append(gc.get_freeze_count())
        runner.join(0.005)
    assert max(seen) > 1000, "nothing was frozen while the cycle ran"
    thread = bench.cycle._thread
    if thread is not None:
        thread.join(5)
    assert gc.get_freeze_count() == 0, "the cycle left objects frozen"
