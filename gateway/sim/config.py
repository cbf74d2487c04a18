"""What a simulated node is: its ids, true parameters, health story, sensors, rates and faults
(`NodeConfig`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from actuator.model.drive import SensorFault
from actuator.model.params import (
    REFERENCE_CONSTANTS,
    REFERENCE_LIMITS,
    Constants,
    DriveLimits,
)
from actuator.model.simulate import Quantisation, SensorNoise
from gateway.can import protocol as wire
from gateway.sim.stories import HealthStory, Healthy
from gateway.sim.thermal import ThermalEnvironment

__all__ = ["NodeConfig"]


@dataclass(frozen=True)
class NodeConfig:
    """A simulated actuator.

    Parameters
    ----------
    node_id : int
        0-15, the low nibble of its frame ids.
    serial_number : int
        Its identity; the gateway names it ``EMA-<serial, 4 digits>``.
    story : HealthStory
        True parameters as a function of age (default: a healthy reference actuator).
    age_days : float
        Age at power-up [days].
    ageing_rate : float
        Days of ageing per day of node time (above 1: a story told faster than it happens).
    constants, limits
        Known constants and drive limits (sent in Constants and Identity).
    known_ke : float or None
        A measured Ke [V s/rad] the node reports (Constants.KnownKe), or None.
    known_kt, known_j : float or None
        A measured Kt [N m/A] or J [kg m^2] the node reports (KnownParameters), or None.
    protocol_version : int
        The version its Identity says (1: it sends no KnownParameters frame).
    coulomb_nm : float
        Coulomb friction [N m].
    noise, quantisation, faults
        Sensor noise, ADC rounding, sensor faults (times in node time [s]).
    control_rate_hz : float
        Rate of feedback in Voltage/Current mode [Hz].
    seed : int
        Seed of the sensor noise.
    thermal : ThermalEnvironment or None
        Ambient cycle, self-heating and temperature sensor (`gateway.sim.thermal`): the story's
        parameters are at 20 C and a test runs at the winding temperature, which the node sends
        in its Temperature frame (1 Hz and at each test's start). None: no sensor, no frame.
    """

    node_id: int
    serial_number: int
    story: HealthStory = field(default_factory=Healthy)
    age_days: float = 0.0
    ageing_rate: float = 1.0
    constants: Constants = REFERENCE_CONSTANTS
    limits: DriveLimits = REFERENCE_LIMITS
    known_ke: float | None = None
    known_kt: float | None = None
    known_j: float | None = None
    protocol_version: int = wire.PROTOCOL_VERSION
    coulomb_nm: float = 0.0
    noise: SensorNoise | None = field(default_factory=SensorNoise)
    quantisation: Quantisation | None = None
    faults: tuple[SensorFault, ...] = ()
    control_rate_hz: float = 1000.0
    heartbeat_period_s: float = 0.1
    seed: int = 0
    thermal: ThermalEnvironment | None = None

    @property
    def actuator_id(self) -> str:
        """The name the gateway will give it."""
        return wire.actuator_id(self.serial_number)

    def __post_init__(self) -> None:
        if not 0 <= self.node_id < wire.MAX_NODES:
            raise ValueError(f"node_id must be 0..{wire.MAX_NODES - 1}, got {self.node_id}")
