"""The ``ema.test/1`` record contract (contract.record): validation errors, round trips, atomic writes.

Oracles: the record we built (what we broke is what the message must name), JSON round trips,
and the simulated trajectory the record was made from.
"""

from __future__ import annotations

import copy
import json
import re
import uuid
from datetime import UTC, datetime, timedelta, timezone
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from actuator.identification.perturbation import run_test
from actuator.identification.record_parser import parse_record
from actuator.identification.records import analyze_record, record_from_trajectory
from actuator.model.params import REFERENCE, REFERENCE_LIMITS, Constants
from actuator.model.simulate import Trajectory
from contract.atomic import write_json
from contract.record import SCHEMA, RecordError
from ema.records import load_record


@cache
def _traj(seed: int = 1) -> Trajectory:
    return run_test(REFERENCE, seed=seed, duration_s=2.0)


def _record(**kwargs: Any) -> dict[str, Any]:
    return record_from_trajectory(_traj(), 1000.0, **kwargs)


def _refuse(data: Any, pattern: str) -> str:
    """parse_record must raise RecordError matching ``pattern``, on one line."""
    with pytest.raises(RecordError, match=pattern) as info:
        parse_record(data)
    message = str(info.value)
    assert "\n" not in message
    return message


@pytest.mark.parametrize(
    ("data", "kind"), [([1, 2], "list"), ("text", "str"), (None, "NoneType"), (3.5, "float")]
)
def test_non_object_is_refused(data: Any, kind: str) -> None:
    _refuse(data, f"^expected a JSON object, got {kind}$")


def test_wrong_schema_is_refused() -> None:
    rec = _record()
    rec["schema"] = "ema.test/2"
    _refuse(rec, r"^schema is 'ema\.test/2', expected 'ema\.test/1'$")
    del rec["schema"]
    _refuse(rec, r"^schema is None, expected 'ema\.test/1'$")


@pytest.mark.parametrize(
    ("path", "expected"),
    [
        (("actuator_id",), "actuator_id: field required"),
        (("test_uid",), "test_uid: field required"),
        (("started_at",), "started_at: field required"),
        (("constants",), "constants: field required"),
        (("signals", "u"), "signals.u: field required"),
        (("constants", "gear_ratio"), "constants.gear_ratio: field required"),
    ],
)
def test_missing_field_is_named(path: tuple[str, ...], expected: str) -> None:
    rec = _record()
    node = rec
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    _refuse(rec, f"^{re.escape(expected)}$")


def test_bad_uuid_is_named() -> None:
    rec = _record()
    rec["test_uid"] = "not-a-uuid"
    _refuse(rec, "^test_uid: input should be a valid uuid")


def test_bad_values_are_named() -> None:
    rec = _record()
    rec["constants"]["amplifier_gain"] = 0.0
    rec["started_at"] = "yesterday"
    message = _refuse(rec, "constants.amplifier_gain: input should be greater than 0")
    assert "started_at:" in message


def test_many_errors_stay_on_one_line() -> None:
    rec = _record()
    for key in ("actuator_id", "test_uid", "started_at", "constants", "signals"):
        del rec[key]
    # Three errors are spelled out (in the model's field order), the rest counted.
    _refuse(rec, r"^test_uid: field required; actuator_id: field required; .*\(and 2 more\)$")


def test_load_record_refuses_non_json(tmp_path: Path) -> None:
    f = tmp_path / "bad.json"
    f.write_text("{not json", encoding="utf-8")
    with pytest.raises(RecordError, match=r"^not JSON: .* at line 1 column 2$"):
        load_record(f)


def test_load_record_refuses_binary(tmp_path: Path) -> None:
    f = tmp_path / "bin.json"
    f.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(RecordError, match=r"^not a text file \(expected JSON\)$"):
        load_record(f)


def test_load_record_reports_an_unreadable_path(tmp_path: Path) -> None:
    with pytest.raises(RecordError, match=r"^cannot read: No such file or directory$"):
        load_record(tmp_path / "missing.json")


