"""Comparison with like units: the distribution of a model's referred parameters over its units.

Actuators of one model (type) are built to one drawing, so their parameters at 20 C scatter by the
manufacturing spread (a few %). A unit far from its siblings is suspect even when its own history
is flat: its baseline may be young, or may have been taken after it was already worn.

* **Distribution** (`distribution`): per parameter, the median over the units and a robust scale,
  the Qn estimator of Rousseeuw & Croux (1993): ``2.2219`` times the first quartile of the
  pairwise distances ``|x_i - x_j|``, a consistent estimate of the std for a normal spread that one
  or two bad units (up to half of them) do not inflate. Qn is preferred to the MAD because it is
  far less noisy for the 10-50 units of a model (its relative error at 20 units is 20 % against
  the MAD's 30 %), so the threshold need not be wide to keep healthy units unflagged. Without its
  small-sample correction it is ~19 % large at 20 units: small fleets flag less, never more.
  Above `QN_MAX_UNITS` units (where the pairs cost too much) the MAD scale ``1.4826 MAD`` is used.
* **Outlier** (`robust_z`, `OUTLIER_Z`): a unit whose robust z-score
  ``z = (x - median) / scale`` exceeds ``OUTLIER_Z`` = 5 in magnitude for any parameter is an
  outlier of its model. Why 5: by Monte Carlo over normal fleets, a healthy fleet of 20 units
  with six parameters (five independent) has a unit flagged once in 380 fleets (3.5, the usual
  threshold of the modified z-score, flags one in 24); at 10 units once in 120. A unit 40 % off in
  D in a fleet with a 3 % spread is about 13 scale units away. The scale is floored at
  `MIN_SCALE_REL` of the median so that a fleet of near-identical units does not flag a unit for
  the scatter of its own tests.
* **Fleet baseline** (`fleet_baseline`): for a new unit, until its own baseline forms, the model's
  median with the between-unit scale as its spread (one "test" of the fleet, ``n = 1``), so that a
  unit that arrives worn is judged from its first test.

Nothing is flagged with fewer than `MIN_UNITS` units with a value.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from actuator.health.detection import Baseline
from actuator.model.params import PARAMETER_NAMES

__all__ = [
    "MIN_SCALE_REL",
    "MIN_UNITS",
    "OUTLIER_Z",
    "ParameterDistribution",
    "distribution",
    "fleet_baseline",
    "outliers",
    "robust_scale",
    "robust_z",
    "unit_value",
]

OUTLIER_Z = 5.0
"""|robust z| above which a unit is an outlier of its model, in robust scale units."""

MIN_UNITS = 5
"""Fewest units of a model with a value for a distribution that flags outliers."""

MIN_SCALE_REL = 0.005
"""Floor of the robust scale, relative to the median (0.5 %)."""

MAD_TO_STD = 1.4826
"""Normal-consistency factor of the median absolute deviation."""

QN_FACTOR = 2.2219
"""Normal-consistency factor of the Qn scale (Rousseeuw & Croux 1993)."""

QN_MAX_UNITS = 2000
"""Largest number of units for which the Qn scale is computed (n^2 / 2 pairs)."""


def robust_scale(x: np.ndarray) -> float:
    """Qn scale of a sample (MAD scale above `QN_MAX_UNITS` values) [the sample's unit].

    Examples
    --------
    >>> round(robust_scale(np.array([0.97, 0.99, 1.0, 1.01, 1.03])), 5)
    0.04444
    """
    n = x.size
    if n < 2:
        return 0.0
    if n > QN_MAX_UNITS:
        return MAD_TO_STD * float(np.median(np.abs(x - np.median(x))))
    i, j = np.triu_indices(n, 1)
    h = n // 2 + 1
    k = h * (h - 1) // 2
    return QN_FACTOR * float(np.partition(np.abs(x[i] - x[j]), k - 1)[k - 1])


@dataclass(frozen=True)
class ParameterDistribution:
    """One referred parameter over the units of a model.

    Attributes
    ----------
    n : int
        Units with a value.
    median, scale : float
        Median and robust scale ``max(Qn, MIN_SCALE_REL * median)`` [SI] (`robust_scale`).
    q25, q75, low, high : float
        Quartiles and extremes [SI].
    """

    n: int
    median: float
    scale: float
    q25: float
    q75: float
    low: float
    high: float

    def z(self, value: float) -> float:
        """Robust z-score of a value."""
        return (value - self.median) / self.scale

    def to_json(self) -> dict[str, Any]:
        """A JSON-friendly dict of the fields."""
        return {
            "n": self.n,
            "median": self.median,
            "scale": self.scale,
            "q25": self.q25,
            "q75": self.q75,
            "min": self.low,
            "max": self.high,
        }


def unit_value(tests: Sequence[Mapping[str, float]], last: int = 5) -> dict[str, float]:
    """What a unit contributes to its model's distribution: the median of its last tests.

    Parameters
    ----------
    tests : sequence of mapping
        The unit's accepted tests' referred parameters ``{R, L, D, J, Kt, Ke}`` (or the subset a
        test has), oldest first.
    last : int
        How many of the newest tests that have a parameter to use (the median of a few resists
        one wild test).

    Returns
    -------
    dict
        Per parameter the median [SI]; empty without tests.
    """
    recent = [t for t in tests if t][-last:]
    if not recent:
        return {}
    # per parameter, over the tests that have it (a current-driven test has no R, L, Ke)
    out: dict[str, float] = {}
    for p in PARAMETER_NAMES:
        having = [t[p] for t in tests if t and p in t][-last:]
        if having:
            out[p] = float(np.median(having))
    return out


def distribution(values: Sequence[Mapping[str, float]]) -> dict[str, ParameterDistribution]:
    """Per parameter, the distribution over the units' values (`unit_value`).

    Examples
    --------
    >>> d = distribution([{"R": r} for r in (0.98, 1.0, 1.01, 1.02, 0.99)])
    >>> d["R"].median, round(d["R"].scale, 4)
    (1.0, 0.0222)
    """
    out: dict[str, ParameterDistribution] = {}
    for p in PARAMETER_NAMES:
        x = np.array([float(v[p]) for v in values if p in v])
        if x.size == 0:
            continue
        med = float(np.median(x))
        scale = max(robust_scale(x), MIN_SCALE_REL * abs(med), np.finfo(float).tiny)
        q25, q75 = (float(q) for q in np.percentile(x, [25, 75]))
        out[p] = ParameterDistribution(int(x.size), med, scale, q25, q75, float(x.min()), float(x.max()))
    return out


def robust_z(value: Mapping[str, float], dist: Mapping[str, ParameterDistribution]) -> dict[str, float]:
    """Per parameter, the robust z-score of a unit's value within its model's distribution."""
    return {p: dist[p].z(float(v)) for p, v in value.items() if p in dist}


def outliers(
    value: Mapping[str, float], dist: Mapping[str, ParameterDistribution], threshold: float = OUTLIER_Z
) -> list[str]:
    """The parameters for which a unit is an outlier of its model (none below `MIN_UNITS`)."""
    return [p for p, z in robust_z(value, dist).items() if dist[p].n >= MIN_UNITS and abs(z) > threshold]


def fleet_baseline(dist: Mapping[str, ParameterDistribution], since: float | None = None) -> Baseline | None:
    """The model's baseline for a unit whose own has not formed: the median, the between-unit scale.

    Returns None unless all six parameters have `MIN_UNITS` units.
    """
    if any(p not in dist or dist[p].n < MIN_UNITS for p in PARAMETER_NAMES):
        return None
    return Baseline(
        parameters={p: dist[p].median for p in PARAMETER_NAMES},
        std={p: dist[p].scale for p in PARAMETER_NAMES},
        n=1,
        since=since,
        test_ids=[],
    )
