"""``ema analyze --can-log`` on the logs of CiA 402 tests (``ema gateway --profile cia402 --save-can``).

Oracle: the live run's own record of the same test (spooled beside the log): the log read back
must give the same samples, hence the same estimates, within a tight tolerance; and the refusals
say which object a log lacks.
"""

from __future__ import annotations

import json
from pathlib import Path

import can
import pytest

from actuator.identification.record_parser import parse_record
from actuator.identification.records import analyze_record
from ema.cli import main
from gateway.can.canlog import write_can_log
from tests.gateway.conftest import unique_channel

FAST = ["--once", "--sim-time", "--duration", "1.2", "--rate", "500", "--profile", "cia402"]


def _saved_test(tmp_path: Path, modes: str, seed: int) -> tuple[dict, Path]:
    """One live test of a simulated drive: its spooled record and its saved CAN log."""
    spool, logs = tmp_path / "spool", tmp_path / "can"
    argv = ["gateway", "--can-channel", unique_channel("cia-log"), *FAST, "--simulate", "1"]
    argv += ["--sim-modes", modes, "--seed", str(seed), "--spool", str(spool), "--save-can", str(logs)]
    assert main([*argv, "--backend", "http://127.0.0.1:9"]) == 0
    (path,) = spool.glob("*-test-*.json")
    record = json.loads(path.read_text())
    return record, logs / record["excitation"]["can_log"]


@pytest.mark.parametrize(("modes", "profile"), [("cst", []), ("voltage", ["--profile", "cia402"])])
def test_a_saved_log_gives_the_live_runs_samples_and_estimates(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], modes: str, profile: list[str]
) -> None:
    live, log = _saved_test(tmp_path, modes, seed=3)
    capsys.readouterr()
    assert main(["analyze", "--can-log", str(log), "--json", *profile]) == 0
    (line,) = capsys.readouterr().out.strip().splitlines()
    offline = json.loads(line)
    assert offline["actuator_id"] == live["actuator_id"] and offline["node_id"] == 1
    expected = analyze_record(parse_record(live))
    assert offline["accepted"] is True and expected.accepted
    assert offline.get("not_identified", {}).keys() == expected.not_identified.keys()
    for k, v in expected.parameters.items():
        # the same samples: the same estimate, to rounding (far inside 0.01 of its std)
        assert offline["parameters"][k] == pytest.approx(v, rel=1e-9, abs=1e-3 * expected.std[k]), k
    # and the record itself: every sample, the constants, limits, known Kt and temperature
    from gateway.cia402.drive_config import load_drive_config
    from gateway.cia402.eds import load_eds
    from gateway.cia402.log_reader import read_frames, tests_from_cia402_log
    from gateway.cia402.vendors import load_vendors

    (test,) = tests_from_cia402_log(read_frames(log), load_eds(), load_vendors(), load_drive_config(None))
    assert test.record is not None
    for key in ("actuator_id", "constants", "limits", "known", "temperature_c", "input", "sample_rate_hz"):
        assert test.record.get(key) == live.get(key), key
    assert test.record["signals"] == live["signals"]
    assert test.record["capture"] == live["capture"]


def test_a_log_without_the_identity_objects_is_refused_naming_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, log = _saved_test(tmp_path, "cst", seed=1)
    frames = list(can.LogReader(str(log)))
    # drop the SDO exchanges of 0x1018 (as a log of an older gateway, which read it only once)
    kept = [m for m in frames if not (m.arbitration_id in (0x601, 0x581) and m.data[1:3] == b"\x18\x10")]
    stripped = write_can_log(tmp_path / "stripped.asc", kept)
    capsys.readouterr()
    assert main(["analyze", "--can-log", str(stripped)]) == 1
    err = capsys.readouterr().err
    assert "the drive has no object 0x1018 sub 1 in the log" in err and "Traceback" not in err


def test_cia402_options_need_a_cia402_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["analyze", "--can-log", str(tmp_path / "x.blf"), "--profile", "dbc", "--eds", "d.eds"])
    assert exit_.value.code == 2
    assert "--eds reads CiA 402 logs: drop --profile dbc" in capsys.readouterr().err


