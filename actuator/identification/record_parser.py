"""The one fast reader of ``ema.test/1`` records: orjson to numpy, structure checked by pydantic.

A 4 s, 1 kHz record holds 16,000 samples. Validating each of them as a pydantic ``StrictFloat``
and then converting the lists to arrays again costs more than the analysis of the record, so the
samples take a shorter road: the record's types are read once per signal (``set(map(type, ..))``,
a C loop) and, when every sample is a JSON number or null, the list goes to numpy in one call;
the pydantic model validates the rest of the record (ids, time, constants, limits, known).

The strictness is exactly that of `contract.record.TestRecord`: anything the fast road is not sure of
(a boolean or a string among the samples, a signal that is not a list, a missing field, ...) is
validated by the full model instead, so the same one-line message names the problem.

It parses what it is given, bytes or decoded JSON, and reads no file (``actuator`` does no I/O):
a record file is read by `contract.record.read_record_file`, or ``ema.records.load_record`` for
both steps.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import orjson
from numpy.typing import NDArray

from contract.record import SCHEMA, RecordError, RecordSignals, TestRecord, validate_record

__all__ = [
    "parse_record",
    "parse_record_bytes",
    "parse_record_fast",
    "signal_arrays",
]

Array = NDArray[np.float64]
_NUMBERS = frozenset({float, int})
_REQUIRED = ("u", "i", "w")
_OPTIONAL = ("x", "i_demand")
_EMPTY_SIGNALS: dict[str, list[float]] = {"u": [], "i": [], "w": []}


def _samples(values: object, booleans: bool = True) -> Array | None:
    """A JSON list of numbers (and nulls, as NaN) as float64, or None when it is anything else.

    None sends the record to the full validation, which says what is wrong. ``booleans=False``
    says the JSON text held no ``true``/``false`` at all: then numpy's own type of the list
    tells numbers from anything else (a boolean is the one thing it would turn into a number).
    """
    if type(values) is not list:
        return None
    if not booleans:
        try:
            arr = np.asarray(values)
        except (ValueError, OverflowError):
            arr = None  # ragged nested lists or huge integers: decide by the types below
        if arr is not None and arr.ndim == 1 and arr.dtype.kind in "fi":
            out = arr.astype(np.float64, copy=False)
            return out if arr.dtype.kind == "f" or np.isfinite(out).all() else None
    kinds = set(map(type, values))
    if kinds <= _NUMBERS:
        try:
            arr = np.asarray(values, dtype=np.float64)
        except OverflowError:
            return None  # an integer beyond the float range: the model refuses it
        if int in kinds and not np.isfinite(arr).all():
            return None
        return arr
    if kinds <= {float, int, type(None)}:
        obj = np.asarray(values, dtype=object)
        obj[obj == None] = np.nan  # noqa: E711 - elementwise comparison, not identity
        return _finite_ints(obj.astype(np.float64), int in kinds)
    return None


def _finite_ints(arr: Array, has_int: bool) -> Array | None:
    if has_int and np.isinf(arr).any():
        return None
    return arr


def parse_record_fast(data: Any) -> TestRecord:
    """Validate a decoded JSON value as a test record, with the signals as float64 arrays.

    The result is a `TestRecord` whose ``signals.u``, ``.i``, ``.w`` (and ``.x``) are numpy
    arrays [V, A, rad/s, m] with NaN for a JSON null.

    Raises
    ------
    RecordError
        With the same one-line description as `contract.record.validate_record`.
    """
    fast = _try_fast(data, booleans=True)
    if fast is not None:
        return fast
    record = validate_record(data)  # raises the one-line message of what is wrong
    return _with_arrays(record)


def _try_fast(data: Any, booleans: bool) -> TestRecord | None:
    if type(data) is not dict or data.get("schema") != SCHEMA:
        return None
    signals = data.get("signals")
    if type(signals) is not dict or not all(k in signals for k in _REQUIRED):
        return None
    arrays: dict[str, Any] = {}
    for key in _REQUIRED:
        arr = _samples(signals[key], booleans)
        if arr is None:
            return None
        arrays[key] = arr
    for key in _OPTIONAL:  # every sampled signal the model knows is checked, not passed through
        vals = signals.get(key)
        if vals is not None:
            arr = _samples(vals, booleans)
            if arr is None:
                return None
            arrays[key] = arr
    extras = {k: v for k, v in signals.items() if k not in arrays and k not in _OPTIONAL}
    try:
        head = TestRecord.model_validate({**data, "signals": _EMPTY_SIGNALS})
    except ValueError:
        return None  # the full validation gives the message
    optional = {k: arrays.pop(k, None) for k in _OPTIONAL}
    head.signals = RecordSignals.model_construct(**optional, **arrays, **extras)
    return head


def _with_arrays(record: TestRecord) -> TestRecord:
    """A record validated by the full model, its signals as arrays (nulls as NaN)."""
    s = record.signals
    arrays: dict[str, Any] = {
        k: np.asarray([np.nan if v is None else v for v in vals], dtype=np.float64)
        for k, vals in (("u", s.u), ("i_demand", s.i_demand), ("i", s.i), ("w", s.w), ("x", s.x))
        if vals is not None
    }
    extras = dict(s.model_extra or {})
    record.signals = RecordSignals.model_construct(
        x=arrays.pop("x", None), u=arrays.pop("u", None), **arrays, **extras
    )
    return record


def parse_record_bytes(body: bytes | str) -> TestRecord:
    """Parse and validate a record from its JSON text (`parse_record_fast` after orjson).

    Raises
    ------
    RecordError
        ``not JSON: ...`` with the position, or what `parse_record_fast` says.
    """
    try:
        data = orjson.loads(body)
    except orjson.JSONDecodeError as exc:
        raise RecordError(f"not JSON: {exc.msg} at line {exc.lineno} column {exc.colno}") from None
    raw = body.encode() if isinstance(body, str) else body
    fast = _try_fast(data, booleans=b"true" in raw or b"false" in raw)
    return fast if fast is not None else _with_arrays(validate_record(data))


def signal_arrays(record: TestRecord) -> dict[str, Array]:
    """The record's signals as float64 arrays (``x`` only when present), NaN for a null."""
    s = record.signals
    out = {}
    for key, vals in (("u", s.u), ("i", s.i), ("w", s.w), ("x", s.x)):
        if vals is None:
            continue
        if isinstance(vals, np.ndarray):
            out[key] = vals
        else:
            out[key] = np.asarray([np.nan if v is None else v for v in vals], dtype=np.float64)
    return out


parse_record = parse_record_fast
"""Validate a decoded JSON record, signals as float64 arrays (the reader the product uses)."""
