"""Prognostics: when each parameter's trend reaches its alarm threshold.

* **Prognostics** (`project_time_to_alarm`): a weighted straight line through the % change of the
  last tests, extrapolated to the alarm threshold, with a Fieller confidence interval for the
  crossing time. Every parameter gets a `Forecast`: that time with its interval, or the reason
  there is none (no baseline yet, too few tests, already at alarm, improving, or a trend not
  significant after n tests), so that a worsening parameter always has an answer.

Why the window is 30 tests
--------------------------
The slope of a line through n equally spaced tests has a t statistic that grows as n^1.5. With
the earlier window of 10 tests, a drift of a third of the tests' scatter per test (friction
+0.3 %/day against a scatter of 0.4 %, tested twice a day) sat on the 99 % critical value: the
projection appeared and vanished from one test to the next, and was absent for half of them.
Over 30 tests the same drift is significant at every test
(``tests/actuator/health/test_health_forecast.py``), and the line still follows a trend that changes
within a month of daily tests.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from actuator.health.detection import Baseline, PointHealth
from actuator.health.thresholds import Thresholds

__all__ = ["FORECAST_STATES", "Forecast", "Projection", "forecast_parameter", "project_time_to_alarm"]


@dataclass(frozen=True)
class Projection:
    """When one parameter's trend reaches its alarm threshold.

    The status follows a little later: the alarm detector needs the change to be past the
    threshold by enough to be sure (see the detector design above).

    Attributes
    ----------
    parameter : str
    seconds : float
        Projected time from the last test to the alarm threshold [s] (0 when the fitted line has
        already crossed it).
    low_s, high_s : float
        Confidence interval of ``seconds`` [s] (at ``confidence``; clipped at 0).
    slope_pct_per_s : float
        Fitted rate of change [%/s].
    slope_std_pct_per_s : float
        Its standard error [%/s].
    threshold_pct : float
        The signed threshold the line is heading for [%].
    confidence : float
    n_tests : int
        Tests in the fit.
    """

    parameter: str
    seconds: float
    low_s: float
    high_s: float
    slope_pct_per_s: float
    slope_std_pct_per_s: float
    threshold_pct: float
    confidence: float
    n_tests: int


FORECAST_STATES: tuple[str, ...] = (
    "estimate",
    "alarm",
    "not_significant",
    "improving",
    "too_few_tests",
    "no_baseline",
)
"""`Forecast.state` values: an estimate, or why there is none."""


@dataclass(frozen=True)
class Forecast:
    """When a parameter reaches its alarm threshold, or why that cannot be said yet.

    Attributes
    ----------
    state : str
        One of `FORECAST_STATES`: ``estimate`` (``projection`` is set), ``alarm`` (the parameter is
        at alarm already), ``not_significant`` (the trend's slope is not significant at the
        projection's confidence), ``improving`` (the change is significantly heading back to
        zero), ``too_few_tests`` (fewer assessed tests than ``trend_min_tests``) or
        ``no_baseline``.
    parameter : str or None
        The parameter (None for ``no_baseline`` at the actuator level).
    reason : str
        The state in plain words, e.g. ``"trend not significant after 12 tests"``.
    n_tests : int
        Assessed tests in the trend window.
    projection : Projection or None
        The time to alarm with its interval (state ``estimate`` only).
    slope_pct_per_s, slope_std_pct_per_s : float or None
        The fitted rate of change and its standard error [%/s], whenever a line was fitted.
    change_pct : float or None
        The parameter's change at the last test [%].
    """

    state: str
    parameter: str | None
    reason: str
    n_tests: int = 0
    projection: Projection | None = None
    slope_pct_per_s: float | None = None
    slope_std_pct_per_s: float | None = None
    change_pct: float | None = None

    @classmethod
    def none(cls, state: str, reason: str, parameter: str | None = None, n_tests: int = 0) -> Forecast:
        """A forecast without a line (no baseline, too few tests)."""
        return cls(state, parameter, reason, n_tests)

    def to_json(self) -> dict[str, Any]:
        """JSON-friendly: the state, the reason, the slope per day and, for an estimate, the
        time to alarm with its interval [s]."""
        pr = self.projection

        def per_day(v: float | None) -> float | None:
            return None if v is None else v * 86400.0

        return {
            "state": self.state,
            "parameter": self.parameter,
            "reason": self.reason,
            "n_tests": self.n_tests,
            "change_pct": self.change_pct,
            "slope_pct_per_day": per_day(self.slope_pct_per_s),
            "slope_std_pct_per_day": per_day(self.slope_std_pct_per_s),
            "seconds": None if pr is None else pr.seconds,
            "low_s": None if pr is None else pr.low_s,
            "high_s": None if pr is None else pr.high_s,
            "threshold_pct": None if pr is None else pr.threshold_pct,
            "confidence": None if pr is None else pr.confidence,
        }


def _actuator_forecast(
    forecasts: Mapping[str, Forecast],
    earliest: Projection | None,
    blame: Sequence[str],
    thresholds: Thresholds,
) -> Forecast:
    """The earliest estimate, else a parameter at alarm, else the parameter nearest its alarm."""
    if earliest is not None:
        return forecasts[earliest.parameter]
    at_alarm = [p for p, f in forecasts.items() if f.state == "alarm"]
    if at_alarm:
        return forecasts[next((p for p in blame if p in at_alarm), at_alarm[0])]

    def nearness(p: str) -> float:
        change = forecasts[p].change_pct
        return 0.0 if change is None else abs(change) / thresholds.alarm_pct[p]

    return forecasts[max(forecasts, key=nearness)]


def forecast_parameter(
    p: str, assessed: Sequence[PointHealth], baseline: Baseline, thresholds: Thresholds
) -> Forecast:
    """The forecast of one parameter from the assessed tests of its baseline period.

    Parameters
    ----------
    p : str
        The parameter symbol.
    assessed : sequence of PointHealth
        The assessed (not baseline-member) points in time order; the last
        ``thresholds.trend_window`` are used.
    baseline : Baseline
    thresholds : Thresholds

    Returns
    -------
    Forecast
        ``alarm`` when the last test has the parameter at alarm; ``too_few_tests`` below
        ``trend_min_tests``; otherwise from the weighted line of `project_time_to_alarm`:
        ``estimate`` when its slope is significant and heads for a threshold, ``improving`` when
        it is significant and takes a change that is significantly away from zero back towards
        it, ``not_significant`` when it is not significant.
    """
    recent = assessed[-thresholds.trend_window :]
    n = len(recent)
    change_now = recent[-1].parameters[p].change_pct if recent else None
    if recent and recent[-1].parameters[p].level == "alarm":
        return Forecast("alarm", p, f"{p} is at alarm", n, change_pct=change_now)
    if n < thresholds.trend_min_tests:
        need = thresholds.trend_min_tests
        return Forecast(
            "too_few_tests", p, f"{n} of {need} tests since the baseline", n, change_pct=change_now
        )
    mean_pct = 100.0 * baseline.mean_std()[p] / baseline.parameters[p]
    times = np.array([pt.time_s for pt in recent])
    change = np.array([pt.parameters[p].change_pct for pt in recent])
    std = np.array([pt.parameters[p].std_pct for pt in recent])
    # The regression weights are the tests' own scatter: the baseline's error is common to all of
    # them, so it moves the line up or down but not its slope.
    own = np.sqrt(np.maximum(std**2 - mean_pct**2, (1e-6 * std) ** 2))
    line = _fit_line(times, change, own, mean_pct, thresholds.trend_confidence)
    if line is None:
        return Forecast("not_significant", p, f"the {n} tests have one time", n, change_pct=change_now)
    b, se_b = line.b, math.sqrt(line.var_b)

    def with_line(state: str, reason: str, projection: Projection | None = None) -> Forecast:
        return Forecast(state, p, reason, n, projection, b, se_b, change_now)

    if b * b <= line.q * line.q * line.var_b:
        return with_line("not_significant", f"trend not significant after {n} tests")
    # The line's value at the last test and its standard error (intercept and slope are
    # uncorrelated about the weighted mean time).
    dt_last = float(times[-1]) - line.t_mean
    level = line.a + b * dt_last
    se_level = math.sqrt(line.var_a + dt_last**2 * line.var_b)
    if level * b < 0 and abs(level) > line.q * se_level:
        return with_line("improving", f"{p} is improving: its change is heading back to zero")
    projection = project_time_to_alarm(
        times,
        change,
        own,
        thresholds.alarm_pct[p],
        parameter=p,
        offset_std_pct=mean_pct,
        confidence=thresholds.trend_confidence,
    )
    if projection is None:  # not reached: a significant slope always has a bounded interval
        return with_line("not_significant", f"trend not significant after {n} tests")
    return with_line("estimate", f"projected from the trend of {n} tests", projection)


@dataclass(frozen=True)
class _Line:
    """A weighted straight line ``a + b (t - t_mean)`` with its variances and Student's q."""

    a: float
    b: float
    var_a: float
    var_b: float
    t_mean: float
    q: float


