"""What the live loops are told: which actuators (`parse_selection`), the profile and the
specification (`LoopConfig`), the deadline-health limits (`HealthLimits`), and the interfaces of
what they talk to (`EstimateSource`, `LoopView`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Protocol

from actuator.control import Setpoint
from actuator.control.loop import LoopOutput
from contract.vocabulary import ACTUATOR_ID_MAX, ACTUATOR_ID_RE
from gateway.can import NodeIdentity
from gateway.can import protocol as wire

__all__ = ["Estimate", "EstimateSource", "HealthLimits", "LoopConfig", "LoopView", "parse_selection"]


def parse_selection(text: str) -> tuple[str, ...]:
    """Parse ``--closed-loop``: ``all``, or a comma list of actuator ids (EMA-0001) and node ids (0-15).

    Raises
    ------
    ValueError
        Naming the item that is neither.
    """
    items = tuple(s.strip() for s in text.split(",") if s.strip())
    if not items:
        raise ValueError("--closed-loop needs 'all' or a list such as EMA-0001,EMA-0002 or 0,1")
    if items == ("all",):
        return items
    if "all" in items:
        raise ValueError("--closed-loop 'all' stands alone: give 'all' or a list of ids, not both")
    for s in items:
        # Digits name a node; anything else must be an actuator id by the contract's one rule.
        is_node = s.isdigit() and 0 <= int(s) < wire.MAX_NODES
        is_id = not s.isdigit() and len(s) <= ACTUATOR_ID_MAX and ACTUATOR_ID_RE.match(s) is not None
        if not (is_node or is_id):
            raise ValueError(
                f"--closed-loop item {s!r} is neither an actuator id like EMA-0001 (1-{ACTUATOR_ID_MAX} "
                f"of A-Z a-z 0-9 . _ : -) nor a node id 0-{wire.MAX_NODES - 1} (or give 'all')"
            )
    return items


@dataclass(frozen=True)
class HealthLimits:
    """The deadline-health rule of a loop, in samples of the drive's control clock.

    A loop is **degraded** as soon as, when a step starts, more than ``degrade_missed`` of the
    last ``window`` samples missed their deadline, or the feedback of this step has waited more
    than ``degrade_wait_s`` (half the drive's 100 ms demand watchdog: the drive has run that long
    on a stale demand). It **recovers** once it has been degraded for ``recover_samples`` samples
    and, over the last ``recover_samples`` samples, at most ``recover_missed`` of them missed their
    deadline and no feedback waited more than ``recover_wait_s``.

    A sample misses its deadline when its demand left more than one period after its feedback,
    when a newer feedback was already waiting (no demand sent), when the next feedback arrived
    before it left, or when its feedback never came (a gap in the drive's sample counter).

    Parameters
    ----------
    window : int
        Samples over which the missed fraction is taken to degrade [samples].
    degrade_missed : float
        Missed fraction over ``window`` above which the loop degrades.
    degrade_wait_s : float
        A feedback that waited longer than this for its step degrades the loop at once [s].
    recover_samples : int
        The recovery window [samples].
    recover_missed : float
        Largest missed fraction over the recovery window to recover.
    recover_wait_s : float
        Longest wait of a feedback over the recovery window to recover [s].
    degrade : bool
        False: the loop measures its health but never degrades (the loop as it was before it had
        a degraded mode, for comparison).
    """

    window: int = 200
    degrade_missed: float = 0.2
    degrade_wait_s: float = 0.05
    recover_samples: int = 500
    recover_missed: float = 0.05
    recover_wait_s: float = 0.02
    degrade: bool = True

    def __post_init__(self) -> None:
        if self.window < 1 or self.recover_samples < 1:
            raise ValueError("the health windows must hold at least one sample")
        if not (0.0 <= self.recover_missed <= self.degrade_missed < 1.0):
            raise ValueError("need 0 <= recover_missed <= degrade_missed < 1")
        if not (0.0 < self.recover_wait_s <= self.degrade_wait_s):
            raise ValueError("need 0 < recover_wait_s <= degrade_wait_s")


@dataclass(frozen=True)
class LoopConfig:
    """How the live loops run.

    Parameters
    ----------
    select : tuple of str
        ``("all",)`` or actuator ids and node ids (see `parse_selection`).
    setpoint : Setpoint
        The position profile, about ``home`` [m, s].
    home_m : float
        Operating position the loop returns to after engaging [m].
    return_speed_m_s : float
        Speed of that return [m/s].
    wn_hz, zeta, third_pole_factor : float
        Closed-loop specification (`actuator.control.pip.design_pip`).
    accommodate : bool
        Feed reconstructions to the controller while a sensor is flagged.
    estimate_poll_s : float
        How often to ask the backend for each actuator's latest accepted estimate [s].
    report_every_s : float
        Period of the timing lines in the log [s].
    feedback_timeout_s : float
        A running loop without feedback this long is stopped [s].

    engage_timeout_s : float
        An engaged node that sends no feedback this long is given up on (tried again later) [s].
    health : HealthLimits
        When the loop declares itself degraded, and when it recovers (`DeadlineHealth`).
    design_from : {"tests", "loop-tests"}
        What a re-design follows: the latest accepted condition-monitoring estimate (the six
        parameters of a perturbation test), or the latest accepted closed-loop identification
        (J, D and Kt at the motor from its mass, viscous friction and force per ampere; R, L, Ke
        the nameplate's: `actuator.control.loop_model`).
    """

    select: tuple[str, ...] = ("all",)
    setpoint: Setpoint = field(default_factory=Setpoint)
    home_m: float = 0.0
    return_speed_m_s: float = 0.005
    wn_hz: float = 2.0
    zeta: float = 0.5
    third_pole_factor: float = 10.0
    accommodate: bool = True
    estimate_poll_s: float = 5.0
    report_every_s: float = 10.0
    feedback_timeout_s: float = 0.05
    engage_timeout_s: float = 0.5
    health: HealthLimits = field(default_factory=HealthLimits)
    design_from: str = "tests"

    def selects(self, ident: NodeIdentity) -> bool:
        """Whether this actuator runs in closed loop."""
        return (
            self.select == ("all",) or ident.actuator_id in self.select or str(ident.node_id) in self.select
        )


@dataclass(frozen=True)
class Estimate:
    """An accepted estimate to design the loop from: its test, the parameters and their std [SI].

    A condition-monitoring estimate has the six ``parameters``; a closed-loop identification
    (``ema.loop/1``) has the four ``load`` parameters, their ``load_std`` and ``force_per_unit``
    [N/A] instead (and empty ``parameters``): `actuator.control.loop_model` turns them into a
    design model with the actuator's constants.
    """

    test_uid: str
    parameters: Mapping[str, float]
    std: Mapping[str, float]
    load: Mapping[str, float] | None = None
    load_std: Mapping[str, float] | None = None
    force_per_unit: float | None = None


class EstimateSource(Protocol):
    """Where the latest accepted estimates come from (`gateway.service.uploader.Backend`)."""

    def latest_estimate(self, actuator_id: str) -> Estimate | None:
        """The newest accepted estimate of an actuator, or None."""
        ...

    def latest_loop_estimate(self, actuator_id: str) -> Estimate | None:
        """The newest accepted closed-loop identification of an actuator, or None."""
        ...


class LoopView(Protocol):
    """What the loops send to the live view (`live_view.process.RerunProcess`, `RerunView`)."""

    def add_actuator(self, actuator: str) -> None:
        """Give the actuator its tab."""
        ...

    def record(
        self, actuator: str, t: float, x_demand: float, reading: tuple[float, float, float], out: LoopOutput
    ) -> None:
        """One control step."""
        ...

    def record_timing(
        self, actuator: str, t: float, period_s: float, lateness_s: float, compute_s: float
    ) -> None:
        """The timing of one step."""
        ...

    def event(self, actuator: str, t: float, text: str, level: str = "INFO") -> None:
        """A text event."""
        ...
