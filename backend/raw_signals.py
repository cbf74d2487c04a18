"""A test's raw signals for the API: streamed JSON, binary NPY, and a min/max view for plots.

Three forms of the same columns (``t`` [s], ``u`` [V], ``i`` [A], ``w`` [rad/s], ``x`` [m] when
recorded, and for an accepted test the model's ``model_i`` [A] and ``model_w`` [rad/s]):

- JSON (``format=json``), written column by column in chunks, so a million samples never sit
  in memory as one document; a missing sample (NaN) or a time beyond float range is ``null``;
- NPY (``format=npy``): one structured array, a row per sample, fields in the column order,
  ``t`` as little-endian float64 and every other column as the stored float32 (``<f4``),
  missing samples NaN; ``numpy.load`` reads it, and any NPY reader (format version 1.0);
- a decimated view (``max_points=N``): the samples cut into at most N buckets of equal length,
  each with the time of its first sample and, per signal, the least and the greatest value, so
  that a plot of the envelope keeps every spike.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from actuator.identification.model_output import model_output
from backend.storage import unpack_signals

__all__ = ["CHUNK", "RawSignals", "decimated", "json_chunks", "npy_bytes", "raw_signals"]

CHUNK = 65_536
"""Samples per JSON chunk."""


@dataclass(frozen=True)
class RawSignals:
    """The columns of a test, in answer order; ``t`` is float64, the others float32 values."""

    test_uid: str
    actuator_id: str
    sample_rate_hz: float | None
    columns: dict[str, NDArray[np.float64]]

    @property
    def n(self) -> int:
        """Samples per column."""
        return len(self.columns["t"])


def raw_signals(
    test_uid: str,
    actuator_id: str,
    sample_rate_hz: float | None,
    blob: bytes,
    model: tuple[dict[str, float], float, dict[str, Any] | None] | None,
) -> RawSignals:
    """Unpack a stored blob; ``model`` = (parameters, amplifier gain, diagnostics) of an accepted test."""
    signals = unpack_signals(blob)
    n = len(next(iter(signals.values()))) if signals else 0
    rate = sample_rate_hz or 1.0
    with np.errstate(over="ignore", invalid="ignore"):  # a tiny rate: times beyond float range
        columns: dict[str, NDArray[np.float64]] = {"t": (np.arange(n) / rate).round(9)}
    columns.update(signals)
    if model is not None:
        parameters, gain, diagnostics = model
        out = model_output(parameters, signals["u"], rate, gain, diagnostics)
        # As stored signals are: float32 (what a plot can show; the model is smooth).
        columns["model_i"] = out[0].astype(np.float32).astype(np.float64)
        columns["model_w"] = out[1].astype(np.float32).astype(np.float64)
    return RawSignals(test_uid, actuator_id, sample_rate_hz, columns)


def _numbers(values: NDArray[np.float64]) -> str:
    """JSON numbers of a chunk, non-finite ones as null (what ``json`` would write for floats)."""
    finite = np.isfinite(values)
    if finite.all():
        return json.dumps(values.tolist())[1:-1]
    column = values.astype(object)
    column[~finite] = None
    return json.dumps(column.tolist())[1:-1]


def json_chunks(raw: RawSignals) -> Iterator[bytes]:
    """The JSON document of the signals, in pieces of at most `CHUNK` samples."""
    head = {"test_uid": raw.test_uid, "actuator_id": raw.actuator_id, "sample_rate_hz": raw.sample_rate_hz}
    yield json.dumps(head)[:-1].encode()
    for name, values in raw.columns.items():
        yield f", {json.dumps(name)}: [".encode()
        for lo in range(0, len(values), CHUNK):
            yield (("," if lo else "") + _numbers(values[lo : lo + CHUNK])).encode()
        yield b"]"
    yield b"}"


def npy_dtype(names: list[str]) -> np.dtype[Any]:
    """The structured dtype of the NPY form: ``t`` float64, the rest float32, little-endian."""
    return np.dtype([(k, "<f8" if k == "t" else "<f4") for k in names])


def npy_bytes(raw: RawSignals) -> bytes:
    """The NPY file of the signals (structured array, one row per sample)."""
    table = np.empty(raw.n, dtype=npy_dtype(list(raw.columns)))
    for k, v in raw.columns.items():
        with np.errstate(over="ignore", invalid="ignore"):
            table[k] = v
    buf = io.BytesIO()
    np.lib.format.write_array(buf, table, version=(1, 0), allow_pickle=False)
    return buf.getvalue()


def decimated(raw: RawSignals, max_points: int) -> dict[str, Any]:
    """At most ``max_points`` buckets, each with its first time and every signal's min and max.

    Returns
    -------
    dict
        ``bucket_samples`` (samples per bucket; the last may have fewer), ``n_samples``, ``t``
        (time of each bucket's first sample [s]) and per signal ``<name>_min`` and
        ``<name>_max``; a bucket with no valid sample of a signal gives null there.
    """
    n = raw.n
    size = max(1, math.ceil(n / max_points))
    starts = np.arange(0, n, size)
    out: dict[str, Any] = {
        "test_uid": raw.test_uid,
        "actuator_id": raw.actuator_id,
        "sample_rate_hz": raw.sample_rate_hz,
        "n_samples": n,
        "bucket_samples": size,
        "t": _listed(raw.columns["t"][starts]),
    }
    for name, values in raw.columns.items():
        if name == "t":
            continue
        if n == 0:
            out[f"{name}_min"], out[f"{name}_max"] = [], []
            continue
        padded = np.full(len(starts) * size, np.nan)
        padded[:n] = values
        buckets = padded.reshape(len(starts), size)
        empty = np.isnan(buckets).all(axis=1)
        safe = np.where(np.isnan(buckets), np.inf, buckets)
        lo = np.where(empty, np.nan, safe.min(axis=1))
        safe = np.where(np.isnan(buckets), -np.inf, buckets)
        hi = np.where(empty, np.nan, safe.max(axis=1))
        out[f"{name}_min"], out[f"{name}_max"] = _listed(lo), _listed(hi)
    return out


def _listed(values: NDArray[np.float64]) -> list[float | None]:
    finite = np.isfinite(values)
    if finite.all():
        return values.tolist()  # type: ignore[no-any-return]
    column = values.astype(object)
    column[~finite] = None
    return column.tolist()  # type: ignore[no-any-return]
