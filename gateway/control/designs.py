"""Loop designs for the nodes of one gateway: from the nameplate, or from an accepted estimate.

Designs run as jobs, off the loop's thread (one takes about 20 ms); the nameplate designs are
cached per kind of node, since every node of a kind gets the same one.
"""

from __future__ import annotations

import math
from typing import Any

from actuator.control import motor_parameters_from_load
from actuator.control.loop import LoopDesign, design_from_estimate, design_loop
from actuator.model.params import PARAMETER_NAMES, REFERENCE, DriveLimits
from gateway.can import NodeIdentity
from gateway.control.config import Estimate, LoopConfig

__all__ = ["LoopDesigns"]


class LoopDesigns:
    """The designs of the live loops, to the specification of ``config``.

    Parameters
    ----------
    config : LoopConfig
        The specification (natural frequency, damping, third pole).
    """

    def __init__(self, config: LoopConfig) -> None:
        self.config = config
        self._nameplates: dict[tuple[Any, ...], LoopDesign] = {}

    def spec(self, ident: NodeIdentity) -> dict[str, Any]:
        """The design's keyword arguments for this node: its period, constants and limits."""
        c = self.config
        return {
            "dt": 1.0 / ident.control_rate_hz,
            "wn_hz": c.wn_hz,
            "zeta": c.zeta,
            "third_pole_factor": c.third_pole_factor,
            "constants": ident.constants,
            "limits": DriveLimits(ident.supply_v, ident.current_limit_a),
        }

    def nameplate(self, ident: NodeIdentity) -> LoopDesign:
        """The reference actuator's parameters with the node's own constants and limits (cached)."""
        key = (ident.constants, ident.supply_v, ident.current_limit_a, ident.control_rate_hz)
        if key not in self._nameplates:
            self._nameplates[key] = design_loop(REFERENCE, **self.spec(ident))
        return self._nameplates[key]

    def from_estimate(self, ident: NodeIdentity, estimate: Estimate) -> LoopDesign:
        """The design from an estimate; ValueError naming what makes it unusable."""
        if estimate.load is not None:  # a closed-loop identification: J, D, Kt from the load model
            fpu = estimate.force_per_unit if estimate.force_per_unit is not None else math.nan
            try:
                params, std = motor_parameters_from_load(
                    estimate.load, estimate.load_std or {}, fpu, ident.constants, REFERENCE
                )
            except ValueError as exc:
                raise ValueError(f"loop test {estimate.test_uid}: {exc}") from None
            return design_from_estimate(params, std, **self.spec(ident))
        try:
            params = {k: float(estimate.parameters[k]) for k in PARAMETER_NAMES}
            std = {k: float(estimate.std.get(k, 0.0)) for k in PARAMETER_NAMES}
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"the estimate of test {estimate.test_uid} is incomplete ({exc})") from None
        bad = [f"{k}={v:g}" for k, v in params.items() if not (math.isfinite(v) and v > 0)]
        bad += [f"std {k}={v:g}" for k, v in std.items() if not (math.isfinite(v) and v >= 0)]
        if bad:
            raise ValueError(f"the estimate of test {estimate.test_uid} is not physical: {', '.join(bad)}")
        return design_from_estimate(params, std, **self.spec(ident))
