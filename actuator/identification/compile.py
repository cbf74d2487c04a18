"""Compile the estimators' kernels ahead of their first use.

The passes of `actuator.identification.kernels` are compiled by numba the first time they run
and cached on disk (beside the module, or in ``NUMBA_CACHE_DIR``): about 15-25 s once per
machine and source version, then a few hundred milliseconds per process to load. ``make setup``
and the container image run `compile_kernels` so that neither the first analysis of the demo
nor the first test pays the compilation.
"""

from __future__ import annotations

import time

import numpy as np

from actuator.identification.analysis import analyze
from actuator.identification.perturbation import run_test
from actuator.identification.sriv import arx, sriv
from actuator.model.params import REFERENCE

__all__ = ["compile_kernels"]


def compile_kernels() -> float:
    """Run every kernel once, with the argument types of the product: returns the seconds taken.

    One analysis of a simulated test with lost frames and Coulomb friction (every pass of the
    analysis, the friction model's two inputs included), a first-order SRIV (the generic pass)
    and an ARX fit.
    """
    start = time.perf_counter()
    test = run_test(REFERENCE, rate_hz=1000.0, seed=0, coulomb_nm=0.02)
    current = test.i.copy()
    current[100:103] = np.nan
    analyze(test.u, current, test.w, 1000.0)
    sriv(test.u, test.i[None, :], na=1, nb=1)
    arx(test.u, np.vstack([test.i, test.w]))
    return time.perf_counter() - start
