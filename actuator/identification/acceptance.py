"""Acceptance rules: can a record support an estimate? Each failed rule is a sentence for the user.

The rules before estimation look at the raw data (rate, lengths, finiteness, missing output
samples, duration, rest at the start, excitation, clipping, drive limits); the rules after it look
at the result (model fit, physical parameters, precision). A refused record gives reasons, never
numbers.

Missing output samples: a lost CAN frame leaves ``null`` (NaN) in i and w, while u is known from
the test plan. The estimator treats such samples as missing (they are left out of the fit; the
standard deviations grow accordingly), so a record is refused only when more than
`AcceptanceConfig.max_missing_fraction` of an output is missing, or a gap of more than
`AcceptanceConfig.max_missing_run` consecutive samples shows a broken link rather than isolated
losses. A NaN in u, or an infinite sample anywhere, still refuses the record.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from actuator.identification.kernels import signal_summary

__all__ = ["AcceptanceConfig", "check_estimate", "check_raw", "missing_counts", "non_physical"]

Array = NDArray[np.float64]

SIGNAL_NAMES = {"u": "voltage u", "i": "current i", "w": "speed w"}

#: The outputs whose samples may be missing, and their names in the analysis result.
OUTPUT_NAMES = {"i": "current", "w": "speed"}


@dataclass(frozen=True)
class AcceptanceConfig:
    """Thresholds of the acceptance rules.

    Parameters
    ----------
    min_duration_s : float
        Shortest record [s].
    min_fit_percent : float
        Lowest R_T^2 (in %) of the overall fit (the mean of current and speed).
    min_output_fit_percent : float
        Lowest R_T^2 (in %) of either output alone.
    max_relative_std : float
        Largest relative standard deviation of any physical parameter: beyond it the record
        does not excite the actuator enough for the estimate to mean anything.
    clip_fraction : float
        A signal whose extreme value repeats in more than this fraction of the samples is clipped.
    coulomb_score : float
        Chi-square evidence (one degree of freedom) above which Coulomb friction is estimated
        as well; D is then the equivalent viscous friction at the test's mean speed.
    max_reversals_with_coulomb : int
        With significant Coulomb friction, a test whose speed changes sign more often than this
        is refused: the stick-slip at reversals biases J by several % (see bench/estimation.py).
    max_missing_fraction : float
        Largest fraction of the samples of one output (i or w) that may be missing (NaN, JSON
        null: lost frames). 2 % is twenty times the isolated loss of a healthy bus (0.1 %) and
        costs at most ~1 % of precision; beyond it the link, not the actuator, needs attention.
    max_missing_run : int
        Longest run of consecutive missing samples of one output. Isolated losses are scattered;
        a longer gap is a bus or node outage, and the test is refused so that it is repeated.
    """

    min_duration_s: float = 1.0
    min_fit_percent: float = 90.0
    min_output_fit_percent: float = 80.0
    max_relative_std: float = 0.25
    clip_fraction: float = 0.01
    coulomb_score: float = 25.0
    max_reversals_with_coulomb: int = 10
    max_missing_fraction: float = 0.02
    max_missing_run: int = 20


def missing_counts(signals: dict[str, Array]) -> dict[str, int]:
    """Missing (NaN) samples of each output, ``{"current": n, "speed": m}``."""
    return {name: int(np.count_nonzero(np.isnan(signals[k]))) for k, name in OUTPUT_NAMES.items()}


@dataclass(frozen=True)
class _Summary:
    """One raw signal as the rules see it (`actuator.identification.kernels.signal_summary`):
    the counts of NaN and infinite samples, the longest NaN run, and over the finite samples
    their count, extremes (and how many sit at each), mean and variance."""

    nan: int
    infinite: int
    run: int
    run_start: int
    size: int
    low: float
    high: float
    at_low: int
    at_high: int
    mean: float
    var: float

    @classmethod
    def of(cls, v: Array) -> _Summary:
        s = signal_summary(np.ascontiguousarray(v, dtype=float)).tolist()
        nan, infinite, run, run_start, size, at_low, at_high = (int(s[k]) for k in (0, 1, 2, 3, 4, 7, 8))
        return cls(nan, infinite, run, run_start, size, s[5], s[6], at_low, at_high, s[9], s[10])

    @property
    def ptp(self) -> float:
        """Range of the finite samples (0 when there are none)."""
        return self.high - self.low if self.size else 0.0


def _missing(signals: dict[str, Array], summary: dict[str, _Summary], config: AcceptanceConfig) -> list[str]:
    """Refuse u with NaN, infinite samples, and outputs missing too much to be analysed."""
    reasons = []
    for k, v in signals.items():
        label = SIGNAL_NAMES.get(k, k)
        s = summary[k]
        if k not in OUTPUT_NAMES:
            bad = s.infinite + s.nan
            if bad:
                reasons.append(f"{label} has {bad} non-finite sample(s) (NaN, null or infinite)")
            continue
        if s.infinite:
            reasons.append(f"{label} has {s.infinite} infinite sample(s)")
        count = s.nan
        limit = int(config.max_missing_fraction * v.size)
        if count > limit:
            reasons.append(
                f"{label} has {count} missing sample(s) (null or NaN: lost frames), "
                f"{100.0 * count / max(v.size, 1):.3g} % of {v.size}; at most "
                f"{100.0 * config.max_missing_fraction:g} % ({limit}) can be left out of the fit"
            )
            continue
        if s.run > config.max_missing_run:
            reasons.append(
                f"{label} misses {s.run} consecutive samples from sample {s.run_start}: at most "
                f"{config.max_missing_run} in a row can be left out of the fit (a gap that long is "
                "an outage of the link or the node; repeat the test)"
            )
    return reasons


def check_raw(
    signals: dict[str, Array],
    rate_hz: float | None,
    config: AcceptanceConfig,
    *,
    amplifier_gain: float = 1.0,
    supply_v: float | None = None,
    current_limit_a: float | None = None,
) -> list[str]:
    """Reasons why the raw record cannot be analysed (empty if it can).

    Parameters
    ----------
    signals : dict
        ``u`` [V], ``i`` [A], ``w`` [rad/s] as 1-D arrays (``x`` is ignored here); NaN in i or w
        marks a missing sample.
    rate_hz : float or None
        Sample rate [Hz].
    config : AcceptanceConfig
        Thresholds.
    amplifier_gain : float
        Ag [V/V], to compare ``Ag u`` with the supply.
    supply_v, current_limit_a : float or None
        Drive limits when the record states them.
    """
    reasons: list[str] = []
    if rate_hz is None:
        reasons.append("the sample rate is missing: set sample_rate_hz (Hz)")
    elif not np.isfinite(rate_hz) or rate_hz <= 0:
        reasons.append(f"the sample rate must be a positive number of Hz, got {rate_hz!r}")
    lengths = {k: v.size for k, v in signals.items()}
    if len(set(lengths.values())) > 1:
        listed = ", ".join(f"{k}: {n}" for k, n in lengths.items())
        reasons.append(f"the signals have unequal lengths ({listed}); every signal needs one sample per tick")
    summary = {k: _Summary.of(v) for k, v in signals.items()}
    reasons += _missing(signals, summary, config)
    if reasons:
        return reasons
    # From here on the missing output samples are left out: every rule sees the observed ones.
    signals = {k: v[np.isfinite(v)] if summary[k].nan else v for k, v in signals.items()}
    n = lengths["u"]
    assert rate_hz is not None
    if n / rate_hz < config.min_duration_s:
        reasons.append(
            f"the record lasts {n / rate_hz:.3g} s; at least {config.min_duration_s:g} s is needed "
            "(2-4 s is the usual test)"
        )
        return reasons
    reasons += _excitation(summary)
    reasons += _rest_at_start(signals, summary, rate_hz)
    reasons += _clipping(summary, config.clip_fraction)
    reasons += _limits(signals, summary, amplifier_gain, supply_v, current_limit_a)
    return reasons


def _excitation(summary: dict[str, _Summary]) -> list[str]:
    u = summary["u"]
    if u.ptp == 0.0 or np.sqrt(u.var) < 1e-9 * max(1.0, abs(u.mean)):
        return ["the input u is constant: no excitation (the test needs a perturbation signal)"]
    reasons = []
    for k in ("i", "w"):
        if summary[k].ptp == 0.0:
            reasons.append(f"{SIGNAL_NAMES[k]} never changes: the sensor or its channel is dead")
    return reasons


def _rest_at_start(signals: dict[str, Array], summary: dict[str, _Summary], rate_hz: float) -> list[str]:
    """The model starts from rest; a record that starts in motion would bias every estimate."""
    head = max(3, int(0.002 * rate_hz))
    w = summary["w"]
    scale = max(abs(w.low), abs(w.high))
    start = float(np.mean(signals["w"][:head]))
    if scale > 0 and abs(start) > 0.1 * scale:
        return [
            f"the record does not start at rest (speed {start:.3g} rad/s at the start); "
            "start the test from standstill"
        ]
    return []


def _clipping(summary: dict[str, _Summary], fraction: float) -> list[str]:
    reasons = []
    for k, s in summary.items():
        if k == "u" or s.ptp == 0.0:
            continue
        for label, level, count in (("maximum", s.high, s.at_high), ("minimum", s.low, s.at_low)):
            if count >= 5 and count > fraction * s.size:
                reasons.append(
                    f"{SIGNAL_NAMES.get(k, k)} is clipped: it sits at its {label} {level:.4g} in "
                    f"{100.0 * count / s.size:.1f} % of the samples (sensor range or drive limit)"
                )
    return reasons


def _limits(
    signals: dict[str, Array],
    summary: dict[str, _Summary],
    gain: float,
    supply_v: float | None,
    current_limit_a: float | None,
) -> list[str]:
    reasons = []
    if supply_v is not None:
        over = int(np.count_nonzero(np.abs(gain * signals["u"]) > supply_v))
        if over:
            reasons.append(
                f"the commanded motor voltage exceeds the {supply_v:g} V supply in {over} sample(s): "
                "the drive clipped it; lower the test amplitude or offset"
            )
    if current_limit_a is not None:
        i = summary["i"]
        peak = max(abs(i.low), abs(i.high))
        if peak >= 0.97 * current_limit_a:
            reasons.append(
                f"the current reaches {peak:.3g} A, at the drive's {current_limit_a:g} A limit: "
                "the drive saturated; lower the test amplitude"
            )
    return reasons


def non_physical(values: dict[str, float]) -> str:
    """The reason for a transform that gives non-positive or non-finite parameters."""
    bad = ", ".join(f"{k} = {v:.3g}" for k, v in values.items() if not (np.isfinite(v) and v > 0))
    return f"the transform gives non-physical parameters ({bad}): the data do not fit the actuator model"


def check_estimate(
    parameters: dict[str, float],
    std: dict[str, float],
    fit_percent: dict[str, float],
    config: AcceptanceConfig,
) -> list[str]:
    """Reasons why an estimate must not be reported (empty if it may)."""
    reasons = []
    bad = [k for k, v in parameters.items() if not (np.isfinite(v) and v > 0)]
    if bad:
        values = ", ".join(f"{k} = {parameters[k]:.3g}" for k in bad)
        reasons.append(
            f"the transform gives non-physical parameters ({values}): the data do not fit the model"
        )
        return reasons
    if fit_percent["overall"] < config.min_fit_percent:
        reasons.append(
            f"the model fit R_T^2 is {fit_percent['overall']:.1f} %, below the {config.min_fit_percent:g} % "
            "threshold: the record is not explained by the actuator model"
        )
    for k in ("current", "speed"):
        if (
            fit_percent[k] < config.min_output_fit_percent
            and fit_percent["overall"] >= config.min_fit_percent
        ):
            reasons.append(
                f"the {k} fit R_T^2 is {fit_percent[k]:.1f} %, below the "
                f"{config.min_output_fit_percent:g} % threshold for one output"
            )
    vague = {
        k: std[k] / parameters[k] for k in parameters if std[k] > config.max_relative_std * parameters[k]
    }
    if vague:
        listed = ", ".join(f"{k} +/-{100 * r:.0f} %" for k, r in vague.items())
        reasons.append(
            f"too little excitation: the estimate is too uncertain ({listed}); "
            "raise the test amplitude or duration"
        )
    return reasons
