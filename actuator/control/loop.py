"""One control step of the position loop: the observer bank, then the PIP law, on one actuator.

`ControlStep` is the single piece of loop code: the scenario runner drives it in simulated time
and the gateway drives it in wall-clock time over CAN, once per sample, with the three readings and
the position demand. It never reads a clock; the sample period is the one it was designed for.

`ControlStep.redesign` re-tunes the PIP gains and the observers from new physical parameters (the
latest condition-monitoring estimate) without a bump: the incremental law carries its last demand
over, and the observers keep their states and flags.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

from actuator.control.fdia_bank import FdiaStep, ObserverBank
from actuator.control.fdia_design import FdiaConfig, FdiaDesign, design_fdia, model_error_from_estimate
from actuator.control.pip import PipController, PipDesign, design_pip
from actuator.model.params import (
    REFERENCE_CONSTANTS,
    REFERENCE_LIMITS,
    Constants,
    DriveLimits,
    PhysicalParams,
)

__all__ = ["ControlStep", "LoopDesign", "LoopOutput", "design_from_estimate", "design_loop"]


@dataclass(frozen=True)
class LoopDesign:
    """The PIP gains and the observer bank designed from one set of physical parameters.

    Attributes
    ----------
    params : PhysicalParams
        The design model [SI].
    pip : PipDesign
    fdia : FdiaDesign
    """

    params: PhysicalParams
    pip: PipDesign
    fdia: FdiaDesign


def design_loop(
    params: PhysicalParams,
    *,
    dt: float = 1e-3,
    wn_hz: float = 2.0,
    zeta: float = 0.5,
    third_pole_factor: float = 10.0,
    constants: Constants = REFERENCE_CONSTANTS,
    limits: DriveLimits = REFERENCE_LIMITS,
    fdia: FdiaConfig | None = None,
) -> LoopDesign:
    """Design the PIP controller and the observer bank from physical parameters.

    Parameters
    ----------
    params : PhysicalParams
        Design model [SI].
    dt : float
        Sample period [s].
    wn_hz, zeta, third_pole_factor : float
        Closed-loop specification (see `actuator.control.pip.design_pip`).
    constants, limits
        Known constants and drive limits.
    fdia : FdiaConfig, optional
        Sensor noise and tuning of the observer bank.
    """
    pip = design_pip(
        params,
        dt=dt,
        wn_hz=wn_hz,
        zeta=zeta,
        third_pole_factor=third_pole_factor,
        constants=constants,
        current_limit_a=limits.current_limit_a,
    )
    bank = design_fdia(params, dt=dt, constants=constants, limits=limits, config=fdia)
    return LoopDesign(params, pip, bank)


def design_from_estimate(
    parameters: Mapping[str, float],
    std: Mapping[str, float],
    *,
    fdia: FdiaConfig | None = None,
    **spec: Any,
) -> LoopDesign:
    """Design from a condition-monitoring estimate (the analysis result's ``parameters`` and ``std``).

    The PIP gains and the observers come from the estimated parameters; the observers' allowance on
    Kt/J narrows to the estimate's uncertainty
    (`actuator.control.fdia_design.model_error_from_estimate`), while D/J and the electrical
    parameters keep the base allowance (an estimated D is the equivalent viscous friction when
    there is Coulomb friction).

    Parameters
    ----------
    parameters, std : mapping
        ``{R, L, D, J, Kt, Ke}`` and their standard deviations [SI].
    fdia : FdiaConfig, optional
        Base configuration of the bank (sensor noise, tuning).
    **spec
        Passed to `design_loop` (``dt``, ``wn_hz``, ``zeta``, ``third_pole_factor``, ``constants``,
        ``limits``).
    """
    base = fdia or FdiaConfig()
    config = replace(
        base,
        model_error=model_error_from_estimate(dict(parameters), dict(std)),
        friction_error=base.model_error if base.friction_error is None else base.friction_error,
        electrical_error=base.model_error if base.electrical_error is None else base.electrical_error,
    )
    return design_loop(PhysicalParams(**parameters), fdia=config, **spec)


@dataclass(slots=True)
class LoopOutput:
    """The result of one control step.

    Attributes
    ----------
    i_demand : float
        Current demand to send to the drive [A], within the current limit.
    fdia : FdiaStep
        Used signals, reconstructions, residuals, thresholds and flags.
    """

    i_demand: float
    fdia: FdiaStep


class ControlStep:
    """Observer bank plus incremental PIP law for one actuator, one sample per `step` call.

    Parameters
    ----------
    design : LoopDesign
        From `design_loop`.
    accommodate : bool
        Feed reconstructed signals to the controller while a sensor is flagged (detection runs
        either way).
    demand_delay : {0, 1}
        Samples between a reading and the moment its demand acts. 0: the demand computed from
        sample k acts from sample k on (the scenario runner's drive). 1: it acts from sample k+1
        (a drive on a bus latches each demand at its next sample), so the observers are told
        that the demand of sample k-1 acts over the coming interval.

    Examples
    --------
    >>> from actuator.model.params import REFERENCE
    >>> loop = ControlStep(design_loop(REFERENCE))
    >>> out = loop.step(0.0, 0.0, 0.0, 0.001)  # at rest, 1 mm demanded
    >>> round(out.i_demand, 3)  # the integral gain times the error, at the first sample
    0.466
    """

    def __init__(self, design: LoopDesign, *, accommodate: bool = True, demand_delay: int = 0) -> None:
        if demand_delay not in (0, 1):
            raise ValueError(f"demand_delay must be 0 or 1 sample, got {demand_delay}")
        self.design = design
        self.pip = PipController(design.pip)
        self.bank = ObserverBank(design.fdia, accommodate=accommodate)
        self.demand_delay = demand_delay
        self._acting = 0.0  # with a delay: the demand acting over the coming interval [A]

    @property
    def dt(self) -> float:
        """Sample period the loop is designed for [s]."""
        return self.design.pip.dt

    def step(
        self, i_meas: float, w_meas: float, x_meas: float, x_demand: float, acting: float | None = None
    ) -> LoopOutput:
        """One sample: readings [A, rad/s, m] and position demand [m] -> current demand and FDIA.

        ``acting`` [A], when the caller knows it, is the demand the drive applies from this
        sample to the next (with a delay, a demand that came late leaves the one before it
        acting for another sample); the observers predict with it.
        """
        f = self.bank.update(i_meas, w_meas, x_meas)
        u = self.pip.step(f.w_used, f.x_used, x_demand)
        if acting is not None:
            self.bank.set_demand(acting)
        elif self.demand_delay:
            self.bank.set_demand(self._acting)
            self._acting = u
        else:
            self.bank.set_demand(u)
        return LoopOutput(u, f)

    @property
    def fdia_suspended(self) -> bool:
        """Whether the observer bank's decisions are suspended (`suspend_fdia`)."""
        return self.bank.suspended

    def suspend_fdia(self, suspended: bool) -> None:
        """Suspend (True) or resume the observer bank's decisions: while suspended no sensor flag
        is raised or cleared and no test takes evidence; the observers, the reconstructions of
        sensors already flagged and the law run on. For a loop that cannot keep its period;
        `reset` before resuming, so that the observers start again on the readings."""
        self.bank.suspended = suspended

    def redesign(self, design: LoopDesign) -> None:
        """Re-tune gains and observers from a new design; demand, states and flags carry over."""
        if design.pip.dt != self.design.pip.dt:
            raise ValueError(
                f"the new design is for dt={design.pip.dt}, the loop runs at {self.design.pip.dt}"
            )
        self.design = design
        self.pip.retune(design.pip)
        self.bank.redesign(design.fdia)

    def reset(self, demand: float = 0.0) -> None:
        """Start again with no flags, the law from ``demand`` [A]: 0 from rest; the demand acting
        now for a restart while the drive follows the last one (no bump)."""
        self.pip.reset(demand)
        self.bank.reset()
        self.bank.set_demand(demand)  # what the drive applied up to the first sample
        self._acting = demand
