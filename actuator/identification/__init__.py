"""Identification: from a perturbation test to the six physical parameters (condition monitoring),
and from closed-loop data to the control model.

The ISO 13374 data-manipulation block. The open-loop path, in the order of the analysis:

- ``signals``, ``perturbation``: the test signal (band-limited noise, PRBS), the test's design
  (`PerturbationDesign`) and a simulated run (`run_test`);
- ``sriv``: SRIV estimation of the transfer functions (Young 1985);
- ``physics``: the algebraic transform between transfer functions and the physical parameters
  (`Closure`: which of Ke, Kt, J are known);
- ``refine``: the maximum-likelihood refinement on the identifiable set, from the SRIV solution;
- ``acceptance``: the rules deciding whether a record supports an estimate;
- ``analysis``: the five steps, record in, estimate out (`analyze`, `AnalysisResult`);
- ``version``: the method's version and settings, stored beside every result;
- ``record_parser``: the one fast reader of ``ema.test/1`` records (`parse_record`, from bytes:
  `parse_record_bytes`; it reads no file);
- ``records``: a record's signals into the analysis (`analyze_record`), a simulation or arrays
  into a record;
- ``experiments``: the paper's condition-monitoring experiments on the simulator.

The closed-loop path (paper, section 4.1): ``closed_loop_model`` (the load model and its discrete
form), ``closed_loop_acceptance`` (its acceptance rules) and ``closed_loop`` (`identify_loop`).

Public names: ``__all__`` below, importable from ``actuator.identification``.
"""

from actuator.identification.acceptance import (
    AcceptanceConfig,
    check_estimate,
    check_raw,
    missing_counts,
    non_physical,
)
from actuator.identification.analysis import AnalysisResult, analyze, fit_percent
from actuator.identification.closed_loop import LoopIdResult, identify_loop
from actuator.identification.closed_loop_acceptance import LoopAcceptance
from actuator.identification.closed_loop_model import (
    LOAD_PARAMETER_NAMES,
    LOAD_PARAMETER_UNITS,
    ema_load_parameters,
    simulate_position,
)
from actuator.identification.experiments import (
    FIT_NAMES,
    WINDING_STEPS,
    ChangeExperiment,
    FitExample,
    change_experiment,
    derive_seeds,
    fit_example,
    friction_experiment,
    winding_experiment,
)
from actuator.identification.perturbation import PerturbationDesign, run_test, split_seed
from actuator.identification.physics import (
    IDENTIFIABLE_NAMES,
    Closure,
    identifiable_from_physical,
    identifiable_from_tf,
    numerical_jacobian,
    physical_jacobian,
    with_coulomb,
)
from actuator.identification.record_parser import (
    parse_record,
    parse_record_bytes,
    parse_record_fast,
    signal_arrays,
)
from actuator.identification.records import (
    analyze_record,
    identify_record,
    loop_record,
    record_from_trajectory,
)
from actuator.identification.refine import Refinement, friction_score, output_sensitivities, refine
from actuator.identification.signals import band_limited_noise, prbs
from actuator.identification.sriv import SrivResult, arx, sriv
from actuator.identification.version import ANALYSIS_VERSION, LEGACY_VERSION, analysis_settings

__all__ = [
    "ANALYSIS_VERSION",
    "FIT_NAMES",
    "IDENTIFIABLE_NAMES",
    "LEGACY_VERSION",
    "LOAD_PARAMETER_NAMES",
    "LOAD_PARAMETER_UNITS",
    "WINDING_STEPS",
    "AcceptanceConfig",
    "AnalysisResult",
    "ChangeExperiment",
    "Closure",
    "FitExample",
    "LoopAcceptance",
    "LoopIdResult",
    "PerturbationDesign",
    "Refinement",
    "SrivResult",
    "analysis_settings",
    "analyze",
    "analyze_record",
    "arx",
    "band_limited_noise",
    "change_experiment",
    "check_estimate",
    "check_raw",
    "derive_seeds",
    "ema_load_parameters",
    "fit_example",
    "fit_percent",
    "friction_experiment",
    "friction_score",
    "identifiable_from_physical",
    "identifiable_from_tf",
    "identify_loop",
    "identify_record",
    "loop_record",
    "missing_counts",
    "non_physical",
    "numerical_jacobian",
    "output_sensitivities",
    "parse_record",
    "parse_record_bytes",
    "parse_record_fast",
    "physical_jacobian",
    "prbs",
    "record_from_trajectory",
    "refine",
    "run_test",
    "signal_arrays",
    "simulate_position",
    "split_seed",
    "sriv",
    "winding_experiment",
    "with_coulomb",
]
