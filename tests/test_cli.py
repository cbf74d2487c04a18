"""The ``ema`` command line (ema.cli), called in-process through `main`, plus one subprocess run.

Oracles: the truth given with --set (recovered by analyze within 4 std), the record contract
(load_record), and the exit statuses and one-line messages the CLI promises.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from actuator.identification.records import analyze_record
from actuator.model.params import PARAMETER_NAMES, REFERENCE
from ema.cli import main
from ema.records import load_record


def _simulate(path: Path, *extra: str) -> Path:
    assert main(["simulate-test", "--out", str(path), *extra]) == 0
    return path


def _usage_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    return err.strip()


def test_simulate_test_writes_a_valid_record(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = _simulate(tmp_path / "t.json", "--duration", "2", "--rate", "2000", "--seed", "5")
    rec = load_record(out)
    assert rec.sample_rate_hz == 2000.0
    assert len(rec.signals.u) == len(rec.signals.i) == len(rec.signals.w) == 4000
    assert rec.signals.x is not None and len(rec.signals.x) == 4000
    assert rec.limits is not None and rec.limits.supply_v == 24.0
    err = capsys.readouterr().err
    assert err.startswith(f"wrote {out}: 2 s at 2000 Hz") and str(rec.test_uid) in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.json"]


def test_simulate_test_to_stdout_is_one_json_record(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate-test", "--duration", "1", "--known", "Ke=0.05"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 1
    data = json.loads(lines[0])
    assert data["schema"] == "ema.test/1" and data["known"] == {"Ke": 0.05}
    assert len(data["signals"]["u"]) == 1000


def test_simulate_test_is_deterministic_for_a_seed(tmp_path: Path) -> None:
    a = load_record(_simulate(tmp_path / "a.json", "--duration", "1", "--seed", "3"))
    b = load_record(_simulate(tmp_path / "b.json", "--duration", "1", "--seed", "3"))
    c = load_record(_simulate(tmp_path / "c.json", "--duration", "1", "--seed", "4"))
    assert a.signals == b.signals and a.test_uid == b.test_uid
    assert not np.array_equal(a.signals.w, c.signals.w) and a.test_uid != c.test_uid


def test_set_changes_the_truth_and_analyze_recovers_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = _simulate(tmp_path / "t.json", "--set", "R=1.1,D=3.6e-4", "--seed", "2")
    capsys.readouterr()
    assert main(["analyze", str(f), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["accepted"], result["reasons"]
    truth = REFERENCE.with_values(R=1.1, D=3.6e-4).as_dict()
    for k in PARAMETER_NAMES:
        assert abs(result["parameters"][k] - truth[k]) <= 4 * result["std"][k], k
    # The change is resolved: R is many std away from the reference 1.0 ohm.
    assert result["parameters"]["R"] - REFERENCE.R > 10 * result["std"]["R"]


@pytest.mark.parametrize(
    ("value", "fragment"),
    [
        ("R=abc", "--set: R must be a number, got 'abc'"),
        ("Q=1", "--set: unknown parameter(s) Q; use R, L, D, J, Kt, Ke"),
        ("R=-1", "--set: R must be positive"),
        ("R", "--set: expected KEY=VALUE pairs separated by commas, got 'R'"),
    ],
)
def test_bad_set_exits_2_with_one_line(capsys: pytest.CaptureFixture[str], value: str, fragment: str) -> None:
    err = _usage_error(capsys, ["simulate-test", "--set", value])
    assert err == f"ema simulate-test: {fragment}"


@pytest.mark.parametrize(
    ("value", "fragment"),
    [
        ("i=-1", "--noise: standard deviations cannot be negative"),
        ("q=1", "--noise: unknown sensor(s) q; use i, w, x"),
        ("abcx", "--noise: 'abcx' is not a multiple like 3x"),
        ("i=zero", "--noise: i must be a number, got 'zero'"),
    ],
)
def test_bad_noise_exits_2_with_one_line(
    capsys: pytest.CaptureFixture[str], value: str, fragment: str
) -> None:
    err = _usage_error(capsys, ["simulate-test", "--noise", value])
    assert err == f"ema simulate-test: {fragment}"


@pytest.mark.parametrize("value", ["-2x", "nanx"])
def test_a_negative_or_nan_noise_multiple_exits_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], value: str
) -> None:
    # "-2x" would scale every standard deviation to -2 times the reference; the simulator then
    # silently adds no noise at all. It must be refused like "i=-1".
    out = tmp_path / "n.json"
    err = _usage_error(capsys, ["simulate-test", f"--noise={value}", "--duration", "1", "--out", str(out)])
    assert err.startswith("ema simulate-test: --noise:")


def test_noise_options_set_the_noise_level(tmp_path: Path) -> None:
    # Residual std of the analysis estimates the sensor noise: 4000 samples give it to ~1.1 %.
    for spec, expected in (("3x", (0.15, 3.0)), ("i=0.02,w=0.5", (0.02, 0.5))):
        f = _simulate(tmp_path / "n.json", "--noise", spec, "--seed", "1")
        noise = analyze_record(load_record(f)).diagnostics["noise_std"]
        assert noise["current"] == pytest.approx(expected[0], rel=0.06)
        assert noise["speed"] == pytest.approx(expected[1], rel=0.06)


def test_bandwidth_above_nyquist_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    err = _usage_error(capsys, ["simulate-test", "--rate", "100"])
    assert err == "ema simulate-test: --bandwidth 100 Hz must be below half the --rate (50 Hz)"


@pytest.mark.parametrize(
    ("extra", "fragment"),
    [
        # each printed a traceback (numpy's seed, the atomic write) or wrote NaN into the record
        (["--seed", "-1"], "--seed must be 0 or more, got -1"),
        (["--offset", "nan"], "--offset must be a finite number, got nan"),
        (["--coulomb", "inf"], "--coulomb must be a finite number, got inf"),
        (["--rate", "10", "--bandwidth", "4", "--duration", "0.1"], "a test needs at least 10 samples"),
        (["--duration", "1e9"], "--duration 1e+09 s at --rate 1000 Hz gives 1,000,000,000,000 samples"),
    ],
)
def test_a_simulation_that_cannot_be_run_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], fragment: str
) -> None:
    out = tmp_path / "t.json"
    err = _usage_error(capsys, ["simulate-test", "--out", str(out), *extra])
    assert err.startswith(f"ema simulate-test: {fragment}"), err
    assert not out.exists()


def test_simulate_test_to_a_directory_that_does_not_exist_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "none" / "t.json"
    err = _usage_error(capsys, ["simulate-test", "--out", str(out), "--duration", "1"])
    assert err.startswith(f"ema simulate-test: --out {out}: cannot write: No such file or directory"), err


def test_analyze_json_lines_in_input_order_with_good_and_bad_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good1 = _simulate(tmp_path / "good1.json", "--seed", "1")
    good2 = _simulate(tmp_path / "good2.json", "--seed", "2")
    bad = tmp_path / "bad.json"
    bad.write_text("{oops", encoding="utf-8")
    missing = tmp_path / "missing.json"
    capsys.readouterr()
    files = [str(good1), str(bad), str(good2), str(missing)]
    assert main(["analyze", *files, "--json"]) == 1
    captured = capsys.readouterr()
    lines = [json.loads(line) for line in captured.out.splitlines()]
    assert [line["file"] for line in lines] == files
    assert [line["accepted"] for line in lines] == [True, False, True, False]
    assert lines[1]["reasons"][0].startswith("not JSON")
    assert lines[3]["reasons"][0].startswith("cannot read")
    for line in (lines[0], lines[2]):
        assert set(line["parameters"]) == set(PARAMETER_NAMES)
    # The bad files are named on stderr, one line each.
    err = captured.err.splitlines()
    assert len(err) == 2 and err[0].startswith(f"ema analyze: {bad}: not JSON")


def test_analyze_json_error_lines_carry_the_result_fields(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The CLI contract: "one such object per input file": every line has the analysis-result fields,
    # so that a JSON Lines consumer can read parameters/std/fit_percent without a special case.
    bad = tmp_path / "bad.json"
    bad.write_text("[]", encoding="utf-8")
    assert main(["analyze", str(bad), "--json"]) == 1
    line = json.loads(capsys.readouterr().out)
    assert {"file", "parameters", "std", "fit_percent", "accepted", "reasons"} <= set(line)


def test_analyze_table_shows_all_six_parameters(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    f = _simulate(tmp_path / "t.json", "--seed", "1")
    capsys.readouterr()
    assert main(["analyze", str(f)]) == 0
    out = capsys.readouterr().out
    lines = out.splitlines()
    assert lines[0] == f"{f}: accepted"
    assert "fit R_T^2: current" in lines[1]
    rows = {line.split()[0]: line.split() for line in lines[3:]}
    assert set(rows) == set(PARAMETER_NAMES)
    for k in PARAMETER_NAMES:
        assert float(rows[k][1]) == pytest.approx(REFERENCE.as_dict()[k], rel=0.05)


def test_analyze_of_a_refused_record_exits_0_and_prints_the_reasons(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    short = _simulate(tmp_path / "short.json", "--duration", "0.5")
    saturated = _simulate(tmp_path / "sat.json", "--offset", "20", "--amplitude", "6")
    capsys.readouterr()
    assert main(["analyze", str(short), str(saturated)]) == 0
    out = capsys.readouterr().out
    assert f"{short}: REFUSED" in out and "the record lasts 0.5 s" in out
    assert f"{saturated}: REFUSED" in out and "exceeds the 24 V supply" in out
    assert "estimate" not in out  # no parameter table for a refused record


def test_analyze_of_a_record_with_null_samples_counts_them_and_refuses_null_in_u(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    f = _simulate(tmp_path / "t.json", "--duration", "1")
    data = json.loads(f.read_text(encoding="utf-8"))
    data["signals"]["i"][3] = None  # a lost output sample is left out of the fit
    f.write_text(json.dumps(data), encoding="utf-8")
    capsys.readouterr()
    assert main(["analyze", str(f), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["accepted"] is True and result["missing_samples"] == {"current": 1, "speed": 0}
    data["signals"]["u"][3] = None  # the input must be complete
    f.write_text(json.dumps(data), encoding="utf-8")
    assert main(["analyze", str(f), "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["accepted"] is False and result["parameters"] == {}
    assert "voltage u has 1 non-finite sample(s)" in result["reasons"][0]


def test_demo_exits_0_and_compares_with_the_truth(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["demo", "--quick"]) == 0
    out = capsys.readouterr().out
    assert "simulated test: accepted" in out
    assert "error/std" in out


def test_console_script_help_runs() -> None:
    script = Path(sys.executable).parent / "ema"
    argv = [str(script), "--help"] if script.exists() else [sys.executable, "-m", "ema.cli", "--help"]
    proc = subprocess.run(argv, capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 0, proc.stderr
    for command in ("simulate-test", "analyze", "demo"):
        assert command in proc.stdout
