"""The detectors of the observer bank's tests: CUSUMs of a normalised residual
(`ResidualCusum`) and a count of identical readings (`Liveness`), both on the hot path.
"""

from __future__ import annotations

import math

__all__ = ["Liveness", "ResidualCusum"]


class ResidualCusum:
    """CUSUMs of a normalised residual: two-sided on its mean, one-sided on its square.

    The mean tests catch offsets (a bias, a loss while moving); the square catches a residual
    that has become too large in spread without a consistent sign (extra noise, a lost current
    while the loop's own noise drives it). ``g`` is the larger, on the scale of the mean test's
    threshold. ``peak`` remembers it, decaying slowly, as the evidence for isolation.
    """

    __slots__ = ("g", "hi", "k", "k2", "lo", "peak", "ratio", "var")

    def __init__(self, k: float, k2: float, ratio: float) -> None:
        self.k = k
        self.k2 = k2
        self.ratio = ratio
        self.hi = self.lo = self.var = self.g = self.peak = 0.0

    def update(self, z: float) -> float:
        hi = self.hi + z - self.k
        lo = self.lo - z - self.k
        var = self.var + z * z - self.k2
        self.hi = hi if hi > 0.0 else 0.0
        self.lo = lo if lo > 0.0 else 0.0
        self.var = var if var > 0.0 else 0.0
        g = self.hi if self.hi > self.lo else self.lo
        gv = self.var * self.ratio
        if gv > g:
            g = gv
        self.g = g
        decayed = self.peak - 0.05
        self.peak = g if g > decayed else decayed
        return g

    def reset(self) -> None:
        self.hi = self.lo = self.var = self.g = self.peak = 0.0


class Liveness:
    """Counts identical consecutive readings: a healthy, noisy sensor never repeats for long."""

    __slots__ = ("last", "same")

    def __init__(self) -> None:
        self.last = math.nan
        self.same = 0

    def update(self, y: float) -> int:
        self.same = self.same + 1 if y == self.last else 0
        self.last = y
        return self.same
