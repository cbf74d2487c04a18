"""``ema gateway --profile cia402`` end to end: simulated CiA 402 drives, the spool, the backend.

Oracles: the simulated fleet's truth (`gateway.sim.fleet.unit_params`), the backend's stored
analyses, ``failures.jsonl`` and the one-line messages the CLI promises.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import can
import pytest

from actuator.identification.record_parser import parse_record
from actuator.identification.records import analyze_record
from ema.cli import main
from gateway.cia402.drive_test import CiaPlan
from gateway.cia402.eds import DEFAULT_EDS
from gateway.cia402.requests import LOOP_REFUSAL
from gateway.cia402.service import Cia402Config, Cia402Service, run
from gateway.cia402.sim_drive import DriveHost, SimulatedDrive
from gateway.service.spool import Spool
from gateway.sim.fleet import simulated_fleet, unit_params
from tests.gateway.conftest import LiveBackend, unique_channel

FAST = ["--once", "--sim-time", "--duration", "1.2", "--rate", "500", "--profile", "cia402"]


def _gateway(*extra: str) -> int:
    return main(["gateway", "--can-channel", unique_channel("cia"), *extra])


def test_once_with_simulated_cia402_drives_uploads_estimates_that_match_their_truth(
    backend: LiveBackend, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = [*FAST, "--simulate", "2", "--seed", "4", "--spool", str(tmp_path / "spool")]
    assert _gateway(*argv, "--backend", backend.url, "--api-key", backend.keys["gateway"]) == 0
    err = capsys.readouterr().err
    assert "once: 2 test(s) captured, 0 failed; 2 uploaded; 0 item(s) in the spool" in err, err
    with backend.client("viewer") as v:
        for k in range(2):
            a = v.get(f"/actuators/EMA-000{k + 1}").json()
            assert a["tests_count"] == 1 and a["latest"]["accepted"] is True
            truth = unit_params(k, 4).as_dict()
            est, std = a["latest"]["parameters"], a["latest"]["std"]
            for p in ("R", "L", "D", "J", "Kt", "Ke"):
                assert abs(est[p] - truth[p]) <= 5 * std[p] + 1e-3 * truth[p], (k, p, est[p], truth[p])


def test_once_with_cst_only_drives_gives_current_driven_records(
    backend: LiveBackend, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spool = tmp_path / "spool"
    logs = tmp_path / "can"
    argv = [*FAST, "--simulate", "1", "--sim-modes", "cst", "--spool", str(spool)]
    assert _gateway(*argv, "--backend", "http://127.0.0.1:9", "--save-can", str(logs)) == 0
    err = capsys.readouterr().err
    assert "cst test" in err and "torque (current) demand" in err
    (path,) = spool.glob("*-test-*.json")
    record = json.loads(path.read_text())
    assert record["input"] == "current" and "u" not in record["signals"] and record["known"]["Kt"] > 0
    # the raw frames of the test: every SYNC and every TPDO of its 600 samples, and its SDO set-up
    (blf,) = logs.glob("EMA-0001-*-ok.blf")
    assert record["excitation"]["can_log"] == blf.name
    ids = [m.arbitration_id for m in can.LogReader(str(blf))]
    assert ids.count(0x080) >= 600 and ids.count(0x181) == ids.count(0x281) == 600
    assert ids.count(0x201) >= 600 and 0x601 in ids and 0x581 in ids
    # the analysis gives the mechanics; the backend stores such tests with D and J
    result = analyze_record(parse_record(record))
    assert result.accepted and result.parameters["J"] == pytest.approx(unit_params(0, 0).J, rel=0.03)
    assert main(["analyze", str(path)]) == 0  # the table: J, D, Coulomb; R, L, Ke with the reason
    out = capsys.readouterr().out
    assert "coulomb_Nm" in out and "R     not identified: not identifiable from a current-driven test" in out
    argv = [*FAST, "--simulate", "1", "--sim-modes", "cst", "--spool", str(spool), "--duration", "1"]
    assert _gateway(*argv, "--backend", backend.url, "--api-key", backend.keys["gateway"]) == 0
    assert not list((spool / "quarantine").glob("*.reason")) and not list(spool.glob("*-test-*.json"))
    with backend.client("viewer") as v:
        tests = v.get("/actuators/EMA-0001/tests").json()["data"]
        assert len(tests) == 2 and all(t["analysis"]["input"] == "current" for t in tests)
        for t in tests:
            assert t["analysis"]["accepted"] is True and t["analysis"]["health_parameters"] == ["D", "J"]
            assert t["analysis"]["parameters"]["J"] == pytest.approx(unit_params(0, 0).J, rel=0.03)
            assert "R" not in t["analysis"]["parameters"]


def test_a_bad_eds_or_option_is_one_line_and_touches_no_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bad = tmp_path / "drive.eds"
    bad.write_text(DEFAULT_EDS.read_text().replace("[6079]", "[6979]").replace("=0x6079", "=0x6979"))
    assert _gateway(*FAST, "--simulate", "1", "--eds", str(bad), "--spool", str(tmp_path / "s")) == 1
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("ema gateway: ") and "lacks object 0x6079 (DC link circuit voltage)" in line


@pytest.mark.parametrize(
    ("option", "why", "instead"),
    [
        (["--closed-loop", "all"], "a CiA 402 drive closes its position loop itself", "--profile dbc"),
        (["--rerun", "serve"], "shows the gateway's closed loops", "--save-can DIR"),
        (["--rerun", "save:x.rrd"], "which this profile does not run", "ema analyze --can-log"),
    ],
)
def test_closed_loop_and_rerun_are_refused_with_why_and_what_to_use(
    option: list[str], why: str, instead: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        _gateway(*FAST, "--simulate", "1", *option)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert f"{option[0]} is not available with --profile cia402" in err and why in err and instead in err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("option", "text"),
    [
        # the DBC profile refuses these before the bus (TestPlan.check); the drives refused each
        # step at run time, three attempts per drive, and the gateway exited 0
        (["--bandwidth", "300"], "--bandwidth must be below half the rate (250 Hz)"),
        (["--offset", "nan"], "--offset must be a finite number, got nan"),
        (["--cst-offset", "nan"], "--cst-offset must be a finite number, got nan"),
        (["--cst-amplitude", "inf"], "--cst-amplitude must be a finite number, got inf"),
        # 0x1006 is whole microseconds: the drives were told 333 us for 3000 Hz, the simulated
        # ones ran their physics on it, and a log read back gave 3003 Hz (J off by 2-3 std); and
        # 0x60C2 cannot say 333 us at all (it fell back to 1 ms)
        (
            ["--rate", "3000", "--cst-bandwidth", "10"],
            "--rate 3000 Hz: a CiA 402 drive is given its cycle in whole microseconds (0x1006) and its "
            "interpolation period as at most 255 times a power of ten seconds (0x60C2), and 1e6/3000 is "
            "333.333 us; use a rate such as 3030.303 (330 us) or 2941.176 (340 us)",
        ),
        (
            ["--rate", "1600"],
            "--rate 1600 Hz: a CiA 402 drive is given its cycle in whole microseconds (0x1006) and its "
            "interpolation period as at most 255 times a power of ten seconds (0x60C2), and 1e6/1600 is "
            "625 us; use a rate such as 1612.903 (620 us) or 1587.302 (630 us)",
        ),
    ],
)
def test_an_excitation_the_drives_cannot_run_is_a_usage_error(
    option: list[str], text: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        _gateway(*FAST, "--simulate", "1", *option)
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert err.strip() == f"ema gateway: {text}", err


@pytest.mark.parametrize("option", [["--cst-amplitude", "2"], ["--cst-offset", "0"], ["--sim-modes", "cst"]])
def test_a_cia402_option_on_the_dbc_profile_is_refused_not_ignored(
    option: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["gateway", "--simulate", "1", "--once", "--sim-time", *option])
    assert exit_.value.code == 2
    assert capsys.readouterr().err.strip() == f"ema gateway: {option[0]} is for --profile cia402"


def test_rerun_off_is_accepted_with_cia402(tmp_path: Path) -> None:
    argv = [*FAST, "--simulate", "1", "--rerun", "off", "--spool", str(tmp_path / "s")]
    assert _gateway(*argv, "--backend", "http://127.0.0.1:9") == 0


def test_a_drive_that_goes_silent_is_a_recorded_failure_and_the_gateway_goes_on(tmp_path: Path) -> None:
    channel = unique_channel("cia-silent")
    fleet = simulated_fleet(2, seed=2)
    drives = [SimulatedDrive(c) for c in fleet]
    drives[0].faults.silent_at_sample = 200
    host = DriveHost(can.Bus(interface="virtual", channel=channel), drives, watchdog_s=1.0)
    spool = Spool(tmp_path / "spool")
    config = Cia402Config(plan=CiaPlan(duration_s=1.2, rate_hz=500.0), test_every_s=None, lockstep=True)
    svc = Cia402Service(can.Bus(interface="virtual", channel=channel), spool, None, config)
    try:
        svc.once = True
        t0 = time.monotonic()
        run(svc, lambda: len([d for d in svc.drives.values() if d.ident]) == 2 or time.monotonic() - t0 > 10)
        svc.start_once()
        run(svc, lambda: svc.once_done or time.monotonic() - t0 > 60)
    finally:
        svc.close()
        host.close()
    assert svc.once_done
    assert [r["actuator_id"] for r in svc.records] == ["EMA-0002"]
    (entry,) = [json.loads(line) for line in (spool.dir / "failures.jsonl").read_text().splitlines()]
    assert entry["actuator_id"] == "EMA-0001" and entry["attempts"] == 1
    assert "silent" in entry["reason"] or "heartbeat lost" in entry["reason"]
    assert not drives[0].enabled


def test_a_requested_test_is_claimed_run_uploaded_and_answered(backend: LiveBackend, tmp_path: Path) -> None:
    constants = {"amplifier_gain": 1.0, "gear_ratio": 10.0, "screw_lead_m": 0.005}
    with backend.client("maintainer") as m:
        for aid in ("EMA-0001", "EMA-0009"):
            m.post("/actuators", json={"actuator_id": aid, "constants": constants})
        rid = m.post("/actuators/EMA-0001/test-requests").json()["request_id"]
        other = m.post("/actuators/EMA-0009/test-requests").json()["request_id"]  # not on this bus
        # a closed-loop test needs the DBC profile's live loop: refused with why, not left pending
        loop = m.post("/actuators/EMA-0001/test-requests", params={"kind": "loop"}).json()["request_id"]
    channel = unique_channel("cia-req")
    host = DriveHost(
        can.Bus(interface="virtual", channel=channel), [SimulatedDrive(simulated_fleet(1)[0])], 1.0
    )
    config = Cia402Config(
        plan=CiaPlan(duration_s=1.2, rate_hz=500.0), test_every_s=None, lockstep=True, request_poll_s=0.2
    )
    gw = backend.gateway()
    svc = Cia402Service(can.Bus(interface="virtual", channel=channel), Spool(tmp_path / "spool"), gw, config)
    try:
        t0 = time.monotonic()
        settled = lambda: bool(svc.uploaded and svc.requests.refused) and len(svc.spool) == 0  # noqa: E731
        run(svc, lambda: settled() or time.monotonic() - t0 > 30)
    finally:
        svc.close()
        host.close()
        gw.close()
    with backend.client("maintainer") as m:
        done = m.get("/test-requests", params={"state": "done"}).json()["data"]
        pending = m.get("/test-requests", params={"state": "pending"}).json()["data"]
        failed = m.get("/test-requests", params={"state": "failed"}).json()["data"]
        tests = m.get("/actuators/EMA-0001/tests").json()["data"]
    assert [d["request_id"] for d in done] == [rid] and [p["request_id"] for p in pending] == [other]
    assert [(f["request_id"], f["detail"]) for f in failed] == [(loop, LOOP_REFUSAL)]
    assert done[0]["test_uid"] == tests[0]["test_uid"] == svc.uploaded[0]
    assert tests[0]["analysis"]["accepted"] is True and len(svc.records) == 1


def test_a_drive_swapped_at_its_node_id_is_found_again_under_its_own_name(tmp_path: Path) -> None:
    # the test-start identity read sees another serial at the node id: that test fails (not
    # under the old name), and the drive there is identified again, then tested as itself
    channel = unique_channel("cia-swap")
    drive = SimulatedDrive(simulated_fleet(1, seed=3)[0])
    host = DriveHost(can.Bus(interface="virtual", channel=channel), [drive], watchdog_s=1.0)
    spool = Spool(tmp_path / "spool")
    config = Cia402Config(plan=CiaPlan(duration_s=1.2, rate_hz=500.0), test_every_s=None, lockstep=True)
    svc = Cia402Service(can.Bus(interface="virtual", channel=channel), spool, None, config)
    try:
        t0 = time.monotonic()
        run(svc, lambda: (1 in svc.drives and svc.drives[1].ident is not None) or time.monotonic() - t0 > 10)
        d = svc.drives[1]
        assert d.ident is not None and d.ident.actuator_id == "EMA-0001"
        serial = drive.node.object_dictionary[0x1018][4]
        drive.node.data_store[0x1018][4] = serial.encode_raw(42)  # another drive at node 1
        svc.once = True
        svc.start_once()
        run(svc, lambda: d.failures == 1 or time.monotonic() - t0 > 30)
        assert d.failures == 1 and "answers with serial 42" in spool.failures()[0]["reason"]
        run(svc, lambda: (d.ident is not None and d.ident.serial_number == 42) or time.monotonic() - t0 > 40)
        assert d.ident is not None and d.ident.actuator_id == "EMA-0042", "found again as itself"
        svc.start_once()
        run(svc, lambda: bool(svc.records) or d.failures > 1 or time.monotonic() - t0 > 60)
    finally:
        svc.close()
        host.close()
    assert [r["actuator_id"] for r in svc.records] == ["EMA-0042"]


@pytest.mark.parametrize(
    ("profile", "node", "faulty"), [("dbc", "1", 1), ("cia402", "1", 0), ("cia402", "2", 1)]
)
def test_a_sensor_fault_lands_on_the_node_id_the_gateway_names(profile: str, node: str, faulty: int) -> None:
    # the CiA 402 drives are nodes 1..N (0 is not a CANopen node id) and the gateway names them
    # so ("EMA-0001 (node 1)"); node=1 put the fault on EMA-0002, node=0 on EMA-0001
    from ema.cli import build_parser
    from ema.gateway_options import fleet_from_args

    spec = f"node={node},sensor=velocity,kind=loss,start=1,end=2"
    args = build_parser().parse_args(
        ["gateway", "--simulate", "2", "--profile", profile, "--sensor-fault", spec]
    )
    fleet = fleet_from_args(args)
    assert [bool(c.faults) for c in fleet] == [k == faulty for k in range(2)]
