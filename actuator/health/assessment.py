"""Health statistics of one actuator: state detection, health assessment and prognostics.

The ISO 13374 blocks after the analysis of a test (DESIGN.md), as pure functions on plain
dataclasses: the backend stores the tests and calls these; nothing here does I/O.

* **Baseline** (`form_baseline`): the mean of the first ``n_baseline`` (default 5) accepted tests and
  their spread, the test-to-test scatter that later changes are judged against. The spread is the
  sample standard deviation of the estimates, but never less than the root-mean-square of the
  tests' own reported std: five numbers can by chance agree far better than their precision.
* **State detection** (`assess_test`): every later test gets, per parameter, its change against the
  baseline in % and in units of the combined uncertainty ``u = sqrt(sigma^2 + spread^2 / n)``,
  where ``sigma = max(test std, spread)`` is the scatter of one test and ``spread^2 / n`` the
  variance of the baseline mean.
* **Health assessment**: a parameter is at ``watch`` (``alarm``) when a CUSUM detector has
  accumulated enough evidence that its change is beyond the watch (alarm) threshold in %; the
  actuator status is the worst parameter level; the parameters at watch or alarm are to blame,
  and their family names the fault (`FAULT_FAMILIES`).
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
Over 30 tests the same drift is significant at every test (``tests/actuator/health/test_health.py``), and the
line still follows a trend that changes within a month of daily tests.

Detector design
---------------
One-sided tabular CUSUMs (Page 1954) on the exceedance of a threshold ``c`` [%], in units of the
combined uncertainty: for the rise of a parameter past ``c``,

    x_k = (change_k - c) / u_k,      S_k = min(2 h, max(0, S_{k-1} + clip(x_k, h + k) - k)),

signalling while ``S_k >= h``; the fall past ``-c`` mirrors it with ``x_k = (-change_k - c) / u_k``.
Each parameter has four: rise and fall past its watch and its alarm threshold. The level is
``alarm`` while an alarm detector signals, else ``watch`` while a watch detector signals, else
``ok``. This joins the two kinds of significance in one test: the detector asks whether the
change is beyond the practical threshold, and answers only when the data say so with the
confidence of its design, so that the noise of the tests never raises a level.

With the defaults ``k = 0.5`` and ``h = 5`` (in units of ``u``), by the integral equation of the
run length (`cusum_arl`, checked against Brook & Evans 1972 and by Monte Carlo in the tests) and
its average over the error of the baseline (`false_signal_rate`):

* A parameter whose true change sits exactly on its threshold raises a false signal once in
  ARL0 = 931 tests per detector when the baseline is exact. With a 5-test baseline, the
  baseline's own error shifts every later test, and averaged over that error the rate at the
  boundary is one in 130 tests.
* Below the threshold the rate falls steeply. At 1 u below it is one in 2.0e7 tests with an exact
  baseline and one in 4.1e4 averaged over 5-test baselines; at 2 u below, one in 9.3e11 and
  one in 4.8e8.
* A healthy actuator with the reference noise sits far below every default watch threshold
  (13.7 u at the closest over the 2,000 fault-free tests of ``bench/health.py``), so its
  false-alarm rate is nil for practical purposes.
* The bank of twelve watch detectors (six parameters, two directions) can only have one direction
  of each parameter near a threshold at a time, and Kt and Ke are one estimate under the Kt = Ke
  closure. The actuator's false-watch ARL is therefore at least the per-detector ARL / 5: 26 tests
  in the worst case (every parameter on its threshold), 8,100 tests with every parameter 1 u
  below its threshold (5-test baseline).
* Detection: a change 1, 2, 3 or 5 u beyond the threshold is signalled after 10.4, 4.0, 2.6 or
  1.7 tests on average, and a single test 5.5 u or more beyond it signals by itself. For the
  reference actuator u(D) is about 0.4 % of D, so friction 1 % past its threshold (2.5 u) is
  signalled after 3.1 tests on average and 2 % past it after 1.7.

Why these details:

* The increments are clipped at ``h + k``. One test can still signal by itself, but one wild test
  cannot hold the detector up for long.
* The statistic is capped at ``2 h``, so that a level clears one or two tests after the change has
  gone.
* Neither affects the run length to the first signal, so ARL0 is exact.
* ``sigma >= spread`` and ``spread >= rms(reported std)`` make ``u`` err on the large side, which
  makes the stated false-alarm rates upper bounds.

Parameters are the six symbols of `actuator.model.params.PARAMETER_NAMES` in SI units; changes are in
percent of the baseline value; times are epoch seconds [s].
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np
from scipy import stats

from contract.limits import PCT_MAX, SETTING_RANGES
from contract.vocabulary import FAULT_DESCRIPTIONS, FAULT_FAMILIES, LEVELS, PARAMETER_NAMES, STATUSES

__all__ = [
    "DEFAULT_ALARM_PCT",
    "DEFAULT_WATCH_PCT",
    "FAULT_DESCRIPTIONS",
    "FAULT_FAMILIES",
    "FORECAST_STATES",
    "LEVELS",
    "PCT_MAX",
    "SETTING_RANGES",
    "STATUSES",
    "Baseline",
    "DetectorState",
    "Forecast",
    "ParameterHealth",
    "PointHealth",
    "Projection",
    "SeriesHealth",
    "TestEstimate",
    "Thresholds",
    "assess_series",
    "assess_test",
    "blame_and_faults",
    "cusum_arl",
    "cusum_update",
    "false_signal_rate",
    "forecast_parameter",
    "form_baseline",
    "project_time_to_alarm",
    "summarise",
]

_RANK = {name: rank for rank, name in enumerate(STATUSES)}

# Winding parameters and the magnet constants are held to tighter limits than the mechanical
# ones: the paper's winding fault is +20 % L with +13 % R, and a few % of lost flux already costs
# torque margin, while friction and load vary more in service.
DEFAULT_WATCH_PCT: dict[str, float] = {"R": 5.0, "L": 5.0, "D": 10.0, "J": 10.0, "Kt": 3.0, "Ke": 3.0}
"""Default watch thresholds: |change| against baseline [%]."""

DEFAULT_ALARM_PCT: dict[str, float] = {"R": 10.0, "L": 10.0, "D": 20.0, "J": 20.0, "Kt": 6.0, "Ke": 6.0}
"""Default alarm thresholds: |change| against baseline [%]."""

_SCALARS = ("n_baseline", "cusum_k", "cusum_h", "trend_window", "trend_min_tests", "trend_confidence")
_DIRECTIONS = (("up", 1.0), ("down", -1.0))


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


@dataclass(frozen=True)
class TestEstimate:
    """One analysed test of an actuator, as the assessment needs it.

    Parameters
    ----------
    test_id : str
        The test's identifier (e.g. its ``test_uid``).
    time_s : float
        When the test started, epoch seconds [s].
    parameters, std : dict of str to float
        Estimates of the six parameters and their standard deviations [SI].
    accepted : bool
        Refused tests are skipped by `assess_series`.
    """

    __test__ = False  # not a pytest test class, despite the name

    test_id: str
    time_s: float
    parameters: dict[str, float]
    std: dict[str, float]
    accepted: bool = True


@dataclass(frozen=True)
class Baseline:
    """What an actuator's later tests are compared with.

    Attributes
    ----------
    parameters : dict of str to float
        Mean of the baseline tests' estimates [SI].
    std : dict of str to float
        Spread used to judge changes: the scatter of one test [SI]. The sample std of the
        estimates, never less than the rms of the tests' reported std.
    n : int
        Number of tests averaged.
    since : float, str or None
        When the baseline applies from, as given (the default baseline uses the first test's time,
        epoch seconds).
    test_ids : list of str
        The tests it was formed from.
    """

    parameters: dict[str, float]
    std: dict[str, float]
    n: int
    since: float | str | None = None
    test_ids: list[str] = field(default_factory=list)

    def mean_std(self) -> dict[str, float]:
        """Standard uncertainty of the baseline mean, ``std / sqrt(n)`` [SI]."""
        return {p: s / math.sqrt(self.n) for p, s in self.std.items()}

    def to_json(self) -> dict[str, Any]:
        """The baseline as a JSON-friendly dict."""
        return asdict(self)

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> Baseline:
        """A baseline from `to_json`'s dict."""
        return cls(
            parameters={p: float(v) for p, v in data["parameters"].items()},
            std={p: float(v) for p, v in data["std"].items()},
            n=int(data["n"]),
            since=data.get("since"),
            test_ids=[str(t) for t in data.get("test_ids", [])],
        )


