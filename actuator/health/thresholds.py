"""Health thresholds: the watch and alarm levels per parameter, the detector settings, and
the statuses and fault families they lead to.

Parameters are the six symbols of `actuator.model.params.PARAMETER_NAMES` in SI units; changes are in
percent of the baseline value; times are epoch seconds [s].
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

from contract.limits import PCT_MAX, SETTING_RANGES
from contract.vocabulary import FAULT_DESCRIPTIONS, FAULT_FAMILIES, LEVELS, PARAMETER_NAMES, STATUSES

__all__ = [
    "DEFAULT_ALARM_PCT",
    "DEFAULT_WATCH_PCT",
    "FAULT_DESCRIPTIONS",
    "FAULT_FAMILIES",
    "LEVELS",
    "PCT_MAX",
    "SETTING_RANGES",
    "STATUSES",
    "Thresholds",
]


# Winding parameters and the magnet constants are held to tighter limits than the mechanical
# ones: the paper's winding fault is +20 % L with +13 % R, and a few % of lost flux already costs
# torque margin, while friction and load vary more in service.
DEFAULT_WATCH_PCT: dict[str, float] = {"R": 5.0, "L": 5.0, "D": 10.0, "J": 10.0, "Kt": 3.0, "Ke": 3.0}
"""Default watch thresholds: |change| against baseline [%]."""

DEFAULT_ALARM_PCT: dict[str, float] = {"R": 10.0, "L": 10.0, "D": 20.0, "J": 20.0, "Kt": 6.0, "Ke": 6.0}
"""Default alarm thresholds: |change| against baseline [%]."""


_SCALARS = ("n_baseline", "cusum_k", "cusum_h", "trend_window", "trend_min_tests", "trend_confidence")


def _check_parameter_map(name: str, values: Mapping[str, Any]) -> None:
    unknown = sorted(set(values) - set(PARAMETER_NAMES))
    if unknown:
        raise ValueError(f"{name}: unknown parameter(s) {unknown}; known: {', '.join(PARAMETER_NAMES)}")


@dataclass(frozen=True)
class Thresholds:
    """Thresholds of the health assessment and the settings of its statistics.

    Parameters
    ----------
    watch_pct, alarm_pct : dict of str to float
        Per parameter, the |change| against baseline that is worth a watch / an alarm [%];
        ``0 < watch < alarm``. Missing symbols take the defaults.
    n_baseline : int
        Accepted tests that form the default baseline.
    cusum_k : float
        Reference value of the CUSUMs: half the excess over a threshold, in units of the combined
        uncertainty, that they are tuned to detect fastest [-].
    cusum_h : float
        Decision interval of the CUSUMs, same units [-].
    trend_window : int
        Most recent tests used for the time-to-alarm projection.
    trend_min_tests : int
        Fewest tests for a projection (at least 3).
    trend_confidence : float
        Confidence of the projection interval; a projection is made only when the trend is
        significant at this level [-].

    Raises
    ------
    ValueError
        On an unknown parameter, a non-positive threshold, watch not below alarm, or a setting
        out of its range; the message names the field.
    """

    watch_pct: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_WATCH_PCT))
    alarm_pct: dict[str, float] = field(default_factory=lambda: dict(DEFAULT_ALARM_PCT))
    n_baseline: int = 5
    cusum_k: float = 0.5
    cusum_h: float = 5.0
    trend_window: int = 30
    trend_min_tests: int = 4
    trend_confidence: float = 0.99

    def __post_init__(self) -> None:
        for name in ("watch_pct", "alarm_pct"):
            values = getattr(self, name)
            _check_parameter_map(name, values)
            defaults = DEFAULT_WATCH_PCT if name == "watch_pct" else DEFAULT_ALARM_PCT
            full = {p: float(values.get(p, defaults[p])) for p in PARAMETER_NAMES}
            for p, v in full.items():
                if not (math.isfinite(v) and 0 < v <= PCT_MAX):
                    raise ValueError(f"{name}.{p} must be a number of percent in (0, {PCT_MAX:g}], got {v}")
            object.__setattr__(self, name, full)
        for p in PARAMETER_NAMES:
            if self.watch_pct[p] >= self.alarm_pct[p]:
                raise ValueError(
                    f"{p}: the watch threshold ({self.watch_pct[p]:g} %) must be below the alarm "
                    f"threshold ({self.alarm_pct[p]:g} %)"
                )
        self._check_scalars()

    def _check_scalars(self) -> None:
        for name, (low, high, low_allowed) in SETTING_RANGES.items():
            v = getattr(self, name)
            integer = isinstance(low, int)
            ok = (
                (_is_int(v) if integer else _finite(v))
                and (low <= v if low_allowed else low < v)
                and v <= high
            )
            if ok and name == "trend_min_tests":
                ok = v <= self.trend_window
            if not ok:
                kind = "an integer" if integer else "a number"
                what = f"{kind} in {'[' if low_allowed else '('}{low:g}, {high:g}]"
                if name == "trend_min_tests":
                    what += " and at most trend_window"
                raise ValueError(f"{name} must be {what}, got {v!r}")

    def merged(self, *overrides: Mapping[str, Any] | None) -> Thresholds:
        """These thresholds with partial overrides applied in order (e.g. fleet, then actuator).

        Parameters
        ----------
        *overrides : mapping or None
            Partial dicts in the shape of `to_json`, e.g.
            ``{"watch_pct": {"D": 15.0}, "alarm_pct": {"D": 30.0}, "cusum_h": 6.0}``. A
            per-parameter dict replaces only the symbols it names. None is skipped.

        Returns
        -------
        Thresholds
            A new, validated object.

        Raises
        ------
        ValueError
            On an unknown key or parameter, or values that do not validate.
        """
        current = self
        for override in overrides:
            if override is None:
                continue
            if not isinstance(override, Mapping):
                raise ValueError(f"a thresholds override must be a mapping, got {type(override).__name__}")
            current = current._merge_one(override)
        return current

    def _merge_one(self, override: Mapping[str, Any]) -> Thresholds:
        known = {f.name for f in fields(self)}
        unknown = sorted(set(override) - known)
        if unknown:
            raise ValueError(f"unknown threshold setting(s) {unknown}; known: {', '.join(sorted(known))}")
        changes: dict[str, Any] = {}
        for name, value in override.items():
            if name in ("watch_pct", "alarm_pct"):
                if not isinstance(value, Mapping):
                    raise ValueError(f"{name} must be a mapping of parameter symbol to percent")
                _check_parameter_map(name, value)
                changes[name] = {**getattr(self, name), **{p: _number(name, p, v) for p, v in value.items()}}
            else:
                changes[name] = value
        return replace(self, **changes)

    def to_json(self) -> dict[str, Any]:
        """The thresholds as a JSON-friendly dict (the shape `merged` and `from_json` read)."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: Mapping[str, Any] | None) -> Thresholds:
        """Thresholds from a (partial) dict: the defaults merged with ``data``."""
        return cls().merged(data)


def _is_int(v: object) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _finite(v: object) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _number(name: str, symbol: str, v: object) -> float:
    if not _finite(v):
        raise ValueError(f"{name}.{symbol} must be a number of percent, got {v!r}")
    assert isinstance(v, int | float)
    return float(v)
