"""Timing of the live loops: the period, lateness and compute time of every step (`LoopTiming`,
`TimingSummary`) and the deadline health that degrades a loop that cannot keep its period
(`DeadlineHealth`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from gateway.control.config import HealthLimits

__all__ = ["LATENESS_BINS", "LATENESS_BIN_S", "DeadlineHealth", "LoopTiming", "TimingSummary"]

LATENESS_BIN_S = 50e-6  # the lateness histogram's bin [s]
LATENESS_BINS = 20000  # up to 1 s; later ones share the last bin


class DeadlineHealth:
    """Whether a loop keeps its period: the rule of `HealthLimits` over sliding windows.

    Constant memory and a few operations per step: a ring of per-sample miss counts.

    Parameters
    ----------
    limits : HealthLimits
        The rule.

    Attributes
    ----------
    degraded : bool
        The loop's state now.
    episodes : int
        Times it degraded.
    degraded_samples : int
        Samples it spent degraded [samples].
    reason : str
        Why it degraded last (for the log).
    """

    def __init__(self, limits: HealthLimits) -> None:
        self.limits = limits
        self._size = max(limits.window, limits.recover_samples)
        self._ring = [0] * self._size
        self._i = 0
        self._seen = 0
        self._in_window = 0  # misses over the last `window` samples
        self._in_recovery = 0  # misses over the last `recover_samples` samples
        self._clean = 0  # samples since a feedback waited more than recover_wait_s
        self._held = 0  # samples since the loop degraded
        self.degraded = False
        self.episodes = 0
        self.degraded_samples = 0
        self.reason = ""

    def _push(self, misses: int) -> None:
        lim, ring, size, i = self.limits, self._ring, self._size, self._i
        if self._seen >= lim.window:
            self._in_window -= ring[(i - lim.window) % size]
        if self._seen >= lim.recover_samples:
            self._in_recovery -= ring[(i - lim.recover_samples) % size]
        ring[i] = misses
        self._in_window += misses
        self._in_recovery += misses
        self._i = (i + 1) % size
        self._seen += 1

    def step(self, skipped: int, misses: int, waited: float) -> bool:
        """Take one step; True when the state changed (see `degraded`).

        Parameters
        ----------
        skipped : int
            Samples of the drive's clock with no feedback since the previous step (each missed).
        misses : int
            Deadlines this step counts missed: its own (late already, or stale), and the
            previous step's if this feedback arrived before that demand left.
        waited : float
            How long this step's feedback waited before the step started [s].
        """
        lim = self.limits
        for _ in range(min(skipped, self._size)):
            self._push(1)
        self._push(misses)
        n = skipped + 1
        self._clean = 0 if waited > lim.recover_wait_s else self._clean + n
        if not self.degraded:
            if not lim.degrade:
                return False
            if self._in_window > lim.degrade_missed * lim.window:
                self.reason = (
                    f"{self._in_window} of the last {lim.window} samples missed their deadline "
                    f"(limit {100 * lim.degrade_missed:.0f} %)"
                )
            elif waited > lim.degrade_wait_s:
                self.reason = (
                    f"a feedback waited {1e3 * waited:.0f} ms for its step "
                    f"(limit {1e3 * lim.degrade_wait_s:.0f} ms)"
                )
            else:
                return False
            self.degraded = True
            self.episodes += 1
            self._held = 0
            return True
        self._held += n
        self.degraded_samples += n
        if (
            self._held >= lim.recover_samples
            and self._clean >= lim.recover_samples
            and self._in_recovery <= lim.recover_missed * lim.recover_samples
        ):
            self.degraded = False
            return True
        return False

    def describe_recovery(self) -> str:
        """Why the loop recovered (for the log)."""
        lim = self.limits
        return (
            f"{self._in_recovery} of the last {lim.recover_samples} samples missed their deadline "
            f"(limit {100 * lim.recover_missed:.0f} %), none waited over {1e3 * lim.recover_wait_s:.0f} ms"
        )


@dataclass(frozen=True)
class TimingSummary:
    """Loop timing over a window or a whole run (times in seconds).

    Attributes
    ----------
    steps, missed : int
        Control steps, and those whose demand missed its deadline.
    period_mean, period_std : float
        Mean and standard deviation (jitter) of the interval between feedback frames.
    lateness_p50, lateness_p99, lateness_max : float
        Demand send time minus feedback reception time.
    compute_mean : float
        Mean compute time of a step (observers and PIP).
    """

    steps: int
    missed: int
    period_mean: float
    period_std: float
    lateness_p50: float
    lateness_p99: float
    lateness_max: float
    compute_mean: float

    @property
    def missed_fraction(self) -> float:
        """Missed deadlines per step."""
        return self.missed / self.steps if self.steps else 0.0

    def describe(self) -> str:
        """One line for the log."""
        if not self.steps:
            return "no steps"
        return (
            f"{self.steps} steps, period {1e3 * self.period_mean:.3f} ms +/- {1e3 * self.period_std:.3f}, "
            f"lateness p50 {1e3 * self.lateness_p50:.2f} ms p99 {1e3 * self.lateness_p99:.2f} ms "
            f"max {1e3 * self.lateness_max:.2f} ms, compute {1e6 * self.compute_mean:.0f} us, "
            f"{self.missed} missed deadline(s) ({100 * self.missed_fraction:.2f} %)"
        )


class LoopTiming:
    """Timing statistics of one loop: a lateness histogram and running sums (constant memory).

    Parameters
    ----------
    period_s : float
        The control period: the deadline of a demand after its feedback [s].
    """

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.hist = [0] * LATENESS_BINS
        self.steps = self.missed = 0
        self._n_period = 0
        self._sum_p = self._sum_p2 = self._sum_c = 0.0
        self._max = 0.0

    def add(self, period: float | None, lateness: float, compute: float, missed: bool) -> None:
        """Count one step [s]."""
        self.steps += 1
        self.missed += missed
        b = int(lateness / LATENESS_BIN_S) if lateness > 0 else 0
        self.hist[min(b, LATENESS_BINS - 1)] += 1
        self._max = max(self._max, lateness)
        self._sum_c += compute
        if period is not None:
            self._n_period += 1
            self._sum_p += period
            self._sum_p2 += period * period

    def late_again(self) -> None:
        """The previous step's demand left after the next feedback arrived: count it missed."""
        self.missed += 1

    def _quantile(self, q: float) -> float:
        target = q * self.steps
        seen = 0
        for b, n in enumerate(self.hist):
            seen += n
            if seen >= target and n:
                return min((b + 1) * LATENESS_BIN_S, self._max)  # the bin's upper edge
        return 0.0

    def summary(self) -> TimingSummary:
        """The figures so far."""
        n = self._n_period
        mean = self._sum_p / n if n else 0.0
        var = max(0.0, self._sum_p2 / n - mean * mean) if n else 0.0
        return TimingSummary(
            self.steps,
            self.missed,
            mean,
            math.sqrt(var),
            self._quantile(0.5),
            self._quantile(0.99),
            self._max,
            self._sum_c / self.steps if self.steps else 0.0,
        )
