"""The scenario file of ``ema scenario``: its model (`Scenario`, `Setpoint`), validated from the
parsed TOML with one-line errors (`parse_scenario`, `ScenarioError`).

Keys beyond the basic scenario (all optional): ``[plant] nameplate`` (absolute parameters of the design
model, SI; default the reference actuator: the true plant is the nameplate times ``scale``),
``[plant] noise`` (multiple of the reference sensor noise, default 1), ``[plant] quantise`` (round
the readings to 12-bit ADC steps, default false), ``[plant] current_loop_hz`` (default 500),
``[setpoint] offset_m`` (default 0), ``[control] third_pole_factor`` (default 10). This module does
no I/O: the caller parses the file (``tomllib``) and writes the CSV.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

from actuator.model.drive import FAULT_KINDS, SENSORS, CurrentLoop, SensorFault, fault_magnitude
from actuator.model.params import (
    PARAMETER_NAMES,
    REFERENCE,
    PhysicalParams,
)
from actuator.model.simulate import SensorNoise

__all__ = ["Scenario", "ScenarioError", "Setpoint", "parse_scenario", "setpoint_value"]


class ScenarioError(ValueError):
    """A scenario that cannot run; the message names the key and what is allowed."""


@dataclass(frozen=True)
class Setpoint:
    """The position demand.

    Parameters
    ----------
    kind : {"steps", "sine", "hold"}
        ``steps``: ``offset + amplitude`` over the first half of every period, ``offset`` over the
        second (a step up at t = 0); ``sine``: ``offset + amplitude sin(2 pi t / period)``;
        ``hold``: ``offset + amplitude`` from t = 0 on (one step, held).
    amplitude_m : float
        Step height or sine amplitude [m].
    period_s : float
        Period [s].
    offset_m : float
        Constant added [m].
    """

    kind: Literal["steps", "sine", "hold"] = "steps"
    amplitude_m: float = 0.001
    period_s: float = 4.0
    offset_m: float = 0.0


def setpoint_value(sp: Setpoint, t: float) -> float:
    """The demand [m] at time ``t`` [s]."""
    if sp.kind == "hold":
        return sp.offset_m + sp.amplitude_m
    if sp.kind == "sine":
        return sp.offset_m + sp.amplitude_m * math.sin(2.0 * math.pi * t / sp.period_s)
    phase = (t % sp.period_s) / sp.period_s
    return sp.offset_m + (sp.amplitude_m if phase < 0.5 - 1e-12 else 0.0)


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (see the module docstring for the keys)."""

    duration_s: float = 10.0
    rate_hz: float = 1000.0
    seed: int = 1
    scale: Mapping[str, float] = field(default_factory=dict)
    nameplate_values: Mapping[str, float] = field(default_factory=dict)
    coulomb_nm: float = 0.0
    noise: float = 1.0
    quantise: bool = False
    current_loop_hz: float = 500.0
    setpoint: Setpoint = field(default_factory=Setpoint)
    wn_hz: float = 2.0
    zeta: float = 0.5
    third_pole_factor: float = 10.0
    design_model: Literal["nominal", "identified"] = "nominal"
    fdia_enabled: bool = True
    faults: tuple[SensorFault, ...] = ()

    @property
    def nameplate(self) -> PhysicalParams:
        """The design model of a nominal design: the reference actuator, or ``[plant] nameplate``."""
        return REFERENCE.with_values(**dict(self.nameplate_values))

    @property
    def plant(self) -> PhysicalParams:
        """The true plant: the nameplate scaled by ``[plant] scale``."""
        return self.nameplate.scaled(**dict(self.scale))

    @property
    def sensor_noise(self) -> SensorNoise:
        """The sensors' noise: the reference noise times ``[plant] noise``."""
        return SensorNoise().scaled(self.noise)


# --- parsing and validation ------------------------------------------------------------------

_TOP = {"duration_s", "rate_hz", "seed", "plant", "setpoint", "control", "fdia", "fault"}
_PLANT = {"scale", "nameplate", "coulomb_Nm", "noise", "quantise", "current_loop_hz"}
_SETPOINT = {"kind", "amplitude_m", "period_s", "offset_m"}
_CONTROL = {"wn_hz", "zeta", "design_model", "third_pole_factor"}
_FDIA = {"enabled"}
_FAULT = {"sensor", "kind", "start_s", "end_s", "magnitude"}


def _table(data: Mapping[str, Any], key: str, allowed: set[str]) -> Mapping[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, Mapping):
        raise ScenarioError(f"[{key}] must be a table, got {_show(value)}")
    _no_unknown(value, allowed, f"[{key}]")
    return value


