"""The ``ema.loop/1`` contract (contract.loop_record), ``ema identify-loop``, ``design-pip --from-loop``.

Oracles: the simulation's truth (ideal current loop), the EMPS file's own variables, the exit
statuses and one-line messages of the ``ema analyze`` conventions, and the PIP design of the
reference actuator for a record of the reference actuator.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from actuator.control.loop_experiment import run_loop_experiment
from actuator.control.pip import design_pip
from actuator.identification.records import loop_record
from actuator.model.params import REFERENCE
from bench.closed_loop_id_emps import EMPS_RELATIVE
from contract.atomic import write_json
from contract.loop_record import LoopRecordError, load_loop_record, parse_loop_record
from ema.cli import main
from ema.emps import record_from_emps

EMPS = Path(os.environ.get("EMA_EMPS_DATA") or Path(__file__).resolve().parents[1] / ".." / EMPS_RELATIVE)


@pytest.fixture(scope="module")
def sim_record(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, float]]:
    rec = run_loop_experiment(seed=11, current_loop_hz=None)
    path = tmp_path_factory.mktemp("loop") / "sim.json"
    write_json(path, loop_record(rec.demand, rec.x, rec.rate_hz, rec.force_per_unit, x_ref=rec.x_ref))
    return path, rec.truth


def test_emps_converts_to_a_valid_record() -> None:
    assert EMPS.is_file(), f"the EMPS record must be at {EMPS}; this test does not skip"
    data = record_from_emps(EMPS)
    rec = parse_loop_record(data)
    assert rec.sample_rate_hz == 1000.0
    assert rec.axis.force_per_unit == pytest.approx(35.15065188, rel=1e-9)
    s = rec.signals
    assert len(s.demand) == len(s.x) == 24841 and s.x_ref is not None and len(s.x_ref) == 24841
    assert s.demand[0] == pytest.approx(2.53862809) and s.x[0] == pytest.approx(7.45e-6)
    assert record_from_emps(EMPS)["test_uid"] == data["test_uid"]  # idempotent conversion
    json.dumps(data, allow_nan=False)  # strict JSON


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("{", "not JSON: Expecting property name"),
        ('{"schema": "ema.loop/1", "x": NaN}', "not JSON: NaN is not valid JSON"),
        ('{"schema": "ema.test/1"}', "schema is 'ema.test/1', expected 'ema.loop/1'"),
        ("[1, 2]", "expected a JSON object, got list"),
    ],
)
def test_unreadable_records_say_why_in_one_line(tmp_path: Path, text: str, fragment: str) -> None:
    path = tmp_path / "bad.json"
    path.write_text(text)
    with pytest.raises(LoopRecordError) as info:
        load_loop_record(path)
    assert fragment in str(info.value) and "\n" not in str(info.value)


def test_missing_fields_are_named() -> None:
    data = loop_record([0.0, 1.0], [0.0, 0.0], 1000.0, 1.0)
    del data["axis"]
    with pytest.raises(LoopRecordError, match="axis: field required"):
        parse_loop_record(data)


def test_identify_loop_json_lines_and_a_bad_file(
    tmp_path: Path, sim_record: tuple[Path, dict[str, float]], capsys: pytest.CaptureFixture[str]
) -> None:
    good, truth = sim_record
    bad = tmp_path / "bad.json"
    bad.write_text("not json")
    assert main(["identify-loop", str(good), str(bad), str(good), "--json"]) == 1
    out = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
    assert [o["file"] for o in out] == [str(good), str(bad), str(good)]
    first = out[0]
    assert first["accepted"] and first["reasons"] == []
    for k, v in truth.items():
        assert abs(first["parameters"][k] - v) <= 4 * first["std"][k], k
    assert set(first) >= {"file", "parameters", "std", "fit_percent", "accepted", "reasons"}
    assert out[1]["accepted"] is False and "not JSON" in out[1]["error"]


def test_identify_loop_table_and_error_line(
    tmp_path: Path, sim_record: tuple[Path, dict[str, float]], capsys: pytest.CaptureFixture[str]
) -> None:
    good, _ = sim_record
    missing = tmp_path / "missing.json"
    assert main(["identify-loop", str(missing), str(good)]) == 1
    captured = capsys.readouterr()
    assert captured.err.strip() == f"ema identify-loop: {missing}: cannot read: No such file or directory"
    assert f"{good}: accepted" in captured.out and "mass_kg" in captured.out


def _mat(path: Path, **changes: object) -> Path:
    from scipy import io

    t = np.arange(2000) / 1000.0
    io.savemat(path, {"t": t, "qm": np.sin(t), "qg": np.sin(t), "vir": np.cos(t), "gtau": 35.0, **changes})
    return path


@pytest.mark.parametrize(
    ("make", "fragment"),
    [
        (lambda p: p.write_bytes(b"MATLAB 5.0"), "not a MATLAB .mat file"),  # truncated header
        (lambda p: p.write_bytes(_mat(p).read_bytes()[:50]), "not a MATLAB .mat file"),
        (lambda p: _mat(p, gtau=np.array([])), "not the EMPS record: gtau"),
        (lambda p: _mat(p, gtau="abc"), "not the EMPS record: gtau"),
        (lambda p: _mat(p, t="abc"), "not the EMPS record: t"),
        (lambda p: _mat(p, vir=np.array([[1, 2], [3]], dtype=object)), "not the EMPS record: vir"),
    ],
    ids=["short-header", "truncated", "empty-gtau", "text-gtau", "text-t", "ragged-vir"],
)
def test_a_bad_emps_file_is_refused_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], make: object, fragment: str
) -> None:
    # scipy raises MatReadError or IndexError on such files, numpy ValueError or TypeError
    path = tmp_path / "DATA_EMPS.mat"
    make(path)  # type: ignore[operator]
    assert main(["identify-loop", "--from-emps", str(path)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.startswith(f"ema identify-loop: {path}: {fragment}"), err
    assert len(err.strip().splitlines()) == 1


def test_a_refused_record_exits_0_with_reasons(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "flat.json"
    write_json(path, loop_record(np.full(5000, 0.2), np.linspace(0, 1e-3, 5000), 1000.0, 10.0))
    assert main(["identify-loop", str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["accepted"] is False and out["parameters"] == {}
    assert any("the demand is constant" in r for r in out["reasons"])


def test_design_pip_from_loop_matches_the_design_from_the_true_parameters(
    sim_record: tuple[Path, dict[str, float]], capsys: pytest.CaptureFixture[str]
) -> None:
    good, _ = sim_record
    assert main(["design-pip", "--from-loop", str(good), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    want = design_pip(REFERENCE)
    assert got["gains"]["k_w"] == pytest.approx(want.k_w, rel=1e-3)
    assert got["gains"]["k_x"] == pytest.approx(want.k_x, rel=1e-3)
    assert got["gains"]["k_i"] == pytest.approx(want.k_i, rel=1e-3)


def test_design_pip_from_a_refused_loop_record_is_a_usage_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "flat.json"
    write_json(path, loop_record(np.full(5000, 0.2), np.zeros(5000), 1000.0, 10.0))
    with pytest.raises(SystemExit) as info:
        main(["design-pip", "--from-loop", str(path)])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "the identification was refused" in err
