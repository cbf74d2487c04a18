"""The plotted model output (actuator.identification.model_output) is the fitted model's own.

Oracle: the analysis's ``model_output`` (the maximum-likelihood fit's prediction, which the
fit-percent figures are computed from), with and without Coulomb friction in the data.
"""

from __future__ import annotations

import numpy as np
import pytest

from actuator.identification.analysis import analyze
from actuator.identification.model_output import COULOMB_SMOOTHING_SIGMAS, coulomb_shape, model_output
from actuator.identification.perturbation import run_test
from actuator.model.params import REFERENCE
from actuator.model.simulate import SensorNoise


@pytest.mark.parametrize("coulomb_nm", [0.0, 0.004])
def test_the_plotted_model_is_the_fitted_model(coulomb_nm: float) -> None:
    traj = run_test(REFERENCE, seed=3, duration_s=2.0, coulomb_nm=coulomb_nm)
    result = analyze(traj.u, traj.i, traj.w, 1000.0, keep_model_output=True)
    assert result.accepted, result.reasons
    assert ("coulomb" in result.diagnostics) == (coulomb_nm > 0)  # the test exercises both models
    fitted = result.model_output
    assert fitted is not None
    plotted = model_output(result.parameters, traj.u, 1000.0, 1.0, result.diagnostics)
    for row in (0, 1):  # current [A], speed [rad/s]: equal to 1e-6 of the signal's range
        scale = float(np.ptp(fitted[row]))
        np.testing.assert_allclose(plotted[row], fitted[row], rtol=0, atol=1e-6 * scale)


@pytest.mark.parametrize("speed_noise", [1.0, 0.3])
def test_the_smoothing_width_is_the_fits_multiple_of_the_speed_noise(speed_noise: float) -> None:
    noise = SensorNoise(0.05, speed_noise, 1e-6)
    traj = run_test(REFERENCE, seed=3, duration_s=2.0, coulomb_nm=0.004, noise=noise)
    result = analyze(traj.u, traj.i, traj.w, 1000.0, keep_model_output=True)
    coulomb = result.diagnostics["coulomb"]
    # 3 standard deviations of the speed residual of the viscous-only fit (not a fixed 3 rad/s):
    # the sensor noise plus what that model misses of the friction.
    viscous_only = model_output(coulomb["shape_parameters"], traj.u, 1000.0, 1.0)
    residual = float(np.sqrt(np.mean((traj.w - viscous_only[1]) ** 2)))
    assert coulomb["smoothing_rad_s"] == pytest.approx(COULOMB_SMOOTHING_SIGMAS * residual, rel=0.02)
    assert 0.9 * speed_noise < residual < 4 * speed_noise
    width = coulomb["smoothing_rad_s"]
    assert coulomb_shape(np.array([-2 * width, width / 2]), width).tolist() == [-1.0, 0.5]
    plotted = model_output(result.parameters, traj.u, 1000.0, 1.0, result.diagnostics)
    assert result.model_output is not None
    np.testing.assert_allclose(plotted[1], result.model_output[1], atol=1e-6 * float(np.ptp(plotted[1])))
