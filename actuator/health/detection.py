"""State detection: the baseline of an actuator and the change of each later test against it.

* **Baseline** (`form_baseline`): the mean of the first ``n_baseline`` (default 5) accepted tests and
  their spread, the test-to-test scatter that later changes are judged against. The spread is the
  sample standard deviation of the estimates, but never less than the root-mean-square of the
  tests' own reported std: five numbers can by chance agree far better than their precision.
* **State detection** (`assess_test`): every later test gets, per parameter, its change against the
  baseline in % and in units of the combined uncertainty ``u = sqrt(sigma^2 + spread^2 / n)``,
  where ``sigma = max(test std, spread)`` is the scatter of one test and ``spread^2 / n`` the
  variance of the baseline mean.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from actuator.health.cusum import DetectorState
from actuator.model.params import PARAMETER_NAMES

__all__ = ["Baseline", "ParameterHealth", "PointHealth", "TestEstimate", "form_baseline"]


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
        Estimates and their standard deviations [SI]: the six parameters of a voltage-driven
        test, or the subset a test identifies (a current-driven test: D and J); the same keys.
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
        Number of tests averaged per parameter (`assess_series` forms each parameter's baseline
        from the first ``n`` tests that have it).
    since : float, str or None
        When the baseline applies from, as given (the default baseline uses the first test's time,
        epoch seconds).
    test_ids : list of str
        The tests it was formed from (any parameter's).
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
    """The six parameters, checked: all present, finite, positive (or non-negative)."""
    missing = [p for p in PARAMETER_NAMES if p not in values]
    if missing:
        raise ValueError(f"{name} lacks parameter(s) {missing}; needs {', '.join(PARAMETER_NAMES)}")
    return _subset(name, values, positive=positive)


def _subset(name: str, values: Mapping[str, float], *, positive: bool) -> dict[str, float]:
    """Some of the six parameters (at least one), checked, in the order of `PARAMETER_NAMES`."""
    unknown = sorted(set(values) - set(PARAMETER_NAMES))
    if unknown:
        raise ValueError(f"{name} has unknown parameter(s) {unknown}; known: {', '.join(PARAMETER_NAMES)}")
    if not values:
        raise ValueError(f"{name} has no parameter; give some of {', '.join(PARAMETER_NAMES)}")
    out = {p: float(values[p]) for p in PARAMETER_NAMES if p in values}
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
        The tests' parameter estimates ``{R, L, D, J, Kt, Ke}`` or a subset of them [SI]; at
        least one test. Each parameter is formed from the tests that have it.
    stds : sequence of mapping
        Their reported standard deviations [SI], same length, the same keys per test.
    since : float, str or None
        Stored as is (when the baseline applies from).
    test_ids : iterable of str
        Stored as is (the tests it was formed from).

    Returns
    -------
    Baseline
        ``parameters`` the mean; ``std`` the spread
        ``max(sample std (ddof=1), sqrt(mean(reported std^2)))`` (only the second for one test);
        ``n`` the fewest tests any parameter was formed from.

    Raises
    ------
    ValueError
        When there are no tests, the lengths differ, a test's std lacks one of its parameters, or
        a value is not finite.
    """
    if not estimates:
        raise ValueError("a baseline needs at least one accepted test")
    if len(estimates) != len(stds):
        raise ValueError(f"{len(estimates)} estimates but {len(stds)} std dicts")
    values = [_subset("estimate", e, positive=True) for e in estimates]
    reported = [_subset("std", s, positive=False) for s in stds]
    for v, r in zip(values, reported, strict=True):
        if set(v) != set(r):
            raise ValueError(f"an estimate has parameters {sorted(v)} but its std {sorted(r)}")
    mean: dict[str, float] = {}
    spread: dict[str, float] = {}
    counts = []
    for p in PARAMETER_NAMES:
        x = np.array([v[p] for v in values if p in v])
        if x.size == 0:
            continue
        rms = float(np.sqrt(np.mean(np.array([r[p] for r in reported if p in r]) ** 2)))
        mean[p] = float(x.mean())
        spread[p] = max(float(np.std(x, ddof=1)), rms) if x.size > 1 else rms
        counts.append(int(x.size))
    return Baseline(parameters=mean, std=spread, n=min(counts), since=since, test_ids=list(test_ids))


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
    role : str
        ``test``: this test's estimate, assessed by the detectors; ``baseline``: this test's
        estimate, one of those its baseline was formed from (no detection); ``carried``: the
        test does not have the parameter (a current-driven test has no R, L, Ke), and this is
        the parameter's health as of its last test, carried so that the status stays whole.
    """

    change_pct: float
    std_pct: float
    z: float
    cusum: dict[str, float]
    level: str
    role: str = "test"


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
        Per parameter with a baseline: the test's own (``role`` test or baseline) and, for a
        parameter the test does not have, its last health (``role`` carried); empty while there
        is no baseline.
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
                    "role": ph.role,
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
                # points stored before roles: a baseline member's parameters are all members
                str(v.get("role", "baseline" if data["in_baseline"] else "test")),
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
        state = DetectorState.initial()
        state.cusum.update({p: dict(ph.cusum) for p, ph in self.parameters.items()})
        return state

    def own(self) -> dict[str, ParameterHealth]:
        """The parameters the test itself has (not those carried from earlier tests)."""
        return {p: ph for p, ph in self.parameters.items() if ph.role != "carried"}
