"""Shared fixtures: a seeded random generator and the reference actuator."""

from __future__ import annotations

import numpy as np
import pytest

from actuator.model.params import REFERENCE, PhysicalParams


@pytest.fixture
def rng() -> np.random.Generator:
    """A generator with a fixed seed: tests are reproducible."""
    return np.random.default_rng(20261212)


@pytest.fixture
def reference() -> PhysicalParams:
    """The lab-scale reference actuator (docs/model.md)."""
    return REFERENCE
