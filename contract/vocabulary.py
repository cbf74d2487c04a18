"""The words of the product, written once: parameter names, statuses, fault families, actuator ids.

Every package (the analysis, the backend, the gateway, the CLI, the dashboard's generated client)
takes these names from here, so a seventh parameter or a new status is one edit.

>>> PARAMETER_NAMES
('R', 'L', 'D', 'J', 'Kt', 'Ke')
>>> bool(ACTUATOR_ID_RE.match("EMA-12345")), bool(ACTUATOR_ID_RE.match("EMA/1"))
(True, False)
"""

from __future__ import annotations

import re
from typing import Annotated, Literal, get_args

from pydantic import Field

__all__ = [
    "ACTUATOR_ID_MAX",
    "ACTUATOR_ID_PATTERN",
    "ACTUATOR_ID_RE",
    "ALARM_STATES",
    "FAULT_DESCRIPTIONS",
    "FAULT_FAMILIES",
    "LEVELS",
    "PARAMETER_NAMES",
    "PARAMETER_UNITS",
    "STATUSES",
    "ActuatorId",
    "AlarmState",
    "FaultFamily",
    "Level",
    "Parameter",
    "Status",
]

Parameter = Literal["R", "L", "D", "J", "Kt", "Ke"]
"""One of the six physical parameters of an actuator."""

PARAMETER_NAMES: tuple[str, ...] = get_args(Parameter)
"""The six physical parameters, in the paper's order."""

PARAMETER_UNITS: dict[str, str] = {
    "R": "ohm",
    "L": "H",
    "D": "N m s/rad",
    "J": "kg m^2",
    "Kt": "N m/A",
    "Ke": "V s/rad",
}
"""Parameter -> its SI unit."""

Level = Literal["ok", "watch", "alarm"]
"""A parameter's level, least severe first."""
LEVELS: tuple[str, ...] = get_args(Level)

Status = Literal["ok", "watch", "alarm", "unknown"]
"""An actuator's status; ``unknown`` until a baseline exists."""
STATUSES: tuple[str, ...] = ("unknown", *LEVELS)
"""Actuator statuses, ``unknown`` first, then least severe first."""

AlarmState = Literal["active_unacknowledged", "active_acknowledged", "cleared_unacknowledged", "cleared"]
"""An alarm's state (ISA-18.2: active or cleared, acknowledged or not)."""
ALARM_STATES: tuple[str, ...] = get_args(AlarmState)

FaultFamily = Literal["friction", "winding", "magnet", "inertia"]
"""A fault code: what the changed parameters suggest."""

FAULT_FAMILIES: dict[str, tuple[str, ...]] = {
    "friction": ("D",),
    "winding": ("R", "L"),
    "magnet": ("Kt", "Ke"),
    "inertia": ("J",),
}
"""Fault code -> the parameters whose change suggests it."""

FAULT_DESCRIPTIONS: dict[str, str] = {
    "friction": "friction rising: bearing, gearbox or ballscrew wear, lubrication, a dragging brake",
    "winding": "winding or connection: resistance and/or inductance of the motor circuit changed",
    "magnet": "magnet or torque loss: torque and back-emf constants changed (demagnetisation)",
    "inertia": "inertia or load change: the moving mass referred to the motor changed",
}
"""Fault code -> what it means, for people."""

ACTUATOR_ID_PATTERN = r"^[A-Za-z0-9._:-]+$"
"""What an actuator id may be made of: letters, digits and ``. _ : -`` (no ``/``, markup, NUL)."""
ACTUATOR_ID_MAX = 64
"""Longest actuator id [characters] (the registry's column)."""
ACTUATOR_ID_RE = re.compile(ACTUATOR_ID_PATTERN)
"""`ACTUATOR_ID_PATTERN` compiled (check the length against `ACTUATOR_ID_MAX` as well)."""

ActuatorId = Annotated[
    str,
    Field(min_length=1, max_length=ACTUATOR_ID_MAX, pattern=ACTUATOR_ID_PATTERN, examples=["EMA-0001"]),
]
"""An actuator id, the same rule for a registration, an uploaded record and a gateway's list."""

assert set(FAULT_FAMILIES) == set(get_args(FaultFamily))
assert sorted(p for members in FAULT_FAMILIES.values() for p in members) == sorted(PARAMETER_NAMES)
