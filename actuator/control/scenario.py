"""Closed-loop scenarios run in simulated time: `run_scenario` and its CSV columns.

A scenario is a plant (how the true actuator differs from the design model), a position demand,
the control specification, whether FDIA accommodates, and sensor faults. `run_scenario` drives the
same `actuator.control.loop.ControlStep` the gateway runs, against the simulated drive
(`actuator.model.drive.Drive`), one control step per sample, and returns the scenario CSV columns.
Everything is seeded: the same scenario gives the same numbers.

``[control] design_model = "identified"`` first runs a perturbation test on the true plant
(`actuator.identification.perturbation.run_test`), estimates it with
`actuator.identification.analysis.analyze`, and designs the PIP gains and the observers from the
estimate; ``"nominal"`` designs from the reference actuator.

The scenario file and its validation are `actuator.control.scenario_file`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from actuator.control.fdia_design import FdiaConfig
from actuator.control.loop import ControlStep, LoopDesign, design_from_estimate, design_loop
from actuator.control.scenario_file import Scenario, ScenarioError, setpoint_value
from actuator.identification.analysis import AnalysisResult, analyze
from actuator.identification.perturbation import run_test
from actuator.model.drive import CurrentLoop, Drive
from actuator.model.params import (
    REFERENCE_CONSTANTS,
    REFERENCE_LIMITS,
)
from actuator.model.simulate import Quantisation, SensorNoise

__all__ = ["CSV_COLUMNS", "ScenarioResult", "identify", "run_scenario", "scenario_design"]

Array = NDArray[np.float64]

CSV_COLUMNS: tuple[str, ...] = (
    "t",
    "x_demand",
    "x_true",
    "x_meas",
    "x_used",
    "w_true",
    "w_meas",
    "w_used",
    "i_true",
    "i_meas",
    "i_used",
    "i_demand",
    "fault_current",
    "fault_velocity",
    "fault_position",
)
"""The scenario CSV's columns (docs/control.md), in order."""

_EXTRA_COLUMNS: tuple[str, ...] = (
    "i_hat",
    "w_hat",
    "x_hat",
    "residual_current",
    "residual_velocity",
    "residual_position",
    "threshold_current",
    "threshold_velocity",
    "threshold_position",
    "unisolated",
    "stat_c",
    "stat_k",
    "stat_v",
    "stat_p",
    "z_c",
    "z_k",
    "z_v",
    "z_p",
)


# --- running -----------------------------------------------------------------------------------


@dataclass
class ScenarioResult:
    """The outcome of a scenario run.

    Attributes
    ----------
    columns : dict of str to ndarray
        The scenario CSV columns (`CSV_COLUMNS`), one row per control step, plus the extra
        columns of the live view (reconstructions, residuals, thresholds, test statistics).
    design : LoopDesign
        The design the loop ran with.
    identification : AnalysisResult or None
        The estimate behind an ``identified`` design.
    step_seconds : ndarray or None
        Compute time of each control step [s], when a clock was given.
    """

    columns: dict[str, Array]
    design: LoopDesign
    identification: AnalysisResult | None = None
    step_seconds: Array | None = None

    def csv_columns(self) -> dict[str, Array]:
        """Only the contract's columns, in order."""
        return {k: self.columns[k] for k in CSV_COLUMNS}


def _fdia_config(s: Scenario) -> FdiaConfig:
    if s.noise > 0:
        noise = s.sensor_noise
        if s.quantise:  # rounding to a step q adds the variance q^2 / 12
            q = Quantisation()
            noise = SensorNoise(
                *(
                    math.sqrt(sd**2 + (lsb or 0.0) ** 2 / 12)
                    for sd, lsb in ((noise.i, q.i), (noise.w, q.w), (noise.x, q.x))
                )
            )
        return FdiaConfig(noise=noise, current_loop_tau_s=1.0 / (2.0 * math.pi * s.current_loop_hz))
    # Noise-free readings: the bank still needs a scale for its residuals, and a reading that never
    # changes at rest is then healthy, so the frozen-reading check is off.
    return FdiaConfig(
        noise=SensorNoise().scaled(0.01),
        current_loop_tau_s=1.0 / (2.0 * math.pi * s.current_loop_hz),
        frozen_samples=0,
    )