def _six(name: str, values: Mapping[str, float], *, positive: bool) -> dict[str, float]:
    missing = [p for p in PARAMETER_NAMES if p not in values]
    if missing:
        raise ValueError(f"{name} lacks parameter(s) {missing}; needs {', '.join(PARAMETER_NAMES)}")
    out = {p: float(values[p]) for p in PARAMETER_NAMES}
    for p, v in out.items():
        if not math.isfinite(v) or (v <= 0 if positive else v < 0):
            raise ValueError(f"{name}.{p} must be {'positive' if positive else 'non-negative'}, got {v}")
    return out


def form_baseline(
    estimates: Sequence[Mapping[str, float]],
    stds: Sequence[Mapping[str, float]],
    *,
    since: float | str | None = None,
    test_ids: Iterable[str] = (),
) -> Baseline:
    """Form a baseline from a few accepted tests.

    Parameters
    ----------
    estimates : sequence of mapping
        The tests' parameter estimates ``{R, L, D, J, Kt, Ke}`` [SI]; at least one.
    stds : sequence of mapping
        Their reported standard deviations [SI], same length.
    since : float, str or None
        Stored as is (when the baseline applies from).
    test_ids : iterable of str
        Stored as is (the tests it was formed from).

    Returns
    -------
    Baseline
        ``parameters`` the mean; ``std`` the spread
        ``max(sample std (ddof=1), sqrt(mean(reported std^2)))`` (only the second for one test).

    Raises
    ------
    ValueError
        When there are no tests, the lengths differ, or a parameter is missing or not finite.
    """
    if not estimates:
        raise ValueError("a baseline needs at least one accepted test")
    if len(estimates) != len(stds):
        raise ValueError(f"{len(estimates)} estimates but {len(stds)} std dicts")
    values = np.array([list(_six("estimate", e, positive=True).values()) for e in estimates])
    reported = np.array([list(_six("std", s, positive=False).values()) for s in stds])
    rms = np.sqrt(np.mean(reported**2, axis=0))
    spread = np.maximum(np.std(values, axis=0, ddof=1), rms) if len(values) > 1 else rms
    return Baseline(
        parameters=dict(zip(PARAMETER_NAMES, values.mean(axis=0).tolist(), strict=True)),
        std=dict(zip(PARAMETER_NAMES, spread.tolist(), strict=True)),
        n=len(values),
        since=since,
        test_ids=list(test_ids),
    )


