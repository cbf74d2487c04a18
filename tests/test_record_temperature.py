"""``temperature_c`` in the record, ``referred`` in the result, ``--temperature-c`` in the CLI.

Oracles: the simulation's truth at 20 C (recovered by the referral within 4 std), the contract's
range (-60..200 C, finite), and a record without a temperature analysed exactly as before.
"""

from __future__ import annotations

import json
import math
from functools import cache
from pathlib import Path
from typing import Any

import pytest

from actuator.identification.perturbation import run_test
from actuator.identification.record_parser import parse_record
from actuator.identification.records import analyze_record, record_from_trajectory
from actuator.model.params import REFERENCE, PhysicalParams
from actuator.model.thermal import Thermal, at_temperature
from contract.record import RecordError
from ema.cli import main
from ema.records import load_record


@cache
def _record_at(temperature_c: float | None) -> dict[str, Any]:
    plant = (
        REFERENCE
        if temperature_c is None
        else PhysicalParams(**at_temperature(REFERENCE.as_dict(), temperature_c))
    )
    traj = run_test(plant, seed=11, duration_s=2.0)
    return record_from_trajectory(traj, 1000.0, temperature_c=temperature_c)


@pytest.mark.parametrize("value", [-60.1, 200.5, 1e308, "hot", True, None])
def test_a_temperature_outside_the_range_or_not_a_number_is_named(value: Any) -> None:
    data = {**_record_at(None), "temperature_c": value}
    if value is None:  # JSON null: the same as no temperature
        assert parse_record(data).temperature_c is None
        return
    with pytest.raises(RecordError, match=r"^temperature_c: "):
        parse_record(data)


def test_non_finite_temperatures_are_refused() -> None:
    for value in (math.nan, math.inf, -math.inf):
        with pytest.raises(RecordError, match=r"^temperature_c: .*finite"):
            parse_record({**_record_at(None), "temperature_c": value})


def test_the_range_ends_are_allowed() -> None:
    for value in (-60, 200, 20.25):
        assert parse_record({**_record_at(None), "temperature_c": value}).temperature_c == value


def test_referred_parameters_recover_the_20_c_truth() -> None:
    rec = parse_record(_record_at(55.0))
    res = analyze_record(rec)
    assert res.accepted and res.referred is not None
    ref = res.referred
    assert ref["temperature_c"] == 55.0 and ref["temperature_std_k"] == 1.0
    truth = REFERENCE.as_dict()
    for k in ("R", "Kt", "Ke"):
        # As measured: the hot value, many std away from the 20 C truth; referred: the truth.
        assert abs(res.parameters[k] - truth[k]) > 4 * res.std[k]
        assert abs(ref["parameters"][k] - truth[k]) < 4 * ref["std"][k]
        assert ref["std"][k] > res.std[k] / (1 + 35 * 0.00393)  # the temperature's 1 K adds to it
    for k in ("L", "D", "J"):
        assert ref["parameters"][k] == res.parameters[k]
    body = res.to_json()
    assert body["referred"] == ref and body["parameters"] == res.parameters


def test_the_actuators_coefficients_are_used() -> None:
    rec = parse_record(_record_at(55.0))
    default = analyze_record(rec).referred
    other = analyze_record(rec, thermal=Thermal(0.0050, -0.0020)).referred
    assert default is not None and other is not None
    f_def, f_oth = 1 + 0.00393 * 35, 1 + 0.0050 * 35
    assert other["parameters"]["R"] == pytest.approx(default["parameters"]["R"] * f_def / f_oth, rel=1e-12)


def test_a_record_without_temperature_is_analysed_as_before() -> None:
    rec = parse_record(_record_at(None))
    assert "temperature_c" not in rec.to_json()
    res = analyze_record(rec)
    assert res.referred is None and "referred" not in res.to_json()


def test_simulate_test_temperature_option(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "hot.json"
    assert main(["simulate-test", "--out", str(out), "--duration", "2", "--temperature-c", "45"]) == 0
    rec = load_record(out)
    assert rec.temperature_c == 45.0
    capsys.readouterr()
    assert main(["analyze", "--json", str(out)]) == 0
    line = json.loads(capsys.readouterr().out)
    truth = REFERENCE.as_dict()
    assert abs(line["parameters"]["R"] / truth["R"] - (1 + 0.00393 * 25)) < 0.02
    assert abs(line["referred"]["parameters"]["R"] - truth["R"]) < 4 * line["referred"]["std"]["R"]
    assert main(["analyze", str(out)]) == 0
    assert "referred to 20 C from 45 C" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--temperature-c", "250"], "--temperature-c must be from -60 to 200 C"),
        (["--temperature-c", "nan"], "--temperature-c must be from -60 to 200 C"),
        (["--temperature-c", "30", "--thermal", "alpha_R=0.02"], "--thermal: alpha_R must be in"),
    ],
)
def test_bad_temperature_options_exit_2_with_one_line(
    capsys: pytest.CaptureFixture[str], argv: list[str], fragment: str
) -> None:
    with pytest.raises(SystemExit) as info:
        main(["simulate-test", *argv])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and fragment in err, err
