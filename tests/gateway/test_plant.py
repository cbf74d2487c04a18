"""The node's plant in current mode: the matrix fast path equals the sub-stepped PI current loop.

Oracle: the plant's own sub-stepped current loop (the path for saturation and Coulomb friction),
from random states, with demands that do and do not saturate the voltage or the current.
"""

from __future__ import annotations

import numpy as np
import pytest

from actuator.model.params import REFERENCE
from gateway.sim.plant import CurrentDemand, ModelPlant


@pytest.mark.parametrize("scale", [{}, {"D": 1.3, "J": 0.7}, {"R": 1.5, "L": 0.6}])
def test_the_fast_current_step_equals_the_substeps_saturated_or_not(scale: dict[str, float]) -> None:
    rng = np.random.default_rng(7)
    fast_taken = 0
    for _ in range(400):
        a, b = ModelPlant(REFERENCE.scaled(**scale)), ModelPlant(REFERENCE.scaled(**scale))
        state = rng.normal(size=4) * [3.0, 80.0, 0.01, 6.0]
        for p in (a, b):
            p._i, p._w, p._x, p._z = state
        demand = float(rng.normal() * 6.0)
        fast_taken += a._step_current_linear(min(max(demand, -10.0), 10.0), 1e-3)
        a._i, a._w, a._x, a._z = state  # undo: now through the public step
        a.step(CurrentDemand(demand), 1e-3)
        b._step_current_substeps(min(max(demand, -10.0), 10.0), 1e-3)
        got = np.array([a._i, a._w, a._x, a._z])
        want = np.array([b._i, b._w, b._x, b._z])
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
    assert 50 < fast_taken < 400  # both paths were exercised
