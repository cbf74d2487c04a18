"""The restructured SRIV and refinement give the numbers of the frozen version-2 code.

Oracle: the estimators as they were before they were batched for speed, kept verbatim in
``tests/actuator/identification/reference/``. Same method, same iterations, so the results may differ
only by floating-point rounding: a relative tolerance of 1e-8 on every estimate, far below the
1e-5 convergence tolerance of SRIV (a changed iteration would show) and far above rounding.
"""

from __future__ import annotations

import importlib

import numpy as np
import pytest
from numpy.testing import assert_allclose

from actuator.identification.analysis import analyze
from actuator.identification.model_output import coulomb_shape
from actuator.identification.perturbation import run_test
from actuator.identification.physics import identifiable_from_physical
from actuator.model.params import REFERENCE, PhysicalParams
from tests.actuator.identification.reference import refine_v2, sriv_v2

# The modules, not the functions that actuator.identification re-exports under the same names.
sriv_new = importlib.import_module("actuator.identification.sriv")
refine_new = importlib.import_module("actuator.identification.refine")
analysis_mod = importlib.import_module("actuator.identification.analysis")

RTOL = 1e-8
OTHER = PhysicalParams(R=2.0, L=3e-3, D=1e-3, J=5e-4, Kt=0.1, Ke=0.1)


def _record(seed: int, truth: PhysicalParams = REFERENCE, lost: int = 0, **kw: object) -> tuple:
    tr = run_test(truth, rate_hz=1000.0, seed=seed, **kw)  # type: ignore[arg-type]
    y = np.vstack([tr.i, tr.w])
    if lost:  # lost frames: NaN in runs of three, in both outputs at different places
        rng = np.random.default_rng(seed)
        for j in range(2):
            for k in rng.choice(np.arange(10, tr.u.size - 10, 7), lost, replace=False):
                y[j, k : k + 3] = np.nan
    return tr.u, y


CASES = [(0, REFERENCE, 0), (1, REFERENCE, 0), (2, OTHER, 0), (3, REFERENCE, 40), (4, OTHER, 25)]


@pytest.mark.parametrize(("seed", "truth", "lost"), CASES)
def test_sriv_and_arx_match_the_frozen_code(seed: int, truth: PhysicalParams, lost: int) -> None:
    u, y = _record(seed, truth, lost)
    for new, old in ((sriv_new.arx(u, y), sriv_v2.arx(u, y)), (sriv_new.sriv(u, y), sriv_v2.sriv(u, y))):
        assert new.iterations == old.iterations and new.converged == old.converged
        assert_allclose(new.theta, old.theta, rtol=RTOL, atol=0)
        assert_allclose(new.noise_var, old.noise_var, rtol=RTOL, atol=0)
        assert_allclose(new.covariance, old.covariance, rtol=1e-6, atol=1e-12 * np.abs(old.covariance).max())


@pytest.mark.parametrize(("seed", "truth", "lost"), CASES)
def test_refine_matches_the_frozen_code(seed: int, truth: PhysicalParams, lost: int) -> None:
    u, y = _record(seed, truth, lost)
    q0 = identifiable_from_physical(truth) * np.array([1.05, 0.95, 1.02, 1.1, 0.97])
    fixed = np.array([False, False, seed % 2 == 1, False, False])  # a known Ke in some cases
    pairs = [(refine_new.refine(u, y, q0, 1e-3, fixed=fixed), refine_v2.refine(u, y, q0, 1e-3, fixed=fixed))]
    shape = coulomb_shape(pairs[0][0].yhat[1], 0.5)
    pairs.append(
        (
            refine_new.refine(u, y, pairs[0][0].q, 1e-3, fixed=fixed, torque_shape=shape),
            refine_v2.refine(u, y, pairs[0][1].q, 1e-3, fixed=fixed, torque_shape=shape),
        )
    )
    for new, old in pairs:
        assert new.iterations == old.iterations and new.converged == old.converged
        assert_allclose(new.q, old.q, rtol=RTOL, atol=0)
        scale = np.abs(old.covariance).max()
        assert_allclose(new.covariance, old.covariance, rtol=1e-6, atol=1e-9 * scale)
        assert_allclose(new.covariance_white, old.covariance_white, rtol=1e-6, atol=1e-9 * scale)
        assert_allclose(new.noise_var, old.noise_var, rtol=RTOL, atol=0)
        assert_allclose(new.cost, old.cost, rtol=RTOL)
        assert_allclose(new.yhat, old.yhat, rtol=0, atol=RTOL * np.abs(old.yhat).max())
        if new.tau is not None:
            assert old.tau is not None
            assert_allclose(new.tau, old.tau, rtol=1e-6)
    new_score = refine_new.friction_score(u, y, pairs[0][0], 1e-3, torque_shape=shape)
    old_score = refine_v2.friction_score(u, y, pairs[0][1], 1e-3, torque_shape=shape)
    assert_allclose(new_score, old_score, rtol=1e-6)


@pytest.mark.parametrize(
    ("seed", "kw"),
    [(10, {}), (11, {"coulomb_nm": 0.025}), (12, {}), (13, {"coulomb_nm": 0.01})],
)
def test_analysis_matches_the_frozen_estimators(seed: int, kw: dict, monkeypatch: pytest.MonkeyPatch) -> None:
    """The whole analysis, Coulomb score test and fit included, against the old estimators."""
    tr = run_test(REFERENCE, rate_hz=1000.0, seed=seed, **kw)  # type: ignore[arg-type]
    new = analyze(tr.u, tr.i, tr.w, 1000.0)
    monkeypatch.setattr(analysis_mod, "sriv", sriv_v2.sriv)
    monkeypatch.setattr(analysis_mod, "refine", refine_v2.refine)
    monkeypatch.setattr(analysis_mod, "friction_score", refine_v2.friction_score)
    old = analyze(tr.u, tr.i, tr.w, 1000.0)
    assert new.accepted and old.accepted
    assert ("coulomb" in new.diagnostics) == ("coulomb" in old.diagnostics)
    assert new.diagnostics["refine_iterations"] == old.diagnostics["refine_iterations"]
    for name, value in old.parameters.items():
        assert new.parameters[name] == pytest.approx(value, rel=RTOL)
        assert new.std[name] == pytest.approx(old.std[name], rel=1e-6)
    assert new.fit_percent == old.fit_percent
