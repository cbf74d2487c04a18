"""The fast record reader (actuator.identification.record_parser): the full model's records and refusals.

Oracle: `contract.record.validate_record`, the pydantic model that checks every sample; the fast road
must accept exactly what it accepts (with the same values) and refuse with its message.
"""

from __future__ import annotations

import copy
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np
import orjson
import pytest

from actuator.identification.perturbation import run_test
from actuator.identification.record_parser import (
    parse_record_bytes,
    parse_record_fast,
    signal_arrays,
)
from actuator.identification.records import record_from_trajectory
from actuator.model.params import REFERENCE
from contract.record import RecordError, validate_record
from ema.records import load_record


@cache
def _base() -> dict[str, Any]:
    return record_from_trajectory(run_test(REFERENCE, seed=3, duration_s=0.5), 1000.0)


def _record() -> dict[str, Any]:
    return copy.deepcopy(_base())


def test_values_are_those_of_the_full_model() -> None:
    rec = _record()
    rec["signals"]["i"][5] = None  # a lost frame: NaN in the arrays
    rec["signals"]["w"][7] = 3  # a JSON integer is a number
    fast = parse_record_fast(rec)
    full = validate_record(copy.deepcopy(rec))
    assert isinstance(fast.signals.u, np.ndarray) and fast.signals.u.dtype == np.float64
    for key, arr in signal_arrays(fast).items():
        expected = np.array([np.nan if v is None else v for v in getattr(full.signals, key)], dtype=float)
        np.testing.assert_array_equal(arr, expected)
    assert np.isnan(fast.signals.i[5]) and fast.signals.w[7] == 3.0
    assert fast.model_dump(exclude={"signals"}) == full.model_dump(exclude={"signals"})
    assert fast == parse_record_fast(orjson.loads(orjson.dumps(fast.to_json())))


@pytest.mark.parametrize(
    ("path", "value"),
    [
        (("signals", "u", 3), True),
        (("signals", "w", 0), "1.5"),
        (("signals", "i", 9), [1.0]),
        (("signals", "x", 2), False),
        (("signals", "i_demand"), "AAA"),  # an optional signal is checked like the others
        (("signals", "i_demand"), [1.0, True]),
        (("signals", "u"), "not a list"),
        (("signals", "i"), {"0": 1.0}),
        (("sample_rate_hz",), True),
        (("constants", "gear_ratio"), -1.0),
        (("started_at",), "yesterday"),
        (("signals", "u", 1), 10**400),
    ],
)
def test_bad_values_are_refused_with_the_full_models_message(path: tuple[Any, ...], value: Any) -> None:
    rec = _record()
    target: Any = rec
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    with pytest.raises(RecordError) as full:
        validate_record(copy.deepcopy(rec))
    with pytest.raises(RecordError) as fast:
        parse_record_fast(rec)
    assert str(fast.value) == str(full.value)
    assert "\n" not in str(fast.value)
    if not (isinstance(value, int) and value > 2**64):  # orjson writes no such integer
        with pytest.raises(RecordError) as from_bytes:
            parse_record_bytes(orjson.dumps(rec))
        assert str(from_bytes.value) == str(full.value)


def test_missing_signal_and_extra_fields() -> None:
    rec = _record()
    rec["signals"]["temperature"] = ["kept as it is"]  # extra signals are allowed, unvalidated
    rec["signals"]["x"] = None
    parsed = parse_record_fast(rec)
    assert parsed.signals.x is None and parsed.signals.model_extra == {"temperature": ["kept as it is"]}
    del rec["signals"]["w"]
    with pytest.raises(RecordError, match=r"^signals\.w: field required$"):
        parse_record_fast(rec)


def test_bytes_and_files(tmp_path: Path) -> None:
    body = orjson.dumps(_base())
    assert parse_record_bytes(body) == parse_record_fast(_record())
    with pytest.raises(RecordError, match=r"^not JSON: .* at line 1 column \d+$"):
        parse_record_bytes(body[:-40])
    path = tmp_path / "r.json"
    path.write_bytes(body)
    assert load_record(path).test_uid == parse_record_bytes(body).test_uid
    path.write_bytes(b"\xff\xfe{}")
    with pytest.raises(RecordError, match=r"^not a text file \(expected JSON\)$"):
        load_record(path)
