"""The control commands of ``ema`` (ema.cli_control): design-pip and scenario, called in-process.

Oracles: the design functions themselves (the printed gains are theirs), the CSV contract
re-read with the csv module against the scenario run, and the CLI's promise of one-line errors
with exit status 2.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path

import numpy as np
import pytest

from actuator.control import CSV_COLUMNS, parse_scenario, run_scenario
from actuator.control.pip import design_pip
from actuator.model.params import REFERENCE
from ema.cli import main

os.environ["RERUN_ANALYTICS"] = "0"

SCENARIO = """
duration_s = 1.5
seed = 3
[setpoint]
kind = "steps"
amplitude_m = 0.001
[[fault]]
sensor = "velocity"
kind = "loss"
start_s = 0.6
end_s = 1.2
"""


def _usage_error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1, err
    assert "Traceback" not in err
    return err.strip()


def test_design_pip_prints_the_gains_poles_and_predicted_response(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["design-pip"]) == 0
    out = capsys.readouterr().out
    d = design_pip(REFERENCE)
    assert f"k_w = {d.k_w:.6g} A per rad/s" in out and f"k_x = {d.k_x:.6g} A/m" in out
    assert f"overshoot {d.overshoot_percent:.2f} %" in out and f"settling {d.settling_s:.3f} s" in out
    poles = [line for line in out.splitlines() if "|z| =" in line]
    assert len(poles) == 3
    assert sum("wn = 2 Hz, zeta = 0.5" in p for p in poles) == 2  # the dominant pair, read back
    assert sum("wn = 20 Hz, zeta = 1" in p for p in poles) == 1  # the third pole, ten times faster


def test_design_pip_json_with_params_from_an_analysis_result(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    estimate = {"file": "t.json", "parameters": REFERENCE.scaled(D=1.3, J=1.3).as_dict(), "accepted": True}
    path = tmp_path / "estimate.jsonl"
    path.write_text(json.dumps(estimate) + "\n")
    assert main(["design-pip", "--wn-hz", "3", "--zeta", "0.7", "--params", str(path), "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    d = design_pip(REFERENCE.scaled(D=1.3, J=1.3), wn_hz=3.0, zeta=0.7)
    assert data["gains"] == pytest.approx({"k_w": d.k_w, "k_x": d.k_x, "k_i": d.k_i}, rel=1e-12)
    poles = np.array([complex(p["re"], p["im"]) for p in data["poles"]])
    assert np.sort_complex(poles) == pytest.approx(np.sort_complex(d.poles), abs=1e-9)
    assert main(["design-pip", "--params", '{"D": 3.9e-4, "J": 1.3e-4}', "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["parameters"]["J"] == 1.3e-4


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["design-pip", "--params", '{"Q": 1}'], "unknown parameter(s) Q; use R, L, D, J, Kt, Ke"),
        (["design-pip", "--params", '{"D": -1}'], "D must be positive numbers"),
        (["design-pip", "--params", "{nope"], "not a JSON object"),
        (["design-pip", "--params", "[1, 2]"], "expected a JSON object"),
        (["design-pip", "--wn-hz", "100"], "--wn-hz 100 must be below a twentieth of --rate"),
    ],
)
def test_design_pip_bad_input_exits_2_with_one_line(
    capsys: pytest.CaptureFixture[str], argv: list[str], fragment: str
) -> None:
    assert fragment in _usage_error(capsys, argv)


def test_non_positive_option_is_an_argparse_error_not_a_traceback(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["design-pip", "--zeta", "0"])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert "argument --zeta: must be positive, got 0" in err and "Traceback" not in err


def test_an_infinite_option_is_an_argparse_error(capsys: pytest.CaptureFixture[str]) -> None:
    # inf passed as positive: the design then failed with "cannot convert float NaN to integer"
    with pytest.raises(SystemExit) as info:
        main(["design-pip", "--zeta", "inf"])
    assert info.value.code == 2
    assert "argument --zeta: must be a finite number above 0, got inf" in capsys.readouterr().err


def test_refused_analysis_is_not_designed_from(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "refused.json"
    path.write_text(json.dumps({"parameters": {}, "accepted": False, "reasons": ["too short"]}))
    assert "the analysis was refused: too short" in _usage_error(
        capsys, ["design-pip", "--params", str(path)]
    )


def test_scenario_writes_the_csv_contract_equal_to_the_run(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    toml = tmp_path / "s.toml"
    toml.write_text(SCENARIO)
    out = tmp_path / "run.csv"
    assert main(["scenario", str(toml), "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"wrote {out}: 1500 rows" in err and "flags: velocity 0.6" in err
    with out.open(newline="") as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == CSV_COLUMNS
    table = np.array(rows[1:], dtype=float)
    import tomllib

    want = run_scenario(parse_scenario(tomllib.loads(SCENARIO))).csv_columns()
    assert table.shape == (1500, len(CSV_COLUMNS))
    for j, key in enumerate(CSV_COLUMNS):
        np.testing.assert_allclose(table[:, j], want[key], rtol=1e-9, atol=1e-15)
    flags = [r[CSV_COLUMNS.index("fault_velocity")] for r in rows[1:]]
    assert set(flags) == {"0", "1"}  # integers, not 0.0


def test_scenario_with_rrd_writes_a_recording(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from rerun.chunk import RrdReader

    toml = tmp_path / "s.toml"
    toml.write_text(SCENARIO)
    rrd = tmp_path / "run.rrd"
    assert main(["scenario", str(toml), "--out", str(tmp_path / "run.csv"), "--rrd", str(rrd)]) == 0
    paths = {c.entity_path for c in RrdReader(rrd).stream().to_chunks()}
    assert {"/scenario/position/used", "/scenario/flags/velocity", "/scenario/timing/compute_us"} <= paths


def test_long_scenarios_report_their_progress(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    toml = tmp_path / "long.toml"
    toml.write_text("duration_s = 20.0\n[setpoint]\nkind = 'hold'\namplitude_m = 0.0005\n")
    assert main(["scenario", str(toml), "--out", str(tmp_path / "run.csv")]) == 0
    lines = capsys.readouterr().err.splitlines()
    progress = [ln for ln in lines if "s simulated)" in ln and "%" in ln]
    assert [ln.split("%")[0].strip() for ln in progress] == [str(p) for p in range(10, 101, 10)]


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (
            "duration_s = 1\n[plant]\nscale = {X = 2}\n",
            "[plant] scale: unknown key 'X'; allowed: D, J, Ke, Kt, L, R",
        ),
        (
            "duration_s = 1\n[control]\nzeta = 'high'\n",
            "[control] zeta: must be a finite number, got 'high' (str)",
        ),
        (
            "duration_s = 1\n[[fault]]\nsensor = 'speed'\nkind = 'loss'\nstart_s = 0\n",
            "sensor: must be one of",
        ),
        ("duration_s = = 1\n", "not valid TOML"),
        ("extra = 1\n", "scenario: unknown key 'extra'"),
    ],
)
def test_bad_scenario_files_exit_2_naming_the_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, fragment: str
) -> None:
    toml = tmp_path / "bad.toml"
    toml.write_text(text)
    err = _usage_error(capsys, ["scenario", str(toml), "--out", str(tmp_path / "run.csv")])
    assert err.startswith(f"ema scenario: {toml}: ") and fragment in err
    assert not (tmp_path / "run.csv").exists()


def test_missing_scenario_file_and_unwritable_output_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert "no such file" in _usage_error(capsys, ["scenario", str(tmp_path / "none.toml"), "--out", "x.csv"])
    toml = tmp_path / "s.toml"
    toml.write_text("duration_s = 0.1\n")
    err = _usage_error(capsys, ["scenario", str(toml), "--out", str(tmp_path / "no" / "dir" / "run.csv")])
    assert "cannot write" in err
