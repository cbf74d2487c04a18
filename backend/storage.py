"""Compact storage of raw signals: float32, byte-shuffled, zlib-compressed.

float32 keeps 7 significant digits, far below the sensor noise; shuffling the bytes of each sample
(all first bytes, then all second bytes, ...) groups the slowly varying exponent bytes, which
roughly doubles what zlib can do with measured, noisy signals.

`json_safe` makes an analysis' results storable in a JSON column (PostgreSQL's JSON has no NaN).
"""

from __future__ import annotations

import json
import math
import struct
import zlib
from typing import Any

import numpy as np
from numpy.typing import NDArray

__all__ = ["json_safe", "pack_signals", "unpack_signals"]

MAGIC = b"EMS1"


def pack_signals(signals: dict[str, NDArray[np.float64]]) -> bytes:
    """Signals of equal length -> bytes: a small JSON header, then the shuffled float32 payload."""
    names = list(signals)
    n = len(next(iter(signals.values()))) if signals else 0
    data = np.vstack([np.asarray(signals[k], dtype=np.float32) for k in names]) if names else np.zeros((0, 0))
    shuffled = np.ascontiguousarray(data.astype("<f4")).view(np.uint8).reshape(-1, 4).T.tobytes()
    header = json.dumps({"names": names, "n": n}).encode()
    return MAGIC + struct.pack("<I", len(header)) + header + zlib.compress(shuffled, 6)


def unpack_signals(blob: bytes) -> dict[str, NDArray[np.float64]]:
    """Inverse of `pack_signals` (values come back as float64)."""
    if blob[:4] != MAGIC:
        raise ValueError("not a packed signal blob")
    (hlen,) = struct.unpack("<I", blob[4:8])
    header = json.loads(blob[8 : 8 + hlen])
    names, n = header["names"], header["n"]
    raw = np.frombuffer(zlib.decompress(blob[8 + hlen :]), dtype=np.uint8)
    data = raw.reshape(4, -1).T.copy().view("<f4").reshape(len(names), n)
    return {k: data[i].astype(np.float64) for i, k in enumerate(names)}


def json_safe(x: Any) -> Any:
    """Plain JSON of an analysis' results: numpy scalars to floats, NaN and infinities to None
    (a fit that overflowed), so that PostgreSQL stores them and the answer can be written."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [json_safe(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x
