"""Compact storage of raw signals: float32, byte-shuffled, zlib-compressed.

float32 keeps 7 significant digits, far below the sensor noise; shuffling the bytes of each sample
(all first bytes, then all second bytes, ...) groups the slowly varying exponent bytes, which
roughly doubles what zlib can do with measured, noisy signals.
"""

from __future__ import annotations

import json
import struct
import zlib

import numpy as np
from numpy.typing import NDArray

__all__ = ["pack_signals", "unpack_signals"]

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
