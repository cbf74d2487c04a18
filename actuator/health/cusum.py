"""The CUSUM detectors of the health assessment: update, run length, false-signal rate.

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
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import stats

from actuator.model.params import PARAMETER_NAMES

__all__ = ["DetectorState", "cusum_arl", "cusum_update", "false_signal_rate"]
_DIRECTIONS = (("up", 1.0), ("down", -1.0))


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
        stored = data["cusum"]
        return cls(
            {
                p: {d: float(stored[p][d]) if p in stored else 0.0 for d in _DETECTOR_NAMES}
                for p in PARAMETER_NAMES
            }
        )


_DETECTOR_NAMES = ("up_watch", "down_watch", "up_alarm", "down_alarm")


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