def test_a_logger_on_the_bus_gives_every_drives_test_of_a_parallel_run(tmp_path: Path) -> None:
    # two drives tested at once on one SYNC (lock-step), a third bus as the logger: the reader
    # finds both tests in the one log, each equal to its live record sample for sample
    import time

    from gateway.cia402.drive_config import load_drive_config
    from gateway.cia402.drive_test import CiaPlan
    from gateway.cia402.eds import load_eds
    from gateway.cia402.log_reader import is_cia402_log, tests_from_cia402_log
    from gateway.cia402.service import Cia402Config, Cia402Service, run
    from gateway.cia402.sim_drive import MODE_CST, DriveHost, SimulatedDrive
    from gateway.cia402.vendors import load_vendors
    from gateway.service.spool import Spool
    from gateway.sim.fleet import simulated_fleet

    channel = unique_channel("cia-tap")
    fleet = simulated_fleet(2, seed=5)
    drives = [SimulatedDrive(fleet[0]), SimulatedDrive(fleet[1], modes=(MODE_CST,))]
    tap = can.Bus(interface="virtual", channel=channel)
    host = DriveHost(can.Bus(interface="virtual", channel=channel), drives, watchdog_s=1.0)
    config = Cia402Config(plan=CiaPlan(duration_s=0.6, rate_hz=500.0), test_every_s=None, lockstep=True)
    gateway_bus = can.Bus(interface="virtual", channel=channel)
    svc = Cia402Service(gateway_bus, Spool(tmp_path / "spool"), None, config)
    try:
        svc.once = True
        t0 = time.monotonic()
        run(svc, lambda: len([d for d in svc.drives.values() if d.ident]) == 2 or time.monotonic() - t0 > 10)
        svc.start_once()
        run(svc, lambda: svc.once_done or time.monotonic() - t0 > 60)
    finally:
        svc.close()
        host.close()
    frames = []
    while (msg := tap.recv(timeout=0)) is not None:
        frames.append(msg)
    tap.shutdown()
    assert svc.once_done and len(svc.records) == 2
    assert is_cia402_log(frames)
    back = tests_from_cia402_log(frames, load_eds(), load_vendors(), load_drive_config(None))
    assert sorted(t.actuator_id or "" for t in back) == ["EMA-0001", "EMA-0002"]
    live = {r["actuator_id"]: r for r in svc.records}
    for t in back:
        assert t.record is not None, t.failure
        mine, theirs = t.record, live[t.actuator_id]
        assert mine.get("input") == theirs.get("input")
        if theirs["capture"]["lost_samples"] == 0:
            assert mine["signals"] == theirs["signals"]
            continue
        # a loaded host held a drive's answer past the 0.5 s wait: the gateway's clock and the
        # logger's timestamps may then slot that one late frame differently; every other sample agrees
        for k in ("i", "w", "x"):
            pairs = zip(mine["signals"][k], theirs["signals"][k], strict=True)
            differ = [j for j, (a, b) in enumerate(pairs) if a != b]
            assert len(differ) <= 2 * theirs["capture"]["lost_samples"], (k, differ)