def test_load_record_refuses_a_json_array(tmp_path: Path) -> None:
    f = tmp_path / "list.json"
    f.write_text("[]", encoding="utf-8")
    with pytest.raises(RecordError, match=r"^expected a JSON object, got list$"):
        load_record(f)


def test_record_from_trajectory_parses_back_with_the_signals() -> None:
    traj = _traj()
    c = Constants(amplifier_gain=1.5, gear_ratio=8.0, screw_lead_m=0.004)
    rec = record_from_trajectory(
        traj, 1000.0, actuator_id="EMA-0042", constants=c, limits=REFERENCE_LIMITS, known={"Ke": 0.05}
    )
    parsed = parse_record(json.loads(json.dumps(rec)))
    assert parsed.schema_ == SCHEMA
    assert parsed.actuator_id == "EMA-0042"
    assert parsed.sample_rate_hz == 1000.0
    assert (parsed.constants.amplifier_gain, parsed.constants.gear_ratio, parsed.constants.screw_lead_m) == (
        1.5,
        8.0,
        0.004,
    )
    assert parsed.known == {"Ke": 0.05}
    assert parsed.limits is not None and parsed.limits.current_limit_a == 10.0
    for name in ("u", "i", "w", "x"):
        assert_allclose(np.array(getattr(parsed.signals, name)), getattr(traj, name), rtol=0, atol=0)
    assert isinstance(parsed.test_uid, uuid.UUID)


def test_to_json_round_trips() -> None:
    parsed = parse_record(_record())
    again = parse_record(json.loads(json.dumps(parsed.to_json())))
    assert again == parsed


def test_null_samples_survive_parsing_for_the_analysis_to_count_as_missing() -> None:
    rec = _record()
    rec["signals"]["w"][10] = None
    parsed = parse_record(rec)
    assert np.isnan(parsed.signals.w[10])  # a null is NaN in the parsed arrays
    result = analyze_record(parsed)
    assert result.accepted, result.reasons
    assert result.missing_samples == {"current": 0, "speed": 1}


def test_test_uid_is_deterministic_for_the_same_content() -> None:
    a = _record(started_at=datetime(2026, 1, 1, tzinfo=UTC))
    b = _record(started_at=datetime(2026, 6, 1, tzinfo=UTC))
    assert a["test_uid"] == b["test_uid"]
    assert uuid.UUID(a["test_uid"]).version == 5


def test_test_uid_differs_for_different_content() -> None:
    base = _record()["test_uid"]
    assert record_from_trajectory(_traj(2), 1000.0)["test_uid"] != base
    assert _record(actuator_id="EMA-0002")["test_uid"] != base
    assert _record(known={"Ke": 0.05})["test_uid"] != base
    assert _record(limits=REFERENCE_LIMITS)["test_uid"] != base


def test_started_at_is_rendered_in_utc() -> None:
    # 14:35 at UTC+1 is 13:35 UTC: the instant must survive the "Z" suffix.
    local = datetime(2026, 12, 12, 14, 35, tzinfo=timezone(timedelta(hours=1)))
    rec = _record(started_at=local)
    assert parse_record(rec).started_at == local
    assert rec["started_at"] == "2026-12-12T13:35:00Z"


def test_analyze_record_uses_the_record_limits() -> None:
    rec = _record(limits=REFERENCE_LIMITS)
    assert analyze_record(parse_record(rec)).accepted
    rec["limits"]["current_limit_a"] = 3.0
    result = analyze_record(parse_record(rec))
    assert not result.accepted
    assert any("3 A limit" in r for r in result.reasons)


def test_analyze_record_uses_the_known_block() -> None:
    result = analyze_record(parse_record(_record(known={"Ke": 0.05})))
    assert result.accepted
    assert result.parameters["Ke"] == 0.05


def test_write_json_writes_atomically_and_leaves_no_temp_file(tmp_path: Path) -> None:
    target = tmp_path / "rec.json"
    target.write_text("old", encoding="utf-8")
    data = _record()
    write_json(target, data)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rec.json"]
    assert json.loads(target.read_text(encoding="utf-8")) == data
    assert load_record(target) == parse_record(copy.deepcopy(data))
