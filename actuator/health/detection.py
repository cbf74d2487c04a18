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