def test_a_dbc_given_reads_the_log_with_it_even_where_auto_would_say_cia402(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # --dbc names the protocol: a log whose ids look like CANopen (0x080 and 0x58x are ordinary
    # ids in a DBC) is decoded with it, and a --dbc that cannot be read is said, not ignored
    _, log = _saved_test(tmp_path, "cst", seed=2)
    capsys.readouterr()
    missing = tmp_path / "missing.dbc"
    assert main(["analyze", "--can-log", str(log), "--dbc", str(missing)]) == 1
    err = capsys.readouterr().err
    assert f"cannot read the DBC file {missing}" in err and "Traceback" not in err


def test_a_pdo_that_does_not_fit_its_map_loses_that_sample_only(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a TPDO shorter than its map (another device on the id, a logger's damage): canopen's
    # decoder raised ObjectDictionaryError, and ema analyze printed the traceback
    live, log = _saved_test(tmp_path, "cst", seed=4)
    frames = list(can.LogReader(str(log)))
    tpdo1 = [n for n, m in enumerate(frames) if m.arbitration_id == 0x181]
    k = tpdo1[len(tpdo1) // 2]
    m = frames[k]
    frames[k] = can.Message(arbitration_id=0x181, data=bytes(m.data[:3]), timestamp=m.timestamp)
    short = write_can_log(tmp_path / "short.asc", frames)
    capsys.readouterr()
    assert main(["analyze", "--can-log", str(short), "--json"]) == 0
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    assert json.loads(out)["accepted"] is True
    from gateway.cia402.drive_config import load_drive_config
    from gateway.cia402.eds import load_eds
    from gateway.cia402.log_reader import read_frames, tests_from_cia402_log
    from gateway.cia402.vendors import load_vendors

    (test,) = tests_from_cia402_log(read_frames(short), load_eds(), load_vendors(), load_drive_config(None))
    assert test.record is not None and test.record["capture"]["lost_samples"] == 1
    differ = [
        j
        for j, (a, b) in enumerate(zip(test.record["signals"]["x"], live["signals"]["x"], strict=True))
        if a != b
    ]
    assert len(differ) == 1 and test.record["signals"]["x"][differ[0]] is None

    # a demand that does not fit: the excitation is unknown, so the test is refused with why
    rpdo = [n for n, m in enumerate(frames) if m.arbitration_id == 0x201]
    k = rpdo[len(rpdo) // 2]
    frames[k] = can.Message(arbitration_id=0x201, data=b"\x01", timestamp=frames[k].timestamp)
    bad = write_can_log(tmp_path / "bad-demand.asc", frames)
    capsys.readouterr()
    assert main(["analyze", "--can-log", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "does not fit its map in the log: the excitation of the test is not known" in err
    assert "Traceback" not in err


def test_expedited_answers_without_their_size_are_read_as_the_live_stack_reads_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # CiA 301 lets a drive answer an expedited upload without saying the size (0x42, 4 data bytes,
    # the unused ones undefined); the stack takes the object's own size. The reader decoded all
    # four bytes as, e.g., 0x6073's UNSIGNED16, and ema analyze printed canopen's traceback.
    live, log = _saved_test(tmp_path, "cst", seed=5)
    frames = list(can.LogReader(str(log)))
    for n, m in enumerate(frames):
        if 0x581 <= m.arbitration_id <= 0x5FF and m.data[0] >> 5 == 2 and m.data[0] & 0x02:
            size = 4 - (m.data[0] >> 2 & 0x3) if m.data[0] & 0x01 else 4
            data = bytes([0x42]) + bytes(m.data[1:4]) + bytes(m.data[4 : 4 + size]) + b"\xaa" * (4 - size)
            frames[n] = can.Message(arbitration_id=m.arbitration_id, data=data, timestamp=m.timestamp)
    unsized = write_can_log(tmp_path / "unsized.asc", frames)
    capsys.readouterr()
    assert main(["analyze", "--can-log", str(unsized), "--json"]) == 0
    out, err = capsys.readouterr()
    assert "Traceback" not in err and json.loads(out)["accepted"] is True
    from gateway.cia402.drive_config import load_drive_config
    from gateway.cia402.eds import load_eds
    from gateway.cia402.log_reader import read_frames, tests_from_cia402_log
    from gateway.cia402.vendors import load_vendors

    (test,) = tests_from_cia402_log(read_frames(unsized), load_eds(), load_vendors(), load_drive_config(None))
    assert test.record is not None
    for key in ("actuator_id", "constants", "limits", "known", "temperature_c", "signals"):
        assert test.record.get(key) == live.get(key), key


def test_a_log_read_twice_gives_the_same_test_uid(tmp_path: Path) -> None:
    # as the DBC profile's reader: re-analysing or re-uploading a log is idempotent (the backend
    # keys on test_uid); a fresh uuid4 per read stored the same test twice
    from gateway.cia402.drive_config import load_drive_config
    from gateway.cia402.eds import load_eds
    from gateway.cia402.log_reader import read_frames, tests_from_cia402_log
    from gateway.cia402.vendors import load_vendors

    live, log = _saved_test(tmp_path, "cst", seed=6)
    args = (load_eds(), load_vendors(), load_drive_config(None))
    (a,) = tests_from_cia402_log(read_frames(log), *args)
    (b,) = tests_from_cia402_log(read_frames(log), *args)
    assert a.record is not None and b.record is not None
    assert a.record["test_uid"] == b.record["test_uid"] != live["test_uid"]