def _no_unknown(table: Mapping[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(set(table) - allowed)
    if unknown:
        names = ", ".join(repr(k) for k in unknown)
        raise ScenarioError(f"{where}: unknown key {names}; allowed: {', '.join(sorted(allowed))}")


def _show(value: Any) -> str:
    return f"{value!r} ({type(value).__name__})"


def _number(
    table: Mapping[str, Any],
    key: str,
    where: str,
    default: float,
    *,
    low: float = -math.inf,
    strict: bool = False,
    high: float = math.inf,
) -> float:
    if key not in table:
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ScenarioError(f"{where} {key}: must be a finite number, got {_show(value)}")
    ok = (value > low if strict else value >= low) and value <= high
    if not ok:
        bound = f"> {low:g}" if strict else f">= {low:g}"
        if high < math.inf:
            bound += f" and <= {high:g}"
        raise ScenarioError(f"{where} {key}: must be {bound}, got {value!r}")
    return float(value)


def _choice(table: Mapping[str, Any], key: str, where: str, choices: tuple[str, ...], default: str) -> str:
    value = table.get(key, default)
    if value not in choices:
        raise ScenarioError(f"{where} {key}: must be one of {', '.join(choices)}; got {_show(value)}")
    return str(value)


def parse_scenario(data: Mapping[str, Any]) -> Scenario:
    """Validate a parsed scenario TOML (a dict) and return a `Scenario`.

    Raises
    ------
    ScenarioError
        Naming the key, what it must be, and what it was.
    """
    _no_unknown(data, _TOP, "scenario")
    duration = _number(data, "duration_s", "scenario", 10.0, low=0.0, strict=True, high=86400.0)
    rate = _number(data, "rate_hz", "scenario", 1000.0, low=0.0, strict=True, high=100000.0)
    seed = data.get("seed", 1)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ScenarioError(f"scenario seed: must be a non-negative integer, got {_show(seed)}")
    plant = _table(data, "plant", _PLANT)
    scale = _parameters(plant.get("scale", {}), "scale", "{D = 1.2}", high=100.0)
    nameplate = _parameters(plant.get("nameplate", {}), "nameplate", "{R = 2.0, J = 5e-4}", high=math.inf)
    quantise = plant.get("quantise", False)
    if not isinstance(quantise, bool):
        raise ScenarioError(f"[plant] quantise: must be true or false, got {_show(quantise)}")
    setpoint = _setpoint(_table(data, "setpoint", _SETPOINT))
    control = _table(data, "control", _CONTROL)
    fdia = _table(data, "fdia", _FDIA)
    enabled = fdia.get("enabled", True)
    if not isinstance(enabled, bool):
        raise ScenarioError(f"[fdia] enabled: must be true or false, got {_show(enabled)}")
    current_loop_hz = _number(plant, "current_loop_hz", "[plant]", 500.0, low=0.0, strict=True)
    if not current_loop_hz < rate * CurrentLoop().substeps / 4:
        raise ScenarioError(
            f"[plant] current_loop_hz: must be below {rate * CurrentLoop().substeps / 4:g} Hz "
            f"(a quarter of the current loop's update rate), got {current_loop_hz:g}"
        )
    design_model = _choice(control, "design_model", "[control]", ("nominal", "identified"), "nominal")
    return Scenario(
        duration_s=duration,
        rate_hz=rate,
        seed=seed,
        scale=scale,
        nameplate_values=nameplate,
        quantise=quantise,
        coulomb_nm=_number(plant, "coulomb_Nm", "[plant]", 0.0, low=0.0),
        noise=_number(plant, "noise", "[plant]", 1.0, low=0.0, high=1000.0),
        current_loop_hz=current_loop_hz,
        setpoint=setpoint,
        wn_hz=_number(control, "wn_hz", "[control]", 2.0, low=0.0, strict=True, high=rate / 20.0),
        zeta=_number(control, "zeta", "[control]", 0.5, low=0.0, strict=True, high=10.0),
        third_pole_factor=_number(control, "third_pole_factor", "[control]", 10.0, low=1.0, high=100.0),
        design_model=design_model,  # type: ignore[arg-type]
        fdia_enabled=enabled,
        faults=_faults(data.get("fault", [])),
    )


def _parameters(value: Any, key: str, example: str, *, high: float) -> dict[str, float]:
    where = f"[plant] {key}"
    if not isinstance(value, Mapping):
        raise ScenarioError(f"{where}: must be a table like {example}, got {_show(value)}")
    _no_unknown(value, set(PARAMETER_NAMES), where)
    return {k: _number(value, k, where, 1.0, low=0.0, strict=True, high=high) for k in value}


def _setpoint(table: Mapping[str, Any]) -> Setpoint:
    kind = _choice(table, "kind", "[setpoint]", ("steps", "sine", "hold"), "steps")
    return Setpoint(
        kind=kind,  # type: ignore[arg-type]
        amplitude_m=_number(table, "amplitude_m", "[setpoint]", 0.001, low=-1.0, high=1.0),
        period_s=_number(table, "period_s", "[setpoint]", 4.0, low=0.0, strict=True),
        offset_m=_number(table, "offset_m", "[setpoint]", 0.0, low=-1.0, high=1.0),
    )


def _faults(value: Any) -> tuple[SensorFault, ...]:
    if isinstance(value, Mapping):
        value = [value]
    if not isinstance(value, list):
        raise ScenarioError(f"[[fault]] must be an array of tables, got {_show(value)}")
    faults = []
    for n, item in enumerate(value, start=1):
        where = f"[[fault]] #{n}"
        if not isinstance(item, Mapping):
            raise ScenarioError(f"{where}: must be a table, got {_show(item)}")
        _no_unknown(item, _FAULT, where)
        for key in ("sensor", "kind", "start_s"):
            if key not in item:
                raise ScenarioError(f"{where}: missing key {key!r}")
        sensor = _choice(item, "sensor", where, SENSORS, "")
        kind = _choice(item, "kind", where, FAULT_KINDS, "")
        start = _number(item, "start_s", where, 0.0, low=0.0)
        end = _number(item, "end_s", where, math.inf, low=start, strict=True)
        given = _number(item, "magnitude", where, 0.0) if "magnitude" in item else None
        try:
            magnitude = fault_magnitude(kind, given)
        except ValueError as exc:
            raise ScenarioError(f"{where} {exc}") from None
        faults.append(SensorFault(sensor, kind, start, end, magnitude))  # type: ignore[arg-type]
    return tuple(faults)
