"""Health of the four load parameters of the closed-loop identification: baseline, CUSUM, levels.

The closed-loop tests (``ema.loop/1``, `actuator.identification.closed_loop`) give, per test,
``mass_kg``, ``viscous_Ns_per_m``, ``coulomb_N`` and ``offset_N`` with their std. This module
judges their series the way `actuator.health.assessment` judges the six parameters, with the same
statistics:

* **Baseline**: the first ``n_baseline`` (5) accepted tests; mean, and spread
  ``max(sample std, RMS of the reported std)`` (`actuator.health.assessment.form_baseline`'s rule).
* **Change** of each later test in % of a scale, and its uncertainty ``u`` in the same %:
  ``u = sqrt(sigma^2 + spread^2 / n) / scale`` with ``sigma = max(test std, spread)``.
* **Levels**: one-sided CUSUMs (`actuator.health.assessment.cusum_update`, ``k = 0.5``,
  ``h = 5``) on the exceedance of the watch and alarm thresholds, both directions; ``alarm``
  while an alarm detector signals, else ``watch``, else ``ok``.

Which parameters are health-relevant
------------------------------------
* **viscous_Ns_per_m** and **coulomb_N** (friction): yes, the wear and lubrication of the screw
  and the gearbox (the same family as D of the six parameters). Coulomb friction can be near zero
  on a healthy axis (the reference actuator has none), so its change is in % of the *friction
  force at a reference speed*, ``max(|Fc_baseline|, Fv_baseline * v_ref)`` with ``v_ref`` =
  10 mm/s, not of its own near-zero mean (the offset's change is reported on the same scale).
* **mass_kg**: yes. It is ``J r^2`` as the loop sees it, and because ``force_per_unit`` is the
  nameplate ``Kt r``, a loss of torque constant (``Kt`` falling, e.g. demagnetisation) shows as a
  rise of the mass by the same ratio: a mass change means the inertia or the motor changed.
* **offset_N**: no. It is a constant force on the axis (gravity on an inclined axis, cable drag,
  the load's own force), position- and load-dependent (on the EMPS rig it differs by 9 % between
  the two halves of one record): tracked and trended, never alarmed.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from actuator.health.cusum import cusum_update

__all__ = [
    "LOOP_FAULT_FAMILIES",
    "LOOP_MONITORED",
    "LOOP_PARAMETERS",
    "LoopBaseline",
    "LoopLevel",
    "LoopPoint",
    "LoopThresholds",
    "assess_loop_series",
    "form_loop_baseline",
]

LOOP_PARAMETERS: tuple[str, ...] = ("mass_kg", "viscous_Ns_per_m", "coulomb_N", "offset_N")
LOOP_MONITORED: tuple[str, ...] = ("mass_kg", "viscous_Ns_per_m", "coulomb_N")
"""The health-relevant ones (see the module docstring); ``offset_N`` is trended only."""
LOOP_FAULT_FAMILIES: dict[str, tuple[str, ...]] = {
    "loop_friction": ("viscous_Ns_per_m", "coulomb_N"),
    "loop_mass": ("mass_kg",),
}
"""The loop alarms' causes and the parameters each stands for (an alarm clears when all recover)."""

_DIRECTIONS = (("up", 1.0), ("down", -1.0))
_LEVEL_RANK = {"ok": 0, "watch": 1, "alarm": 2}


@dataclass(frozen=True)
class LoopThresholds:
    """Thresholds of the load parameters' health [% of their scale] and the CUSUM settings.

    Parameters
    ----------
    watch_pct, alarm_pct : dict
        Per monitored parameter, the |change| worth a watch / an alarm [%]; ``0 < watch < alarm``.
    n_baseline : int
        Accepted tests that form the baseline.
    cusum_k, cusum_h : float
        Reference value and decision interval of the CUSUMs [units of u].
    v_ref_m_s : float
        Reference speed of the Coulomb friction's scale [m/s].
    """

    watch_pct: dict[str, float] = field(
        default_factory=lambda: {"mass_kg": 10.0, "viscous_Ns_per_m": 10.0, "coulomb_N": 10.0}
    )
    alarm_pct: dict[str, float] = field(
        default_factory=lambda: {"mass_kg": 20.0, "viscous_Ns_per_m": 20.0, "coulomb_N": 20.0}
    )
    n_baseline: int = 5
    cusum_k: float = 0.5
    cusum_h: float = 5.0
    v_ref_m_s: float = 0.01

    def __post_init__(self) -> None:
        for p in LOOP_MONITORED:
            w, a = self.watch_pct.get(p), self.alarm_pct.get(p)
            if w is None or a is None or not (math.isfinite(w) and math.isfinite(a) and 0 < w < a):
                raise ValueError(f"{p}: need 0 < watch_pct < alarm_pct, got {w} and {a}")
        if self.n_baseline < 1:
            raise ValueError(f"n_baseline must be at least 1, got {self.n_baseline}")


@dataclass(frozen=True)
class LoopBaseline:
    """Mean and spread of the baseline tests [SI], and how many."""

    parameters: dict[str, float]
    std: dict[str, float]
    n: int

    def scale(self, p: str, v_ref_m_s: float) -> float:
        """What a change of ``p`` is a percentage of [SI]."""
        if p in ("coulomb_N", "offset_N"):  # may be near zero: in % of the friction at v_ref
            return max(abs(self.parameters[p]), abs(self.parameters["viscous_Ns_per_m"]) * v_ref_m_s)
        return abs(self.parameters[p])

    def to_json(self) -> dict[str, Any]:
        return {"parameters": self.parameters, "std": self.std, "n": self.n}