def _fit_line(
    t: np.ndarray, y: np.ndarray, std: np.ndarray, offset_std_pct: float, confidence: float
) -> _Line | None:
    """The fit of `project_time_to_alarm`; None when the times do not spread or n < 3."""
    w = 1.0 / std**2
    n = t.size
    if n < 3 or np.ptp(t) <= 0:
        return None
    t_mean = float(np.sum(w * t) / np.sum(w))
    dt = t - t_mean
    sxx = float(np.sum(w * dt**2))
    a = float(np.sum(w * y) / np.sum(w))
    b = float(np.sum(w * dt * y) / sxx)
    chi2 = float(np.sum(w * (y - a - b * dt) ** 2))
    scale = max(1.0, chi2 / (n - 2))
    q = float(stats.t.ppf(0.5 * (1.0 + confidence), n - 2))
    return _Line(a, b, scale / float(np.sum(w)) + offset_std_pct**2, scale / sxx, t_mean, q)


def project_time_to_alarm(
    times_s: Sequence[float] | np.ndarray,
    change_pct: Sequence[float] | np.ndarray,
    std_pct: Sequence[float] | np.ndarray,
    alarm_pct: float,
    *,
    parameter: str = "",
    offset_std_pct: float = 0.0,
    confidence: float = 0.99,
) -> Projection | None:
    """Time from the last test until the trend of a parameter reaches its alarm threshold.

    Fits ``change = a + b (t - t_mean)`` by weighted least squares (weights ``1 / std^2``), with
    the variances scaled by the reduced chi-square when the points scatter more than their std
    (never scaled down). The line is extrapolated to ``+alarm_pct`` if it rises, ``-alarm_pct`` if
    it falls. The interval is Fieller's for the ratio ``(threshold - a) / b``, with Student's t on
    ``n - 2`` degrees of freedom. It is bounded exactly when the slope is significant at
    ``confidence``; otherwise there is no projection.

    Parameters
    ----------
    times_s : array_like, shape (n,)
        Test times [s], n >= 3.
    change_pct, std_pct : array_like, shape (n,)
        Change against baseline and the tests' own standard deviation [%].
    alarm_pct : float
        The alarm threshold, |change| [%] (> 0).
    parameter : str
        Stored in the result.
    offset_std_pct : float
        Std of an error common to every point (the baseline mean's) [%]; it widens the interval
        through the intercept only.
    confidence : float
        Of the interval, and the significance the slope needs [-].

    Returns
    -------
    Projection or None
        None when the slope is not significant or the times do not spread.
    """
    t = np.asarray(times_s, dtype=float)
    line = _fit_line(
        t, np.asarray(change_pct, dtype=float), np.asarray(std_pct, dtype=float), offset_std_pct, confidence
    )
    if line is None:
        return None
    a, b, var_a, var_b, t_mean, q = line.a, line.b, line.var_a, line.var_b, line.t_mean, line.q
    n = t.size
    interval = _fieller(math.copysign(alarm_pct, b) - a, b, var_a, var_b, q)
    if interval is None:
        return None
    after_last = t_mean - float(t[-1])
    estimate, low, high = ((alarm_pct * math.copysign(1.0, b) - a) / b, *interval)
    return Projection(
        parameter=parameter,
        seconds=max(0.0, estimate + after_last),
        low_s=max(0.0, low + after_last),
        high_s=max(0.0, high + after_last),
        slope_pct_per_s=b,
        slope_std_pct_per_s=math.sqrt(var_b),
        threshold_pct=math.copysign(alarm_pct, b),
        confidence=confidence,
        n_tests=n,
    )


def _fieller(d: float, b: float, var_d: float, var_b: float, q: float) -> tuple[float, float] | None:
    """Confidence set of ``theta = d / b`` for independent Gaussian d and b: ``{theta : (d - b
    theta)^2 <= q^2 (var_d + theta^2 var_b)}``, a bounded interval iff ``b^2 > q^2 var_b``."""
    a2 = b * b - q * q * var_b
    if a2 <= 0:
        return None
    root = q * math.sqrt(var_d * a2 + var_b * d * d)
    return ((b * d - root) / a2, (b * d + root) / a2)
