"""``ema gateway`` and ``ema analyze --can-log`` end to end, in-process.

Oracles: the simulated fleet's truth (`gateway.sim.fleet.unit_params`: the backend's estimates must
lie within 4 std of it), the backend's own records of what arrived and in which order, the
spooled records themselves (a CAN log of a test must give exactly the same analysis), and the
one-line messages and exit statuses the CLI promises.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from actuator.identification.records import analyze_record
from actuator.model.params import PARAMETER_NAMES
from ema.cli import main
from ema.records import load_record
from gateway.service.spool import Spool
from gateway.sim.fleet import unit_params
from tests.gateway.conftest import LiveBackend, unique_channel


def _gateway(*extra: str) -> int:
    return main(["gateway", "--can-channel", unique_channel("cli"), *extra])


def _one_line(err: str) -> str:
    lines = [line for line in err.splitlines() if line.startswith("ema ")]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_once_with_simulated_nodes_uploads_estimates_that_match_their_truth(
    backend: LiveBackend, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["--simulate", "3", "--once", "--sim-time", "--seed", "11", "--spool", str(tmp_path / "spool")]
    assert _gateway(*argv, "--backend", backend.url, "--api-key", backend.keys["gateway"]) == 0
    err = capsys.readouterr().err
    assert "once: 3 test(s) captured, 0 failed; 3 uploaded; 0 item(s) in the spool" in err
    with backend.client("viewer") as v:
        for k in range(3):
            a = v.get(f"/actuators/EMA-000{k + 1}").json()
            assert a["tests_count"] == 1 and a["latest"]["accepted"] is True
            truth = unit_params(k, 11).as_dict()
            est, std = a["latest"]["parameters"], a["latest"]["std"]
            for p in PARAMETER_NAMES:
                assert abs(est[p] - truth[p]) <= 4 * std[p], (k, p, est[p], truth[p], std[p])


def test_once_with_the_backend_down_spools_says_so_and_the_next_run_uploads_in_order(
    backend: LiveBackend, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spool = tmp_path / "spool"
    common = ["--simulate", "2", "--once", "--sim-time", "--duration", "1", "--spool", str(spool)]
    key = ["--api-key", backend.keys["gateway"]]
    assert _gateway(*common, "--seed", "1", "--backend", "http://127.0.0.1:9", *key) == 0
    line = _one_line(capsys.readouterr().err)
    assert line.startswith("ema gateway: backend unreachable at http://127.0.0.1:9 (ConnectError)")
    assert line.endswith(f"2 item(s) kept in the spool {spool}; they go up on the next run")
    first = [i.key for i in Spool(spool).pending()]
    assert len(first) == 2
    assert _gateway(*common, "--seed", "2", "--backend", backend.url, *key) == 0
    assert "once: 2 test(s) captured, 0 failed; 4 uploaded; 0 item(s) in the spool" in capsys.readouterr().err
    assert len(Spool(spool)) == 0
    with backend.client("viewer") as v:
        tests = [t for a in ("EMA-0001", "EMA-0002") for t in v.get(f"/actuators/{a}/tests").json()["data"]]
    assert len(tests) == 4 == backend.count_tests()
    arrival = [t["test_uid"] for t in sorted(tests, key=lambda t: t["received_at"])]
    assert arrival[:2] == first  # the waiting ones went first, in their order


def test_a_saved_can_log_gives_the_same_analysis_as_the_record(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spool, logs = tmp_path / "spool", tmp_path / "can"
    for fmt in ("blf", "asc"):
        argv = ["--simulate", "1", "--once", "--sim-time", "--seed", "4", "--spool", str(spool / fmt)]
        assert _gateway(*argv, "--save-can", str(logs / fmt), "--can-log-format", fmt) == 0
        (log_file,) = (logs / fmt).glob(f"EMA-0001-*-ok.{fmt}")
        (item,) = Spool(spool / fmt).pending()
        capsys.readouterr()
        assert main(["analyze", "--can-log", str(log_file), "--dbc", "gateway/ema.dbc", "--json"]) == 0
        (line,) = capsys.readouterr().out.splitlines()
        from_log = json.loads(line)
        direct = analyze_record(load_record(item.path)).to_json()
        assert from_log["file"] == str(log_file) and from_log["actuator_id"] == "EMA-0001"
        assert from_log["accepted"] is True
        assert from_log["parameters"] == direct["parameters"] and from_log["std"] == direct["std"], fmt


def test_analyze_can_log_refuses_a_broken_test_with_its_reason(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import can

    argv = ["--simulate", "1", "--once", "--sim-time", "--duration", "1", "--spool", str(tmp_path / "s")]
    assert _gateway(*argv, "--save-can", str(tmp_path / "can")) == 0
    (log_file,) = (tmp_path / "can").glob("*.blf")
    frames = list(can.LogReader(log_file))
    data = [n for n, m in enumerate(frames) if m.arbitration_id == 0x280]
    frames[data[400]], frames[data[401]] = frames[data[401]], frames[data[400]]  # out of order
    holey = tmp_path / "holey.asc"
    with can.Logger(holey) as w:
        for m in frames:
            w.on_message_received(m)
    capsys.readouterr()
    assert main(["analyze", "--can-log", str(holey), "--json"]) == 1
    out, err = capsys.readouterr()
    (line,) = out.splitlines()
    got = json.loads(line)
    reason = "sample 400 arrived out of order, after sample 401"
    assert got["accepted"] is False and got["reasons"] == [reason] and got["error"] == reason
    assert _one_line(err) == f"ema analyze: {holey} test 1 (EMA-0001): {reason}"


def test_analyze_can_log_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "none.blf"
    assert main(["analyze", "--can-log", str(missing)]) == 1
    assert _one_line(capsys.readouterr().err).startswith(f"ema analyze: {missing}: cannot read")
    empty = tmp_path / "empty.asc"
    import can

    with can.Logger(empty) as w:
        w.on_message_received(can.Message(arbitration_id=0x123, data=b"\x01"))
    assert main(["analyze", "--can-log", str(empty)]) == 1
    assert _one_line(capsys.readouterr().err) == f"ema analyze: {empty}: no perturbation test in this CAN log"
    for argv, text in (
        (["analyze"], "give test record files"),
        (["analyze", "--dbc", "x.dbc"], "--dbc decodes"),
    ):
        with pytest.raises(SystemExit) as info:
            main(argv)
        assert info.value.code == 2 and text in _one_line(capsys.readouterr().err)


@pytest.mark.parametrize("profile", ["auto", "dbc", "cia402"])
@pytest.mark.parametrize(
    ("name", "content", "text"),
    [
        ("empty.blf", b"", "the CAN log is damaged"),  # shorter than a BLF header
        ("short.blf", b"LOGG" + bytes(30), "the CAN log is damaged"),
        ("other.blf", bytes(range(256)) * 2, "the CAN log is damaged"),  # not a BLF signature
        ("a.mf4", bytes(64), "not a CAN log python-can can read"),  # no MF4 reader installed
    ],
    ids=["empty-blf", "short-blf", "not-blf", "mf4"],
)
def test_a_damaged_or_unreadable_can_log_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str, content: bytes, text: str, profile: str
) -> None:
    # python-can raises struct.error, BLFParseError or NotImplementedError while opening such files
    path = tmp_path / name
    path.write_bytes(content)
    assert main(["analyze", "--can-log", str(path), "--profile", profile]) == 1
    assert _one_line(capsys.readouterr().err).startswith(f"ema analyze: {path}: {text}")


@pytest.mark.parametrize(
    ("argv", "status", "text"),
    [
        (["--sim-time"], 2, "ema gateway: --sim-time runs simulated actuators: give --simulate N"),
        (
            ["--simulate", "17", "--sim-time"],
            2,
            "ema gateway: --simulate takes 1 to 16 nodes (one bus), got 17",
        ),
        (
            ["--simulate", "1", "--sim-time", "--duration", "20"],
            2,
            "ema gateway: test duration 20 cannot be sent",
        ),
        (
            ["--simulate", "1", "--can-interface", "socketcan"],
            2,
            "ema gateway: --simulate puts the actuators",
        ),
        (
            ["--can-interface", "udp_multicast"],
            1,
            "ema gateway: udp_multicast sends the frames off this host",
        ),
        (
            ["--can-interface", "no-such-interface"],
            1,
            "ema gateway: cannot open CAN interface 'no-such-interface'",
        ),
        (["--once", "--discover", "0.05"], 1, "ema gateway: no actuator answered on virtual:"),
        (["--simulate", "1", "--story", "rust", "--sim-time"], 2, "ema gateway: story 'rust': use healthy"),
        # inf passed as "positive": the loop design failed at run time with "cannot convert float
        # NaN to integer" and the loop never ran
        (
            ["--simulate", "1", "--closed-loop", "all", "--loop-zeta", "inf"],
            2,
            "ema gateway: error: argument --loop-zeta: must be a finite number above 0, got inf",
        ),
        # nan compared false everywhere: a test was due again as soon as the last one ended
        (
            ["--simulate", "1", "--test-every", "nan"],
            2,
            "ema gateway: error: argument --test-every: must be a finite number, got nan",
        ),
        (
            ["--simulate", "1", "--profile", "cia402", "--test-every", "nan"],
            2,
            "ema gateway: error: argument --test-every: must be a finite number, got nan",
        ),
        (
            ["--simulate", "1", "--start-age", "inf"],
            2,
            "ema gateway: error: argument --start-age: must be a finite number, got inf",
        ),
        # httpx refused it when the backend client was made: a traceback, on both profiles
        (["--simulate", "1", "--backend", "http://[::1"], 1, "ema gateway: bad setting backend_url"),
        (
            ["--simulate", "1", "--profile", "cia402", "--backend", "http://[::1"],
            1,
            "ema gateway: bad setting backend_url",
        ),
    ],
)
def test_user_errors_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], status: int, text: str
) -> None:
    try:
        got = _gateway(*argv, "--spool", str(tmp_path / "spool"))
    except SystemExit as exc:
        got = int(exc.code or 0)
    assert got == status
    assert _one_line(capsys.readouterr().err).startswith(text)


def test_once_on_real_time_with_the_worker_thread(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # the live code path: the real-time runner reading the bus, backend calls on a worker thread
    argv = [
        "--simulate",
        "2",
        "--once",
        "--duration",
        "0.3",
        "--discover",
        "0.3",
        "--spool",
        str(tmp_path / "s"),
    ]
    assert _gateway(*argv, "--backend", "http://127.0.0.1:9", "--api-key", "k") == 0
    err = capsys.readouterr().err
    assert "once: 2 test(s) captured, 0 failed" in err
    records = [load_record(i.path) for i in Spool(tmp_path / "s").pending()]
    assert sorted(r.actuator_id for r in records) == ["EMA-0001", "EMA-0002"]
    assert all(len(r.signals.u) == 300 for r in records)


def test_a_friction_story_shows_in_the_backend_trend(
    backend: LiveBackend, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # a day of ageing per minute, a test per minute: six tests over five days of +5 %/day friction
    argv = ["--simulate", "1", "--story", "friction:5", "--age-rate", "60", "--test-every", "60"]
    argv += ["--sim-time", "--run-for", "305", "--seed", "3", "--spool", str(tmp_path / "spool")]
    assert _gateway(*argv, "--backend", backend.url, "--api-key", backend.keys["gateway"]) == 0
    with backend.client("viewer") as v:
        tests = v.get("/actuators/EMA-0001/tests", params={"limit": 50}).json()["data"]
    tests.sort(key=lambda t: t["started_at"])
    assert len(tests) == 6
    from datetime import datetime

    d0 = unit_params(0, 3).D
    t0 = datetime.fromisoformat(tests[0]["started_at"])
    for t in tests:
        # the first test starts within a second of power-up: its age is under 0.02 day
        age_days = (datetime.fromisoformat(t["started_at"]) - t0).total_seconds() / 60.0
        est, std = t["analysis"]["parameters"]["D"], t["analysis"]["std"]["D"]
        truth = d0 * (1 + 0.05 * age_days)
        assert abs(est - truth) <= 4 * std + 0.05 * 0.02 * d0, (age_days, est, truth, std)
    assert tests[-1]["analysis"]["parameters"]["D"] > 1.2 * tests[0]["analysis"]["parameters"]["D"]


def test_the_api_key_comes_from_the_environment(
    backend: LiveBackend, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("EMA_API_KEY", backend.keys["gateway"])
    monkeypatch.setenv("EMA_BACKEND_URL", backend.url)
    argv = ["--simulate", "1", "--once", "--sim-time", "--duration", "1", "--spool", str(tmp_path / "s")]
    assert _gateway(*argv) == 0
    assert "1 uploaded" in capsys.readouterr().err and backend.count_tests() == 1


def test_a_backend_url_that_is_not_http_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert _gateway("--simulate", "1", "--sim-time", "--backend", "ftp://x", "--spool", str(tmp_path)) == 1
    assert _one_line(capsys.readouterr().err).startswith("ema gateway: bad setting backend_url:")


@pytest.mark.parametrize("profile", ["dbc", "cia402"])
def test_a_spool_that_is_not_a_directory_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], profile: str
) -> None:
    spool = tmp_path / "afile"
    spool.write_text("")
    assert (
        _gateway("--simulate", "1", "--sim-time", "--once", "--profile", profile, "--spool", str(spool)) == 1
    )
    assert (
        _one_line(capsys.readouterr().err)
        == f"ema gateway: cannot use the spool directory {spool}: Not a directory"
    )