@dataclass(frozen=True)
class LoopLevel:
    """One monitored parameter of one test: its level and its change [% of its scale]."""

    level: str
    change_pct: float


@dataclass(frozen=True)
class LoopPoint:
    """One test against the baseline: per parameter change [%], u [%], z, CUSUMs and level.

    ``level`` is the worst level of the monitored parameters (``offset_N`` has no level);
    ``None`` fields while the baseline is forming (``in_baseline`` True).
    """

    in_baseline: bool
    change_pct: dict[str, float] = field(default_factory=dict)
    u_pct: dict[str, float] = field(default_factory=dict)
    z: dict[str, float] = field(default_factory=dict)
    levels: dict[str, str] = field(default_factory=dict)
    cusum: dict[str, dict[str, float]] = field(default_factory=dict)

    @property
    def parameters(self) -> dict[str, LoopLevel]:
        """Per monitored parameter its level and change, the shape of `PointHealth.parameters`
        (what the alarms' hysteresis reads); empty in the baseline."""
        return {p: LoopLevel(v, self.change_pct[p]) for p, v in self.levels.items()}

    @property
    def level(self) -> str:
        """The worst level of the monitored parameters (``ok`` in the baseline)."""
        return max(self.levels.values(), key=_LEVEL_RANK.__getitem__, default="ok")

    def to_json(self) -> dict[str, Any]:
        return {
            "in_baseline": self.in_baseline,
            "level": self.level,
            "levels": self.levels,
            "change_pct": self.change_pct,
            "u_pct": self.u_pct,
            "z": self.z,
        }


def form_loop_baseline(
    estimates: Sequence[Mapping[str, float]], stds: Sequence[Mapping[str, float]]
) -> LoopBaseline:
    """The baseline of the first accepted tests: mean, ``max(sample std, RMS reported std)``."""
    if not estimates or len(estimates) != len(stds):
        raise ValueError("a baseline needs at least one test, with one std dict per estimate")
    values = np.array([[float(e[p]) for p in LOOP_PARAMETERS] for e in estimates])
    reported = np.array([[float(s[p]) for p in LOOP_PARAMETERS] for s in stds])
    rms = np.sqrt(np.mean(reported**2, axis=0))
    spread = np.maximum(np.std(values, axis=0, ddof=1), rms) if len(values) > 1 else rms
    return LoopBaseline(
        dict(zip(LOOP_PARAMETERS, values.mean(axis=0).tolist(), strict=True)),
        dict(zip(LOOP_PARAMETERS, spread.tolist(), strict=True)),
        len(values),
    )


def _point(
    est: Mapping[str, float],
    std: Mapping[str, float],
    b: LoopBaseline,
    previous: Mapping[str, dict[str, float]],
    t: LoopThresholds,
) -> LoopPoint:
    change, u, z, levels, cusum = {}, {}, {}, {}, {}
    for p in LOOP_PARAMETERS:
        scale = max(b.scale(p, t.v_ref_m_s), 1e-300)
        spread = b.std[p]
        # one test scatters by its own std or by the baseline spread, whichever is larger
        sigma = max(float(std[p]), spread)
        u[p] = max(100.0 * math.sqrt(sigma**2 + spread**2 / b.n) / scale, 1e-12)
        change[p] = 100.0 * (float(est[p]) - b.parameters[p]) / scale
        z[p] = change[p] / u[p]
        if p not in LOOP_MONITORED:
            continue
        stats = {}
        for direction, sign in _DIRECTIONS:
            for level, limits in (("watch", t.watch_pct), ("alarm", t.alarm_pct)):
                name = f"{direction}_{level}"
                x = (sign * change[p] - limits[p]) / u[p]
                stats[name] = cusum_update(previous.get(p, {}).get(name, 0.0), x, t.cusum_k, t.cusum_h)
        cusum[p] = stats
        if max(stats["up_alarm"], stats["down_alarm"]) >= t.cusum_h:
            levels[p] = "alarm"
        elif max(stats["up_watch"], stats["down_watch"]) >= t.cusum_h:
            levels[p] = "watch"
        else:
            levels[p] = "ok"
    return LoopPoint(False, change, u, z, levels, cusum)


def assess_loop_series(
    estimates: Sequence[Mapping[str, float]],
    stds: Sequence[Mapping[str, float]],
    thresholds: LoopThresholds | None = None,
) -> tuple[LoopBaseline | None, list[LoopPoint]]:
    """Judge a series of accepted tests in time order.

    Parameters
    ----------
    estimates, stds : sequence of mapping
        The accepted tests' four parameters and their std [SI], oldest first.
    thresholds : LoopThresholds, optional

    Returns
    -------
    baseline : LoopBaseline or None
        None while fewer than ``n_baseline`` tests exist.
    points : list of LoopPoint
        One per test; the baseline's own tests are ``in_baseline``.
    """
    t = thresholds or LoopThresholds()
    n = t.n_baseline
    if len(estimates) < n:
        return None, [LoopPoint(True) for _ in estimates]
    baseline = form_loop_baseline(estimates[:n], stds[:n])
    points = [LoopPoint(True) for _ in range(n)]
    previous: dict[str, dict[str, float]] = {}
    for est, std in zip(estimates[n:], stds[n:], strict=True):
        point = _point(est, std, baseline, previous, t)
        previous = point.cusum
        points.append(point)
    return baseline, points