def identify(s: Scenario) -> AnalysisResult:
    """Run and analyse a perturbation test on the scenario's true plant (seeded by the scenario)."""
    seed = int(np.random.SeedSequence([s.seed, 7]).generate_state(1)[0])
    traj = run_test(
        s.plant,
        rate_hz=s.rate_hz,
        seed=seed,
        noise=s.sensor_noise,
        quantisation=Quantisation() if s.quantise else None,
        coulomb_nm=s.coulomb_nm,
    )
    return analyze(
        traj.u,
        traj.i,
        traj.w,
        s.rate_hz,
        supply_v=REFERENCE_LIMITS.supply_v,
        current_limit_a=REFERENCE_LIMITS.current_limit_a,
    )


def scenario_design(s: Scenario) -> tuple[LoopDesign, AnalysisResult | None]:
    """The loop design of a scenario: from the reference actuator, or from an identified estimate.

    Raises
    ------
    ScenarioError
        If the perturbation test of an ``identified`` design is refused by the analysis.
    """
    spec: dict[str, Any] = {
        "dt": 1.0 / s.rate_hz,
        "wn_hz": s.wn_hz,
        "zeta": s.zeta,
        "third_pole_factor": s.third_pole_factor,
        "constants": REFERENCE_CONSTANTS,
        "limits": REFERENCE_LIMITS,
    }
    if s.design_model == "nominal":
        return design_loop(s.nameplate, fdia=_fdia_config(s), **spec), None
    estimate = identify(s)
    if not estimate.accepted:
        raise ScenarioError(
            "[control] design_model = 'identified': the perturbation test was refused: "
            + "; ".join(estimate.reasons)
        )
    design = design_from_estimate(estimate.parameters, estimate.std, fdia=_fdia_config(s), **spec)
    return design, estimate


def run_scenario(
    s: Scenario,
    *,
    progress: Callable[[float], None] | None = None,
    clock: Callable[[], float] | None = None,
) -> ScenarioResult:
    """Run a scenario in simulated time.

    Parameters
    ----------
    s : Scenario
        From `parse_scenario`.
    progress : callable, optional
        Called with the fraction done (0 to 1) about a hundred times during the run.
    clock : callable, optional
        A clock [s] (e.g. ``time.perf_counter``) to time each control step; it does not affect
        the results.

    Returns
    -------
    ScenarioResult
    """
    design, estimate = scenario_design(s)
    drive = Drive(
        s.plant,
        rate_hz=s.rate_hz,
        nameplate=s.nameplate,
        current_loop=CurrentLoop(bandwidth_hz=s.current_loop_hz),
        coulomb_nm=s.coulomb_nm,
        noise=s.sensor_noise if s.noise > 0 else None,
        quantisation=Quantisation() if s.quantise else None,
        faults=s.faults,
        seed=s.seed,
    )
    loop = ControlStep(design, accommodate=s.fdia_enabled)
    n = max(1, round(s.duration_s * s.rate_hz))
    cols = {k: np.zeros(n) for k in (*CSV_COLUMNS, *_EXTRA_COLUMNS)}
    timing = np.zeros(n) if clock is not None else None
    every = max(1, n // 100)
    for k in range(n):
        reading = drive.read()
        x_d = setpoint_value(s.setpoint, reading.t)
        t0 = clock() if clock is not None else 0.0
        out = loop.step(reading.i, reading.w, reading.x, x_d)
        if timing is not None and clock is not None:
            timing[k] = clock() - t0
        _record(cols, k, reading.t, x_d, drive, reading, out)
        drive.step(out.i_demand)
        if progress is not None and (k + 1) % every == 0:
            progress((k + 1) / n)
    return ScenarioResult(cols, design, estimate, timing)


def _record(cols: dict[str, Array], k: int, t: float, x_d: float, drive: Drive, r: Any, out: Any) -> None:
    f = out.fdia
    row = (
        t,
        x_d,
        drive.x,
        r.x,
        f.x_used,
        drive.w,
        r.w,
        f.w_used,
        drive.i,
        r.i,
        f.i_used,
        out.i_demand,
        float(f.fault_current),
        float(f.fault_velocity),
        float(f.fault_position),
        f.i_hat,
        f.w_hat,
        f.x_hat,
        f.residual_current,
        f.residual_velocity,
        f.residual_position,
        f.threshold_current,
        f.threshold_velocity,
        f.threshold_position,
        float(f.unisolated),
        *f.statistics,
        *f.z,
    )
    for name, value in zip(cols, row, strict=True):
        cols[name][k] = value
