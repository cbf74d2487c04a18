"""Analysis off the event loop: a pool of worker processes parses, analyses and packs each upload.

The request handler hands the raw body to a worker and awaits the result, so parsing 200 kB of
JSON and the estimation itself never stall the event loop (reads keep being answered), and the
second core does useful work. Workers return small results: the record's metadata, a digest for
idempotency, the analysis and the compressed signals.
"""

from __future__ import annotations

import asyncio
import hashlib
import json
import logging
import multiprocessing
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np
import orjson

from actuator.identification.analysis import AnalysisResult, analyze
from actuator.identification.mechanical import analyze_current_driven
from actuator.identification.record_parser import parse_record
from backend.storage import json_safe, pack_signals
from contract.record import RecordError, TestRecord

__all__ = ["AnalysisPool", "Processed", "process_upload"]

log = logging.getLogger("ema.backend")


@dataclass(frozen=True)
class Processed:
    """What a worker returns for one upload (or the one-line error of a malformed record)."""

    error: str | None = None
    meta: dict[str, Any] | None = None
    digest: str = ""
    analysis: dict[str, Any] | None = None
    raw: bytes = b""


def _digest(meta: dict[str, Any], signals: dict[str, np.ndarray]) -> str:
    """Content digest of a record: its fields and the exact sample values."""
    h = hashlib.sha256(json.dumps(meta, sort_keys=True, default=str).encode())
    for k in sorted(signals):
        h.update(k.encode())
        h.update(np.ascontiguousarray(signals[k], dtype=np.float64).tobytes())
    return h.hexdigest()


def process_upload(body: bytes) -> Processed:
    """Parse, validate, analyse and pack one uploaded record (runs in a worker)."""
    try:
        data = orjson.loads(body)  # several times faster than json for 16,000 numbers
    except orjson.JSONDecodeError as exc:
        return Processed(error=_not_json(body, exc))
    try:
        record = parse_record(data)
    except RecordError as exc:
        return Processed(error=str(exc))
    s = record.signals
    signals = {
        k: _samples(vals)
        for k, vals in (("u", s.u), ("i_demand", s.i_demand), ("i", s.i), ("w", s.w), ("x", s.x))
        if vals is not None
    }
    meta = {
        "test_uid": str(record.test_uid),
        "actuator_id": record.actuator_id,
        "started_at": record.started_at.isoformat(),
        "sample_rate_hz": record.sample_rate_hz,
        "constants": record.constants.model_dump(),
        "known": record.known,
        "limits": record.limits.model_dump() if record.limits else None,
        "n_samples": max((v.size for v in signals.values()), default=0),
    }
    if record.temperature_c is not None:  # only then: the digest of older records stays the same
        meta["temperature_c"] = record.temperature_c
    try:
        result = _analyse(record, signals, meta)
    except ValueError as exc:  # numpy's LinAlgError too: the estimation overflowed on the samples
        log.warning("upload %s: the analysis failed: %s", meta["test_uid"], exc)
        return Processed(
            error=f"the record cannot be analysed: {exc}; check the signals' scale and units "
            "(u in V, i in A, w in rad/s, x in m)"
        )
    lengths = {v.size for v in signals.values()}
    raw = pack_signals(signals) if len(lengths) == 1 else b""
    # the results as stored: a fit that overflowed has NaN or infinite figures, which are none
    return Processed(meta=meta, digest=_digest(meta, signals), analysis=json_safe(result.to_json()), raw=raw)


def _analyse(record: TestRecord, signals: dict[str, np.ndarray], meta: dict[str, Any]) -> AnalysisResult:
    """The analysis of a parsed record: the six-parameter one, or the mechanical-only one of a
    current-driven record (``meta`` then says so)."""
    limits = record.limits
    result: AnalysisResult
    if record.input == "current":
        # A drive in cyclic synchronous torque: the mechanical-only analysis (no R, L, Ke).
        meta["input"] = "current"  # only then: the digest of voltage records stays the same
        result = analyze_current_driven(
            signals["i_demand"],
            signals.get("x"),
            record.sample_rate_hz,
            kt=(record.known or {}).get("Kt"),
            gear_ratio=record.constants.gear_ratio,
            screw_lead_m=record.constants.screw_lead_m,
        )
    else:
        result = analyze(
            signals["u"],
            signals["i"],
            signals["w"],
            record.sample_rate_hz,
            amplifier_gain=record.constants.amplifier_gain,
            known=record.known,
            supply_v=limits.supply_v if limits else None,
            current_limit_a=limits.current_limit_a if limits else None,
        )
    return result


def _not_json(body: bytes, exc: orjson.JSONDecodeError) -> str:
    """Why a body is not JSON; NaN and infinities (what Python's json.dumps writes) say what to do."""
    at = body[exc.pos : exc.pos + 9].lstrip(b"-")
    if at.startswith((b"NaN", b"Infinity")) or "infinity" in exc.msg:
        return (
            f"the body is not JSON at character {exc.pos}: NaN/Infinity are not JSON; use null for a "
            "missing sample (json.dumps(..., allow_nan=False) catches them before sending)"
        )
    return f"the body is not JSON: {exc}"


def _samples(values: list[float | None]) -> np.ndarray:
    """Samples as floats; JSON nulls become NaN (which the acceptance rules then refuse)."""
    try:
        return np.asarray(values, dtype=float)
    except TypeError:
        return np.asarray([np.nan if v is None else v for v in values], dtype=float)


def _warm() -> int:
    return 0


class AnalysisPool:
    """Worker processes (or threads, with ``workers=0``) that run `process_upload`."""

    def __init__(self, workers: int) -> None:
        self._executor: Executor
        if workers > 0:
            # spawn, not fork: the server process has threads (the event loop, the DB pool).
            self._executor = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))
        else:
            self._executor = ThreadPoolExecutor(4, thread_name_prefix="analysis")
        self.workers = workers

    async def start(self) -> None:
        """Start the workers now, so the first upload does not wait for imports."""
        loop = asyncio.get_running_loop()
        await asyncio.gather(
            *(loop.run_in_executor(self._executor, _warm) for _ in range(max(self.workers, 1)))
        )

    async def process(self, body: bytes) -> Processed:
        """Run `process_upload` in a worker."""
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self._executor, process_upload, body)

    def close(self) -> None:
        self._executor.shutdown(wait=True, cancel_futures=True)
