"""Solves and inverses of the estimators' small systems (5 x 5 to 12 x 12), without numpy's
per-call overhead.

``numpy.linalg.solve`` costs several microseconds in Python before LAPACK starts, eight times per
analysed record; scipy's direct binding of the same LAPACK routine (``dgesv``) costs a fraction
of that. A matrix LAPACK refuses (singular, or an info code) goes to numpy itself, so that the
errors and the propagation of NaN are numpy's.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.linalg import lapack

__all__ = ["inv", "solve"]

Array = NDArray[np.float64]


def solve(a: Array, b: Array) -> Array:
    """``numpy.linalg.solve(a, b)`` for a square ``a`` and a vector or matrix ``b``."""
    _, _, x, info = lapack.dgesv(a, b)
    if info != 0:
        return np.asarray(np.linalg.solve(a, b), dtype=float)
    return np.asarray(x, dtype=float)


def inv(a: Array) -> Array:
    """``numpy.linalg.inv(a)``."""
    return solve(a, np.eye(a.shape[0]))
