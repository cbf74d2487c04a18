"""Hysteresis of alarms (ISA-18.2 deadband and off-delay): when an open alarm may clear or soften.

The health assessment gives each test a level per parameter (`actuator.health`); an alarm follows
the level of its cause's parameters. Left at that, a parameter hovering on its threshold flaps:
raised, cleared, raised again at every other test. So an alarm rises at once but comes down only
when its condition has returned past a *recovery margin*, in every one of the last
``clear_tests`` accepted tests (every one of the baseline period's, if it has fewer):

* an open alarm clears when each parameter of its cause is at ``ok`` and its change is inside
  ``(1 - margin)`` times its watch threshold, in each of those tests;
* an alarm at severity ``alarm`` drops to ``watch`` when no parameter of its cause is at
  ``alarm`` and each change is inside ``(1 - margin)`` times its alarm threshold, in each of
  those tests.

With the defaults (margin 0.2, three tests) friction (watch 10 %, alarm 20 %) must be back under
8 % for three tests in a row to clear. A worsening is never delayed. Pure functions on
`actuator.health` points: no I/O. The closed-loop tests' alarms (`backend.services.loop_trend`) use the same
rule on their own points (`actuator.health.LoopPoint`, `actuator.health.LoopThresholds`): anything
with the shape of `Judged` and `Limits` will do.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

__all__ = ["Hysteresis", "Judged", "Limits"]


class Level(Protocol):
    """One parameter of one test: its level and its change against the baseline [%]."""

    @property
    def level(self) -> str: ...
    @property
    def change_pct(self) -> float: ...


class Judged(Protocol):
    """One assessed test (`actuator.health.PointHealth`, `actuator.health.LoopPoint`)."""

    @property
    def in_baseline(self) -> bool: ...
    @property
    def parameters(self) -> Mapping[str, Level]: ...


class Limits(Protocol):
    """Watch and alarm thresholds per parameter [%] (`actuator.health.Thresholds`, ...)."""

    @property
    def watch_pct(self) -> Mapping[str, float]: ...
    @property
    def alarm_pct(self) -> Mapping[str, float]: ...


@dataclass(frozen=True)
class Hysteresis:
    """What an open alarm may do, given the actuator's most recent assessed tests.

    Parameters
    ----------
    points : sequence of Judged (PointHealth, LoopPoint)
        The actuator's assessed tests in time order (baseline members are ignored); per
        parameter, only the last ``clear_tests`` that measured it matter.
    thresholds : Limits (Thresholds, LoopThresholds)
        The thresholds the points were assessed against [%].
    margin : float
        Recovery margin, a fraction of the threshold in [0, 1) [-].
    clear_tests : int
        Consecutive accepted tests that must be past the margin [tests]; they are counted in the
        points given (the upload path gives the trend window, at least 3 tests).
    """

    points: Sequence[Judged]
    thresholds: Limits
    margin: float = 0.2
    clear_tests: int = 3

    def __post_init__(self) -> None:
        if not 0.0 <= self.margin < 1.0:
            raise ValueError(f"the recovery margin must be in [0, 1), got {self.margin}")
        if self.clear_tests < 1:
            raise ValueError(f"clear_tests must be at least 1, got {self.clear_tests}")
        assessed = [p for p in self.points if not p.in_baseline and p.parameters]
        object.__setattr__(self, "points", tuple(assessed))

    def hold(self, parameters: Iterable[str], severity: str) -> str | None:
        """The severity an open alarm keeps, or None when it has recovered and may clear.

        Parameters
        ----------
        parameters : iterable of str
            The parameters of the alarm's cause (`actuator.health.FAULT_FAMILIES`).
        severity : str
            The alarm's severity now, ``watch`` or ``alarm``.

        Returns
        -------
        str or None
            ``alarm`` while it may not soften, ``watch`` while it may not clear, None once it
            has recovered. When the baseline period has fewer than ``clear_tests`` assessed
            tests, all of them must be past the margin: the period shows no condition at all
            (a re-analysis or new thresholds found that it never was).
        """
        params = tuple(parameters)
        if severity == "alarm" and not self._back_inside(params, self.thresholds.alarm_pct, ("ok", "watch")):
            return "alarm"
        if not self._back_inside(params, self.thresholds.watch_pct, ("ok",)):
            return "watch"
        return None

    def _back_inside(
        self, params: Sequence[str], limits: Mapping[str, float], levels: tuple[str, ...]
    ) -> bool:
        """Every recent test has every parameter at one of ``levels`` and inside the margin."""
        keep = 1.0 - self.margin
        return all(
            ph.level in levels and abs(ph.change_pct) <= keep * limits[p]
            for p in params
            for ph in self._measured(p)
        )

    def _measured(self, p: str) -> list[Level]:
        """The last ``clear_tests`` levels of ``p`` from tests that measured it: a copy carried
        through a test without it (a current-driven test has no R: role ``carried``) is no new
        evidence."""
        seen = (point.parameters.get(p) for point in self.points)
        own = [ph for ph in seen if ph is not None and getattr(ph, "role", "test") != "carried"]
        return own[-self.clear_tests :]
