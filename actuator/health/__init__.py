"""Health of one actuator from its history of estimates: the ISO 13374 blocks after the analysis.

Pure functions on plain dataclasses: the backend stores the tests and calls these; nothing here
does I/O. In the order of the blocks:

- ``thresholds``: the watch and alarm thresholds per parameter, the detector settings, statuses and
  fault families (`Thresholds`, `FAULT_FAMILIES`);
- ``detection`` (state detection): the baseline (`form_baseline`) and each later test's change
  against it, per parameter, in % and in units of the combined uncertainty;
- ``cusum``: the CUSUM detectors that turn those changes into levels, with their run lengths and
  false-signal rates (`cusum_update`, `cusum_arl`, `false_signal_rate`);
- ``assessment`` (health assessment): the level of each parameter and the status of the actuator,
  the parameters to blame and the fault they suggest (`assess_test`, `assess_series`);
- ``prognosis`` (prognostics): the time to alarm of each parameter from its trend
  (`project_time_to_alarm`, `forecast_parameter`);
- ``like_units``: statistics across like units of a fleet (robust scale, outliers, a fleet
  baseline for a unit that has none of its own);
- ``loop_trend``: the same baseline and CUSUM levels for the four load parameters of the
  closed-loop identification (`assess_loop_series`; the offset is trended, not judged).

Parameters are the six symbols of `actuator.model.params.PARAMETER_NAMES` in SI units; changes are
in percent of the baseline value; times are epoch seconds [s]. A test may have a subset of them (a
current-driven test: D and J): each parameter's baseline is formed from the first tests that have
it, only the parameters a test has are assessed, and the others keep their last health in its
point (``role`` ``carried``), so that the status stays whole.

Public names: everything in ``__all__`` below, importable from ``actuator.health``.
"""

from actuator.health.assessment import SeriesHealth, assess_series, assess_test, blame_and_faults, summarise
from actuator.health.cusum import DetectorState, cusum_arl, cusum_update, false_signal_rate
from actuator.health.detection import Baseline, ParameterHealth, PointHealth, TestEstimate, form_baseline
from actuator.health.like_units import (
    MIN_SCALE_REL,
    MIN_UNITS,
    OUTLIER_Z,
    ParameterDistribution,
    distribution,
    fleet_baseline,
    outliers,
    robust_scale,
    robust_z,
    unit_value,
)
from actuator.health.loop_trend import (
    LOOP_FAULT_FAMILIES,
    LOOP_MONITORED,
    LOOP_PARAMETERS,
    LoopBaseline,
    LoopPoint,
    LoopThresholds,
    assess_loop_series,
    form_loop_baseline,
)
from actuator.health.prognosis import (
    FORECAST_STATES,
    Forecast,
    Projection,
    forecast_parameter,
    project_time_to_alarm,
)
from actuator.health.thresholds import (
    DEFAULT_ALARM_PCT,
    DEFAULT_WATCH_PCT,
    FAULT_DESCRIPTIONS,
    FAULT_FAMILIES,
    LEVELS,
    PCT_MAX,
    SETTING_RANGES,
    STATUSES,
    Thresholds,
)

__all__ = [
    "DEFAULT_ALARM_PCT",
    "DEFAULT_WATCH_PCT",
    "FAULT_DESCRIPTIONS",
    "FAULT_FAMILIES",
    "FORECAST_STATES",
    "LEVELS",
    "LOOP_FAULT_FAMILIES",
    "LOOP_MONITORED",
    "LOOP_PARAMETERS",
    "MIN_SCALE_REL",
    "MIN_UNITS",
    "OUTLIER_Z",
    "PCT_MAX",
    "SETTING_RANGES",
    "STATUSES",
    "Baseline",
    "DetectorState",
    "Forecast",
    "LoopBaseline",
    "LoopPoint",
    "LoopThresholds",
    "ParameterDistribution",
    "ParameterHealth",
    "PointHealth",
    "Projection",
    "SeriesHealth",
    "TestEstimate",
    "Thresholds",
    "assess_loop_series",
    "assess_series",
    "assess_test",
    "blame_and_faults",
    "cusum_arl",
    "cusum_update",
    "distribution",
    "false_signal_rate",
    "fleet_baseline",
    "forecast_parameter",
    "form_baseline",
    "form_loop_baseline",
    "outliers",
    "project_time_to_alarm",
    "robust_scale",
    "robust_z",
    "summarise",
    "unit_value",
]