@dataclass(frozen=True)
class ParameterHealth:
    """One parameter of one test against the baseline.

    Attributes
    ----------
    change_pct : float
        ``100 (estimate / baseline - 1)`` [%].
    std_pct : float
        Combined standard uncertainty of ``change_pct``: test scatter and baseline mean [%].
    z : float
        ``change_pct / std_pct``: the change in units of the combined uncertainty [-].
    cusum : dict of str to float
        The four CUSUM statistics ``up_watch``, ``down_watch``, ``up_alarm``, ``down_alarm``,
        in units of the combined uncertainty [-].
    level : str
        ``ok``, ``watch`` or ``alarm``.
    """

    change_pct: float
    std_pct: float
    z: float
    cusum: dict[str, float]
    level: str


@dataclass(frozen=True)
class PointHealth:
    """The health of an actuator as of one test.

    Attributes
    ----------
    test_id : str
    time_s : float
        Test time, epoch seconds [s].
    in_baseline : bool
        The test is one of those that formed the baseline (its detectors do not run).
    status : str
        ``unknown``, ``ok``, ``watch`` or ``alarm``.
    parameters : dict of str to ParameterHealth
        Per parameter; empty while there is no baseline.
    blame : list of str
        Parameters at watch or alarm, most severe first.
    faults : list of str
        Fault codes of `FAULT_FAMILIES` the blamed parameters suggest, most severe first.
    """

    test_id: str
    time_s: float
    in_baseline: bool
    status: str
    parameters: dict[str, ParameterHealth]
    blame: list[str]
    faults: list[str]

    def to_json(self) -> dict[str, Any]:
        """The point as a JSON-friendly dict (what `dataclasses.asdict` gives, five times faster)."""
        return {
            "test_id": self.test_id,
            "time_s": self.time_s,
            "in_baseline": self.in_baseline,
            "status": self.status,
            "parameters": {
                p: {
                    "change_pct": ph.change_pct,
                    "std_pct": ph.std_pct,
                    "z": ph.z,
                    "cusum": dict(ph.cusum),
                    "level": ph.level,
                }
                for p, ph in self.parameters.items()
            },
            "blame": list(self.blame),
            "faults": list(self.faults),
        }

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> PointHealth:
        """Inverse of `to_json` (a point as stored)."""
        per = {
            p: ParameterHealth(
                float(v["change_pct"]),
                float(v["std_pct"]),
                float(v["z"]),
                {d: float(x) for d, x in v["cusum"].items()},
                str(v["level"]),
            )
            for p, v in data["parameters"].items()
        }
        return cls(
            str(data["test_id"]),
            float(data["time_s"]),
            bool(data["in_baseline"]),
            str(data["status"]),
            per,
            list(data["blame"]),
            list(data["faults"]),
        )

    def detector_state(self) -> DetectorState:
        """The detectors after this test (all zero for a baseline member)."""
        if not self.parameters:
            return DetectorState.initial()
        return DetectorState({p: dict(ph.cusum) for p, ph in self.parameters.items()})


