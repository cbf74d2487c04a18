"""The model of an electro-mechanical actuator: its parameters, the common state-space model, the
simulator and the drive. Everything else in ``actuator`` is built on these.

- ``params``: the six physical parameters (`PhysicalParams`, `PARAMETER_NAMES`), the known constants,
  the drive limits and the reference actuator (`REFERENCE`);
- ``statespace``: the continuous state space, the exact ZOH discretisation (`zoh`) and the
  continuous and discrete transfer functions;
- ``simulate``: the open-loop simulator of a perturbation test (ZOH voltage input, drive limits,
  Coulomb friction, sensor noise, ADC quantisation);
- ``drive``: the plant seen by the position loop (`Drive`, the drive's own PI current loop) and the
  sensor faults that can be injected into it (`SensorFault`, `FAULT_KINDS`);
- ``thermal``: the temperature law of the parameters (copper, NdFeB), referral to 20 C and the
  coefficients from a unit's history.

Units are SI throughout. Public names: ``__all__`` below, importable from ``actuator.model``.
"""

from actuator.model.drive import (
    FAULT_KINDS,
    SENSORS,
    CurrentLoop,
    Drive,
    FaultKind,
    Reading,
    Sensor,
    SensorChannel,
    SensorFault,
    fault_magnitude,
)
from actuator.model.params import (
    PARAMETER_NAMES,
    PARAMETER_UNITS,
    REFERENCE,
    REFERENCE_CONSTANTS,
    REFERENCE_LIMITS,
    Constants,
    DriveLimits,
    PhysicalParams,
)
from actuator.model.simulate import Quantisation, SensorNoise, Trajectory, simulate
from actuator.model.statespace import (
    ContinuousTF,
    DiscreteTF,
    continuous_tf,
    discrete_tf,
    electromechanical_ss,
    identifiable_ss,
    inverse_zoh,
    state_space,
    zoh,
)
from actuator.model.thermal import (
    ALPHA_COPPER,
    BETA_NDFEB,
    COEFFICIENT_RANGES,
    DEFAULT_TEMPERATURE_STD_K,
    FAR_REL,
    FAR_Z,
    MIN_SPAN_K,
    MIN_TESTS,
    T_REF_C,
    TEMPERATURE_RANGE_C,
    CoefficientEstimate,
    Thermal,
    at_temperature,
    estimate_coefficients,
    refer,
)

__all__ = [
    "ALPHA_COPPER",
    "BETA_NDFEB",
    "COEFFICIENT_RANGES",
    "DEFAULT_TEMPERATURE_STD_K",
    "FAR_REL",
    "FAR_Z",
    "FAULT_KINDS",
    "MIN_SPAN_K",
    "MIN_TESTS",
    "PARAMETER_NAMES",
    "PARAMETER_UNITS",
    "REFERENCE",
    "REFERENCE_CONSTANTS",
    "REFERENCE_LIMITS",
    "SENSORS",
    "TEMPERATURE_RANGE_C",
    "T_REF_C",
    "CoefficientEstimate",
    "Constants",
    "ContinuousTF",
    "CurrentLoop",
    "DiscreteTF",
    "Drive",
    "DriveLimits",
    "FaultKind",
    "PhysicalParams",
    "Quantisation",
    "Reading",
    "Sensor",
    "SensorChannel",
    "SensorFault",
    "SensorNoise",
    "Thermal",
    "Trajectory",
    "at_temperature",
    "continuous_tf",
    "discrete_tf",
    "electromechanical_ss",
    "estimate_coefficients",
    "fault_magnitude",
    "identifiable_ss",
    "inverse_zoh",
    "refer",
    "simulate",
    "state_space",
    "zoh",
]
