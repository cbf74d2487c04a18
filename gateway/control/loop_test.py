"""The closed-loop identification test on a live loop (paper, section 4.1): a test kind that keeps control.

A perturbation test (`gateway.capture`) hands the actuator over: the drive runs open loop on a
voltage sequence. This test does not: the gateway's PIP loop (`gateway.control.LiveLoops`) keeps
running, its position demand becomes a repeating sequence of steps about ``home``
(``0, +step, 0, -step``), and band-limited white noise is added to the current demand it sends.
What the loop records at every feedback is what `actuator.closed_loop_id` needs:

* ``demand``: the current demand that acted over the sample [A] (the one the drive latched: the
  demand sent before this feedback, law plus injection, clipped to the drive's current limit);
* ``x``: the measured position [m];
* ``x_ref``: the position demand [m].

**The band.** The position must stay within ``home +/- band_m``. The injected noise is muted
while the measured position is further from home than halfway between the steps and the band's
edge, ``(step_m + band_m) / 2``: the other half is the headroom in which the loop, no longer
disturbed, pulls the actuator back; then the noise resumes. The recorded demand is what was
applied, so muting does not disturb the identification. A plan whose steps do not fit inside the
band is refused.

**Aborts.** The test stops, without a record, when the loop stops (the node went silent or is
handed over for a perturbation test), degrades (it cannot keep its period), or loses feedback
samples (the record needs every sample): `LoopTestRun.abort` says why, and the service records
the failure as for a perturbation test.

The record is ``ema.loop/1`` with ``axis.force_per_unit = Kt 2 pi N / lead`` (Kt the node's own
known value when it sends one, else the reference actuator's), ``gear_ratio`` and
``screw_lead_m`` from the node's constants; its ``test_uid`` is derived from the content, so a
retried upload is idempotent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

import numpy as np
from numpy.typing import NDArray

from actuator.control.loop_experiment import LoopExperiment
from actuator.identification.records import loop_record
from actuator.identification.signals import band_limited_noise
from actuator.model.params import REFERENCE
from gateway.can import NodeIdentity

__all__ = ["LoopTestPlan", "LoopTestRun", "force_per_unit"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LoopTestPlan:
    """The closed-loop identification experiment the gateway runs.

    Parameters
    ----------
    duration_s : float
        Length of the record [s] (the paper's section 4.1: several step periods).
    step_m : float
        Height of the position steps about home [m].
    step_period_s : float
        Time between steps [s].
    noise_rms_a : float
        RMS of the band-limited noise added to the current demand [A].
    noise_bandwidth_hz : float
        Its bandwidth [Hz] (below the Nyquist frequency of the control rate).
    band_m : float
        Half-width of the position band about home [m]; must exceed ``step_m``. The noise is
        muted while the position is further than ``(step_m + band_m) / 2`` from home.
    seed : int
        Seed of the injected noise (the service draws one per test).
    """

    duration_s: float = 10.0
    step_m: float = 0.002
    step_period_s: float = 1.0
    noise_rms_a: float = 0.5
    noise_bandwidth_hz: float = 50.0
    band_m: float = 0.004
    seed: int = 0

    def check(self, rate_hz: float) -> None:
        """Raise ValueError naming the first setting that cannot work at ``rate_hz`` [Hz]."""
        finite = all(
            math.isfinite(v)
            for v in (self.duration_s, self.step_m, self.step_period_s, self.noise_rms_a, self.band_m)
        )
        if not finite:
            raise ValueError("the loop test's settings must be finite numbers")
        if self.duration_s < 4 * self.step_period_s:
            raise ValueError(
                f"the loop test lasts {self.duration_s:g} s, shorter than one step cycle "
                f"(4 x {self.step_period_s:g} s): the axis must move both ways"
            )
        if not self.step_m > 0 or not self.step_period_s > 0:
            raise ValueError("the loop test's step height and period must be positive")
        if self.noise_rms_a < 0:
            raise ValueError(f"the injected noise RMS must not be negative, got {self.noise_rms_a:g} A")
        if not self.band_m > self.step_m:
            raise ValueError(
                f"the loop test's band (+/-{1e3 * self.band_m:g} mm about home) must be wider than its "
                f"steps ({1e3 * self.step_m:g} mm)"
            )
        if not 0 < self.noise_bandwidth_hz < rate_hz / 2:
            raise ValueError(
                f"the injected noise's bandwidth {self.noise_bandwidth_hz:g} Hz must lie between 0 and "
                f"the Nyquist frequency of the control rate ({rate_hz / 2:g} Hz)"
            )

    @property
    def mute_beyond_m(self) -> float:
        """The noise is muted while the position is further than this from home [m]."""
        return 0.5 * (self.step_m + self.band_m)

    def experiment(self, rate_hz: float) -> LoopExperiment:
        """The same experiment as `actuator.loop_experiment.LoopExperiment` (its steps)."""
        return LoopExperiment(
            duration_s=self.duration_s,
            rate_hz=rate_hz,
            step_m=self.step_m,
            step_period_s=self.step_period_s,
            noise_rms_a=self.noise_rms_a,
            noise_bandwidth_hz=self.noise_bandwidth_hz,
        )


def force_per_unit(ident: NodeIdentity) -> float:
    """``Kt 2 pi N / lead`` [N/A]: the force at the load per ampere of current demand.

    Kt is the node's own known value when it sends one (protocol version 2), else the reference
    actuator's; an error in it scales the identified mass and frictions alike.
    """
    c = ident.constants
    kt = ident.known_kt if ident.known_kt is not None else REFERENCE.Kt
    return kt * 2.0 * math.pi * c.gear_ratio / c.screw_lead_m


@dataclass
class LoopTestRun:
    """One closed-loop test in progress on one loop: position demand, injection, recording.

    Parameters
    ----------
    plan : LoopTestPlan
    ident : NodeIdentity
        The node (rate, current limit, constants).
    home_m : float
        The position the steps are about [m].
    started_at : datetime
        UTC time of the first sample (the record's ``started_at``).
    request_id : int or None
        The backend's test request this test answers (None: scheduled).
    """

    plan: LoopTestPlan
    ident: NodeIdentity
    home_m: float
    started_at: datetime
    request_id: int | None = None
    failure: str | None = None
    _experiment: LoopExperiment = field(init=False)
    _noise: Array = field(init=False)
    _demand: list[float] = field(init=False, default_factory=list)
    _x: list[float] = field(init=False, default_factory=list)
    _x_ref: list[float] = field(init=False, default_factory=list)

    def __post_init__(self) -> None:
        rate = self.ident.control_rate_hz
        self.plan.check(rate)
        self._experiment = self.plan.experiment(rate)
        self._noise = band_limited_noise(
            self.n_samples, rate, self.plan.noise_bandwidth_hz, self.plan.noise_rms_a, self.plan.seed
        )

    @property
    def n_samples(self) -> int:
        """Samples in the record."""
        return max(1, round(self.plan.duration_s * self.ident.control_rate_hz))

    @property
    def done(self) -> bool:
        """Every sample recorded."""
        return len(self._x) >= self.n_samples

    @property
    def k(self) -> int:
        """Index of the next sample."""
        return len(self._x)

    def position_demand(self) -> float:
        """The position demand of the next sample [m]: the step sequence about home."""
        t = np.array([self.k / self.ident.control_rate_hz])
        return self.home_m + float(self._experiment.position_demand(t)[0])

    def injection(self, x_meas: float) -> float:
        """The current to add to the law's demand now [A]: the noise, muted near the band's edge."""
        if abs(x_meas - self.home_m) > self.plan.mute_beyond_m:
            return 0.0
        return float(self._noise[min(self.k, self.n_samples - 1)])

    def add(self, acting_a: float, x_meas: float, x_demand: float) -> None:
        """Record one sample: the demand that acted over it [A], the position [m], its demand [m]."""
        self._demand.append(float(acting_a))
        self._x.append(float(x_meas))
        self._x_ref.append(float(x_demand))

    def abort(self, reason: str) -> None:
        """Stop the test without a record (the reason goes to the service's failures)."""
        if self.failure is None:
            self.failure = reason

    def record(self) -> dict[str, Any]:
        """The ``ema.loop/1`` record of the finished test."""
        c = self.ident.constants
        return loop_record(
            self._demand,
            self._x,
            self.ident.control_rate_hz,
            force_per_unit(self.ident),
            x_ref=self._x_ref,
            actuator_id=self.ident.actuator_id,
            started_at=self.started_at,
            gear_ratio=c.gear_ratio,
            screw_lead_m=c.screw_lead_m,
            source="gateway-loop-test",
        )