@dataclass(frozen=True)
class DetectorState:
    """The CUSUM statistics carried from one test to the next.

    Attributes
    ----------
    cusum : dict of str to dict of str to float
        ``{parameter: {up_watch, down_watch, up_alarm, down_alarm}}`` [-].
    """

    cusum: dict[str, dict[str, float]]

    @classmethod
    def initial(cls) -> DetectorState:
        """All statistics at zero: the state right after a baseline is formed."""
        return cls({p: dict.fromkeys(_DETECTOR_NAMES, 0.0) for p in PARAMETER_NAMES})

    @classmethod
    def from_json(cls, data: Mapping[str, Any]) -> DetectorState:
        """The state from ``dataclasses.asdict`` of one (``{"cusum": {...}}``), e.g. as stored."""
        return cls({p: {d: float(data["cusum"][p][d]) for d in _DETECTOR_NAMES} for p in PARAMETER_NAMES})


_DETECTOR_NAMES = ("up_watch", "down_watch", "up_alarm", "down_alarm")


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


@dataclass(frozen=True)
class SeriesHealth:
    """The health of an actuator over a series of tests, and its state after the last one.

    Attributes
    ----------
    baseline : Baseline or None
        The baseline used (None while there are fewer accepted tests than ``n_baseline``).
    points : list of PointHealth
        One per accepted test, in time order.
    status : str
        Status after the last test (``unknown`` without a baseline).
    blame, faults : list of str
        As of the last test.
    time_to_alarm : Projection or None
        The earliest projection among the parameters not yet at alarm.
    projections : dict of str to Projection
        Every parameter with a significant trend towards its alarm threshold.
    state : DetectorState
        The detectors after the last test, to continue with `assess_test`.
    forecast : Forecast
        The actuator's answer to "when does it reach an alarm?": the earliest estimate (the same
        as ``time_to_alarm``), else a parameter already at alarm, else the reason why the
        parameter nearest its alarm threshold has no estimate.
    forecasts : dict of str to Forecast
        One per parameter (empty without a baseline).
    """

    baseline: Baseline | None
    points: list[PointHealth]
    status: str
    blame: list[str]
    faults: list[str]
    time_to_alarm: Projection | None
    projections: dict[str, Projection]
    state: DetectorState
    forecast: Forecast = field(default_factory=lambda: Forecast.none("no_baseline", "no baseline yet"))
    forecasts: dict[str, Forecast] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The series as a JSON-friendly dict."""
        return {
            "baseline": None if self.baseline is None else self.baseline.to_json(),
            "points": [pt.to_json() for pt in self.points],
            "status": self.status,
            "blame": list(self.blame),
            "faults": list(self.faults),
            "time_to_alarm": None if self.time_to_alarm is None else asdict(self.time_to_alarm),
            "projections": {p: asdict(pr) for p, pr in self.projections.items()},
            "state": asdict(self.state),
            "forecast": asdict(self.forecast),
            "forecasts": {p: asdict(f) for p, f in self.forecasts.items()},
        }


def cusum_update(statistic: float, x: float, k: float, h: float) -> float:
    """One step of a one-sided CUSUM with clipped increments and a ceiling.

    Parameters
    ----------
    statistic : float
        The statistic before this observation (0 to start) [-].
    x : float
        The standardised observation, positive towards the change to detect [-].
    k, h : float
        Reference value and decision interval [-].

    Returns
    -------
    float
        ``min(2 h, max(0, statistic + clip(x, -(h + k), h + k) - k))``; it signals while ``>= h``.
    """
    step = min(max(x, -(h + k)), h + k) - k
    return min(2.0 * h, max(0.0, statistic + step))


def cusum_arl(k: float, h: float, shift: float = 0.0, scale: float = 1.0, nodes: int = 64) -> float:
    """Average run length of a one-sided CUSUM started at zero, for Gaussian observations.

    Solves the integral equation of the run length (Page 1954) by the Nystrom method with
    Gauss-Legendre quadrature on ``[0, h)``:
    ``L(s) = 1 + L(0) P(s + X - k <= 0) + int_0^h L(y) f(y - s + k) dy``,
    ``X ~ N(shift, scale^2)``. The clip and the ceiling of `cusum_update` do not change it.

    Parameters
    ----------
    k, h : float
        Reference value and decision interval [-].
    shift : float
        Mean of the observations [-] (0: on the threshold; negative: below it).
    scale : float
        Their standard deviation [-].
    nodes : int
        Quadrature nodes.

    Returns
    -------
    float
        Expected number of observations to the first signal [tests].
    """
    x, w = np.polynomial.legendre.leggauss(nodes)
    y = 0.5 * h * (x + 1.0)
    w = 0.5 * h * w
    s = np.r_[0.0, y]
    a = np.eye(nodes + 1)
    a[:, 0] -= stats.norm.cdf((k - s - shift) / scale)
    a[:, 1:] -= w[None, :] * stats.norm.pdf((y[None, :] - s[:, None] + k - shift) / scale) / scale
    return float(np.linalg.solve(a, np.ones(nodes + 1))[0])


def false_signal_rate(k: float, h: float, margin: float = 0.0, n_baseline: int | None = None) -> float:
    """Rate of false signals of one threshold CUSUM: the reciprocal ARL, per test.

    Parameters
    ----------
    k, h : float
        Reference value and decision interval [-].
    margin : float
        How far the true change is inside the threshold, in units of the combined uncertainty
        ``u`` [-] (0: on the threshold).
    n_baseline : int, optional
        With an exact baseline (None), ``1 / cusum_arl(k, h, -margin)``. With a baseline of
        ``n`` tests, its error ``e ~ N(0, spread^2 / n)`` is common to every later test: given
        ``e``, the standardised observations are ``N(-margin - e', n / (n + 1))`` with
        ``e' ~ N(0, 1 / (n + 1))``, and the rate is averaged over ``e'`` (Gauss-Hermite, 40 nodes).

    Returns
    -------
    float
        Expected false signals per test [1/test].
    """
    if n_baseline is None:
        return 1.0 / cusum_arl(k, h, -margin)
    scale = math.sqrt(n_baseline / (n_baseline + 1.0))
    offset = math.sqrt(1.0 / (n_baseline + 1.0))
    nodes, weights = np.polynomial.hermite_e.hermegauss(40)
    weights = weights / weights.sum()
    rates = [1.0 / cusum_arl(k, h, -margin + offset * float(e), scale) for e in nodes]
    return float(np.dot(weights, rates))


def _parameter_health(
    p: str,
    test: TestEstimate,
    baseline: Baseline,
    previous: Mapping[str, float],
    thresholds: Thresholds,
) -> ParameterHealth:
    mean = baseline.parameters[p]
    spread = baseline.std[p]
    # One test scatters by its own std or by the baseline spread, whichever is larger: the spread
    # carries test-to-test variation that a single test's std cannot see.
    sigma = max(test.std[p], spread)
    u_pct = 100.0 * math.sqrt(sigma**2 + spread**2 / baseline.n) / mean
    change = 100.0 * (test.parameters[p] / mean - 1.0)
    # A fixed parameter (e.g. a known Ke) has no uncertainty and no change.
    u_pct = max(u_pct, 1e-12)
    k, h = thresholds.cusum_k, thresholds.cusum_h
    cusum: dict[str, float] = {}
    for direction, sign in _DIRECTIONS:
        for level, limits in (("watch", thresholds.watch_pct), ("alarm", thresholds.alarm_pct)):
            name = f"{direction}_{level}"
            cusum[name] = cusum_update(previous[name], (sign * change - limits[p]) / u_pct, k, h)
    if max(cusum["up_alarm"], cusum["down_alarm"]) >= h:
        level_name = "alarm"
    elif max(cusum["up_watch"], cusum["down_watch"]) >= h:
        level_name = "watch"
    else:
        level_name = "ok"
    return ParameterHealth(change, u_pct, change / u_pct, cusum, level_name)


def blame_and_faults(
    parameters: Mapping[str, ParameterHealth], thresholds: Thresholds
) -> tuple[str, list[str], list[str]]:
    """Status, parameters to blame and the faults they suggest, from the per-parameter levels.

    Parameters
    ----------
    parameters : mapping of str to ParameterHealth
        One test's per-parameter health.
    thresholds : Thresholds
        For ranking: a parameter further past its alarm threshold is more to blame.

    Returns
    -------
    status : str
        The worst level (``ok`` when all are ok).
    blame : list of str
        Parameters at watch or alarm: alarm first, then by ``|change| / alarm threshold``.
    faults : list of str
        Fault codes (`FAULT_FAMILIES`) of the blamed parameters, in the order of their most
        blamed parameter.
    """

    def severity(p: str) -> tuple[int, float]:
        ph = parameters[p]
        return (_RANK[ph.level], abs(ph.change_pct) / thresholds.alarm_pct[p])

    blame = sorted((p for p, ph in parameters.items() if ph.level != "ok"), key=severity, reverse=True)
    faults: list[str] = []
    for p in blame:
        code = next(c for c, members in FAULT_FAMILIES.items() if p in members)
        if code not in faults:
            faults.append(code)
    status = max((ph.level for ph in parameters.values()), key=_RANK.__getitem__, default="ok")
    return status, blame, faults


def assess_test(
    test: TestEstimate,
    baseline: Baseline,
    state: DetectorState,
    thresholds: Thresholds | None = None,
) -> tuple[PointHealth, DetectorState]:
    """Assess one accepted test against the baseline and advance the detectors.

    Parameters
    ----------
    test : TestEstimate
        The next test in time order after the baseline.
    baseline : Baseline
        What it is compared with.
    state : DetectorState
        The detectors after the previous test (`DetectorState.initial` after the baseline).
    thresholds : Thresholds, optional
        Defaults if None.

    Returns
    -------
    point : PointHealth
        The test's health.
    state : DetectorState
        The detectors after this test.

    Raises
    ------
    ValueError
        If the test lacks a parameter or has a non-finite one.
    """
    return _assess(_validated(test), baseline, state, thresholds or Thresholds())


def _assess(
    test: TestEstimate, baseline: Baseline, state: DetectorState, thresholds: Thresholds
) -> tuple[PointHealth, DetectorState]:
    """`assess_test` for a test already validated."""
    per = {p: _parameter_health(p, test, baseline, state.cusum[p], thresholds) for p in PARAMETER_NAMES}
    status, blame, faults = blame_and_faults(per, thresholds)
    point = PointHealth(test.test_id, test.time_s, False, status, per, blame, faults)
    return point, DetectorState({p: dict(ph.cusum) for p, ph in per.items()})


def _validated(test: TestEstimate) -> TestEstimate:
    return replace(
        test,
        parameters=_six(f"test {test.test_id} parameters", test.parameters, positive=True),
        std=_six(f"test {test.test_id} std", test.std, positive=False),
    )


def _baseline_point(test: TestEstimate, baseline: Baseline | None, complete: bool) -> PointHealth:
    """A baseline member: its change against the baseline it helped form, no detection."""
    per: dict[str, ParameterHealth] = {}
    if baseline is not None:
        zero = dict.fromkeys(_DETECTOR_NAMES, 0.0)
        for p in PARAMETER_NAMES:
            mean = baseline.parameters[p]
            change = 100.0 * (test.parameters[p] / mean - 1.0)
            u_pct = max(100.0 * baseline.std[p] / mean, 1e-12)
            per[p] = ParameterHealth(change, u_pct, change / u_pct, dict(zero), "ok")
    return PointHealth(test.test_id, test.time_s, True, "ok" if complete else "unknown", per, [], [])


def assess_series(
    tests: Sequence[TestEstimate],
    thresholds: Thresholds | None = None,
    baseline: Baseline | None = None,
) -> SeriesHealth:
    """Assess a whole series of tests of one actuator, in time order, from its baseline.

    Parameters
    ----------
    tests : sequence of TestEstimate
        The tests of one baseline period, in any order; refused tests are skipped. Rerun it when a
        late test arrives: the result depends only on the tests, not on their arrival order.
    thresholds : Thresholds, optional
        Defaults if None.
    baseline : Baseline, optional
        The baseline to compare with (e.g. one set by a re-baseline). Tests named in its
        ``test_ids`` are marked as baseline members; every other test is assessed. If None, the
        first ``n_baseline`` accepted tests form it (`form_baseline`, ``since`` = the first test's
        time); until there are that many, the status is ``unknown``.

    Returns
    -------
    SeriesHealth
        One point per accepted test and the state after the last.
    """
    thresholds = thresholds or Thresholds()
    ordered = sorted((_validated(t) for t in tests if t.accepted), key=lambda t: t.time_s)
    if baseline is None:
        members = ordered[: thresholds.n_baseline]
        if len(members) == thresholds.n_baseline:
            baseline = form_baseline(
                [t.parameters for t in members],
                [t.std for t in members],
                since=members[0].time_s,
                test_ids=[t.test_id for t in members],
            )
        member_ids = {t.test_id for t in members}
    else:
        member_ids = set(baseline.test_ids)
    points: list[PointHealth] = []
    state = DetectorState.initial()
    # The baseline exists from its last member on: that member is the first point with a status.
    present = [t.test_id for t in ordered if t.test_id in member_ids]
    last_member = present[-1] if present and baseline is not None else None
    for test in ordered:
        if test.test_id in member_ids:
            points.append(_baseline_point(test, baseline, test.test_id == last_member))
        elif baseline is not None:
            point, state = _assess(test, baseline, state, thresholds)
            points.append(point)
    return _summarise(points, baseline, state, thresholds)


def summarise(
    points: list[PointHealth], baseline: Baseline | None, state: DetectorState, thresholds: Thresholds
) -> SeriesHealth:
    """The series' state from its points: status, blame and faults of the last, and projections.

    Only the last ``thresholds.trend_window`` assessed points matter, so an incremental caller
    (`assess_test` on a new test) passes just those, not the whole history.
    """
    return _summarise(points, baseline, state, thresholds)


def _summarise(
    points: list[PointHealth], baseline: Baseline | None, state: DetectorState, thresholds: Thresholds
) -> SeriesHealth:
    if baseline is None or not points:
        none = Forecast.none("no_baseline", "no baseline yet")
        return SeriesHealth(baseline, points, "unknown", [], [], None, {}, state, none, {})
    last = points[-1]
    assessed = [pt for pt in points if not pt.in_baseline]
    forecasts = {p: forecast_parameter(p, assessed, baseline, thresholds) for p in PARAMETER_NAMES}
    projections = {p: f.projection for p, f in forecasts.items() if f.projection is not None}
    earliest = min(projections.values(), key=lambda pr: pr.seconds, default=None)
    return SeriesHealth(
        baseline,
        points,
        last.status,
        last.blame,
        last.faults,
        earliest,
        projections,
        state,
        _actuator_forecast(forecasts, earliest, last.blame, thresholds),
        forecasts,
    )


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
