"""Synthetic test estimates for the health tests (actuator.health): seeded Gaussians around known values.

Estimates here are drawn directly from Gaussians around known values: the simulator's own
calibration is checked in tests/actuator/identification/test_analysis.py, and bench/health.py
runs the whole chain.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from actuator.health import Baseline, TestEstimate
from actuator.model.params import PARAMETER_NAMES, REFERENCE

DAY = 86400.0
T0 = 1.8e9  # an epoch time in 2027 [s]
NOMINAL = REFERENCE.as_dict()
# Relative std of one test, about the reference actuator's (bench/estimation.py).
REL_STD = {"R": 0.0005, "L": 0.0012, "D": 0.0035, "J": 0.002, "Kt": 0.0007, "Ke": 0.0007}


def _estimate(
    i: int,
    factors: Mapping[str, float],
    rng: np.random.Generator,
    rel_std: Mapping[str, float] = REL_STD,
) -> TestEstimate:
    """Test number ``i`` (one a day): nominal x factors, Gaussian noise of ``rel_std``.

    Kt and Ke share one draw: they are one estimate under the Kt = Ke closure.
    """
    k = rng.standard_normal()
    values = {}
    for p in PARAMETER_NAMES:
        e = k if p in ("Kt", "Ke") else rng.standard_normal()
        values[p] = NOMINAL[p] * factors.get(p, 1.0) * (1.0 + rel_std[p] * e)
    std = {p: NOMINAL[p] * rel_std[p] for p in PARAMETER_NAMES}
    return TestEstimate(f"t{i:03d}", T0 + i * DAY, values, std)


def _series(
    n: int,
    fault: Callable[[int], Mapping[str, float]],
    rng: np.random.Generator,
    rel_std: Mapping[str, float] = REL_STD,
) -> list[TestEstimate]:
    return [_estimate(i, fault(i), rng, rel_std) for i in range(n)]


def _healthy(_: int) -> dict[str, float]:
    return {}


# A 3-4-5 triangle: baseline spread 3 % from one test, a later test's std 4 % -> u = 5 %.
TRIANGLE = Baseline(
    parameters=dict(NOMINAL),
    std={p: 0.03 * v for p, v in NOMINAL.items()},
    n=1,
    since=T0,
    test_ids=["base"],
)


def _test_at(i: int, change_pct: Mapping[str, float], std_rel: float = 0.04) -> TestEstimate:
    return TestEstimate(
        f"x{i}",
        T0 + i * DAY,
        {p: v * (1.0 + change_pct.get(p, 0.0) / 100.0) for p, v in NOMINAL.items()},
        {p: std_rel * v for p, v in NOMINAL.items()},
    )
