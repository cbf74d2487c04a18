"""The per-actuator config file: the constants a CiA 402 drive does not hold in standard objects.

CiA 402 defines the gear ratio (0x6091), the feed constant (0x6092, hence the screw lead) and the
motor's rated current and torque (0x6075, 0x6076); it has no amplifier gain and no known motor
constants. Those come from a TOML file (``--drive-config``)::

    [defaults]                 # every drive
    amplifier_gain = 1.0       # V at the winding per V of demand (1: the demand is the voltage)

    [actuator."EMA-0003"]      # one actuator, by the id the gateway gives it
    amplifier_gain = 1.0
    screw_lead_m = 0.005       # overrides 0x6092 (a drive whose feed constant is not set up)
    gear_ratio = 10.0          # overrides 0x6091
    known = {Ke = 0.05}        # the record's "known" block
    mode = "cst"               # force a test mode: "voltage" or "cst" (default: the best the drive has)
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

__all__ = ["ActuatorConfig", "DriveConfig", "DriveConfigError", "load_drive_config"]

MODES = ("voltage", "cst")


class DriveConfigError(ValueError):
    """A config file that cannot be used; one line naming the file, the table and the key."""


@dataclass(frozen=True)
class ActuatorConfig:
    """What the config file says of one actuator (None: not said; then the drive or a default)."""

    amplifier_gain: float | None = None
    gear_ratio: float | None = None
    screw_lead_m: float | None = None
    known: dict[str, float] = field(default_factory=dict)
    mode: str | None = None


@dataclass(frozen=True)
class DriveConfig:
    """The whole file: defaults and per-actuator tables."""

    defaults: ActuatorConfig = field(default_factory=ActuatorConfig)
    actuators: dict[str, ActuatorConfig] = field(default_factory=dict)
    source: str = "(no --drive-config)"

    def for_actuator(self, actuator_id: str) -> ActuatorConfig:
        """The actuator's table over the defaults."""
        own = self.actuators.get(actuator_id, ActuatorConfig())
        d = self.defaults
        return ActuatorConfig(
            amplifier_gain=own.amplifier_gain if own.amplifier_gain is not None else d.amplifier_gain,
            gear_ratio=own.gear_ratio if own.gear_ratio is not None else d.gear_ratio,
            screw_lead_m=own.screw_lead_m if own.screw_lead_m is not None else d.screw_lead_m,
            known=own.known or d.known,
            mode=own.mode or d.mode,
        )


def load_drive_config(path: Path | str | None) -> DriveConfig:
    """Read a config file (None: an empty one: amplifier gain 1, everything else from the drive).

    Raises
    ------
    DriveConfigError
        Not TOML, an unknown key, or a value that is not a positive number.
    """
    if path is None:
        return DriveConfig()
    p = Path(path)
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise DriveConfigError(f"{p}: cannot read the drive config: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise DriveConfigError(f"{p}: not TOML: {exc}") from None
    extra = sorted(set(data) - {"defaults", "actuator"})
    if extra:
        raise DriveConfigError(f'{p}: unknown table [{extra[0]}]; use [defaults] and [actuator."ID"]')
    defaults = _table(p, "[defaults]", data.get("defaults", {}))
    actuators = {
        str(aid): _table(p, f'[actuator."{aid}"]', body) for aid, body in data.get("actuator", {}).items()
    }
    return DriveConfig(defaults, actuators, str(p))


def _table(p: Path, where: str, body: Any) -> ActuatorConfig:
    if not isinstance(body, dict):
        raise DriveConfigError(f"{p}: {where} is not a table")
    keys = set(ActuatorConfig.__dataclass_fields__)
    unknown = sorted(set(body) - keys)
    if unknown:
        raise DriveConfigError(
            f"{p}: {where}: unknown key {unknown[0]!r}; the keys are {', '.join(sorted(keys))}"
        )
    for key in ("amplifier_gain", "gear_ratio", "screw_lead_m"):
        if key in body and not _positive(body[key]):
            raise DriveConfigError(f"{p}: {where}: {key} must be a number above 0, got {body[key]!r}")
    known = body.get("known", {})
    if not isinstance(known, dict) or any(
        k not in ("Ke", "Kt", "J") or not _positive(v) for k, v in known.items()
    ):
        raise DriveConfigError(
            f"{p}: {where}: known must be a table of Ke, Kt or J above 0, e.g. {{Ke = 0.05}}"
        )
    if "Kt" in known and "J" in known:
        raise DriveConfigError(
            f"{p}: {where}: known gives Kt or J, not both (either fixes the mechanical scale)"
        )
    mode = body.get("mode")
    if mode is not None and mode not in MODES:
        raise DriveConfigError(f"{p}: {where}: mode must be one of {', '.join(MODES)}, got {mode!r}")
    return ActuatorConfig(
        amplifier_gain=_f(body.get("amplifier_gain")),
        gear_ratio=_f(body.get("gear_ratio")),
        screw_lead_m=_f(body.get("screw_lead_m")),
        known={k: float(v) for k, v in known.items()},
        mode=mode,
    )


def _positive(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def _f(v: Any) -> float | None:
    return None if v is None else float(v)
