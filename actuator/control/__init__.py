"""Position control: the PIP controller, sensor-fault tolerance (FDIA) and the closed loop.

- ``pip``: Proportional-Integral-Plus control designed from the common model (paper, 4.2);
- ``fdia_design``: the bank of observers for sensor fault detection, isolation and accommodation
  (paper, 5): the scheme, its gains and thresholds (`design_fdia`);
- ``fdia_bank``: that bank at run time, one step per sample (`ObserverBank`, `FdiaStep`);
- ``fdia_detectors``: the bank's CUSUMs and liveness counts (internal to the bank);
- ``loop``: one control step, observer bank then PIP law, on one actuator (`ControlStep`), and its
  design from an estimate (`design_from_estimate`); the gateway runs exactly this step;
- ``loop_experiment``: the paper's closed-loop experiment on the simulator;
- ``loop_model``: a closed-loop identification's load model back at the motor, for a design
  (`motor_parameters_from_load`);
- ``scenario_file``: the scenario file of ``ema scenario`` and its validation (`parse_scenario`);
- ``scenario``: a scenario run in simulated time against the simulated drive (`run_scenario`).

Public names: ``__all__`` below, importable from ``actuator.control``.
"""

from actuator.control.fdia_bank import FdiaStep, ObserverBank
from actuator.control.fdia_design import (
    FdiaConfig,
    FdiaDesign,
    Gains,
    design_fdia,
    kalman_gains,
    model_error_from_estimate,
)
from actuator.control.loop import ControlStep, LoopDesign, LoopOutput, design_from_estimate, design_loop
from actuator.control.loop_experiment import (
    LoopExperiment,
    LoopRecord,
    effective_load_parameters,
    run_loop_experiment,
)
from actuator.control.loop_model import motor_parameters_from_load
from actuator.control.pip import (
    PipController,
    PipDesign,
    augmented_model,
    design_pip,
    desired_poles,
    place_poles,
    speed_position_model,
    step_metrics,
)
from actuator.control.scenario import CSV_COLUMNS, ScenarioResult, identify, run_scenario, scenario_design
from actuator.control.scenario_file import Scenario, ScenarioError, Setpoint, parse_scenario, setpoint_value

__all__ = [
    "CSV_COLUMNS",
    "ControlStep",
    "FdiaConfig",
    "FdiaDesign",
    "FdiaStep",
    "Gains",
    "LoopDesign",
    "LoopExperiment",
    "LoopOutput",
    "LoopRecord",
    "ObserverBank",
    "PipController",
    "PipDesign",
    "Scenario",
    "ScenarioError",
    "ScenarioResult",
    "Setpoint",
    "augmented_model",
    "design_fdia",
    "design_from_estimate",
    "design_loop",
    "design_pip",
    "desired_poles",
    "effective_load_parameters",
    "identify",
    "kalman_gains",
    "model_error_from_estimate",
    "motor_parameters_from_load",
    "parse_scenario",
    "place_poles",
    "run_loop_experiment",
    "run_scenario",
    "scenario_design",
    "setpoint_value",
    "speed_position_model",
    "step_metrics",
]
