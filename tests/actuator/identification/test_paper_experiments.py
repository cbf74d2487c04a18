"""The paper's condition-monitoring experiments (section 6, Figs. 9-11) on the simulator.

The oracle is the truth of the simulation: every test knows the parameters it was run with. Each
experiment runs with several seeds, so a pass does not hang on one noise realisation, and the
tolerances are the ones the paper's claims imply (tracking within the estimate's own 3 std,
cross-coupling an order of magnitude below the real change, L and R within 2 points).
"""

from __future__ import annotations

import numpy as np
import pytest

from actuator.identification.experiments import (
    ChangeExperiment,
    FitExample,
    derive_seeds,
    fit_example,
    friction_experiment,
    winding_experiment,
)
from actuator.identification.perturbation import PerturbationDesign
from actuator.model.params import PARAMETER_NAMES, REFERENCE
from actuator.model.simulate import SensorNoise

SEEDS = (0, 1, 2, 3, 4)
NOT_FRICTION = ("R", "L", "J", "Kt", "Ke")
NOT_WINDING = ("D", "J", "Kt", "Ke")


@pytest.fixture(scope="module", params=SEEDS, ids=[f"seed{s}" for s in SEEDS])
def friction(request: pytest.FixtureRequest) -> ChangeExperiment:
    return friction_experiment(seed=request.param)


@pytest.fixture(scope="module", params=SEEDS, ids=[f"seed{s}" for s in SEEDS])
def winding(request: pytest.FixtureRequest) -> ChangeExperiment:
    return winding_experiment(seed=request.param)


@pytest.fixture(scope="module", params=SEEDS, ids=[f"seed{s}" for s in SEEDS])
def fit(request: pytest.FixtureRequest) -> FitExample:
    return fit_example(seed=request.param)


# --- the experiments are the paper's --------------------------------------------------------------


def test_friction_experiment_is_seven_tests_of_linearly_rising_friction() -> None:
    exp = friction_experiment(seed=0)
    assert exp.n_tests == 7
    np.testing.assert_allclose(exp.true_change_percent["D"], [0, 10, 20, 30, 40, 50, 60], atol=1e-9)
    for k in NOT_FRICTION:
        np.testing.assert_array_equal(exp.true_change_percent[k], 0.0)
    assert exp.nominal == REFERENCE.as_dict()


def test_winding_experiment_is_the_papers_three_tests() -> None:
    exp = winding_experiment(seed=0)
    np.testing.assert_allclose(exp.true_change_percent["L"], [0, 20, 50], atol=1e-9)
    np.testing.assert_allclose(exp.true_change_percent["R"], [0, 13, 20], atol=1e-9)
    for k in NOT_WINDING:
        np.testing.assert_array_equal(exp.true_change_percent[k], 0.0)


def test_every_test_has_its_own_seed_and_the_same_seed_repeats() -> None:
    seeds = derive_seeds(3, 7)
    assert len(set(seeds)) == 7
    assert derive_seeds(3, 7) == seeds
    assert derive_seeds(3, 3) == seeds[:3]
    a, b = friction_experiment(seed=3), friction_experiment(seed=3)
    np.testing.assert_array_equal(a.estimate["D"], b.estimate["D"])
    # Different tests see different noise: the errors of the unchanged parameters differ per test.
    assert np.unique(np.round(a.change_percent["R"], 9)).size == a.n_tests


# --- increasing friction (Fig. 10) -----------------------------------------------------------------


def test_friction_every_test_accepted(friction: ChangeExperiment) -> None:
    assert friction.accepted.all(), friction.reasons
    assert all(r == () for r in friction.reasons)


def test_friction_estimate_tracks_true_change_within_3_std(friction: ChangeExperiment) -> None:
    est = friction.change_percent["D"]
    true = friction.true_change_percent["D"]
    std = friction.std_percent["D"]
    # The tolerance means something only if the std is small against the 10-point steps.
    assert np.all(std < 1.0), std
    assert np.all(np.abs(est - true) <= 3.0 * std), (est - true) / std


def test_friction_cross_coupling_below_a_tenth_of_the_friction_change(friction: ChangeExperiment) -> None:
    moved = friction.true_change_percent["D"] != 0.0
    assert moved.sum() == 6
    d_change = np.abs(friction.change_percent["D"][moved])
    for k in NOT_FRICTION:
        ratio = np.abs(friction.change_percent[k][moved]) / d_change
        assert np.all(ratio < 0.1), f"{k}: cross-coupling ratios {ratio}"


def test_friction_std_is_neither_inflated_nor_optimistic() -> None:
    """Pooled over the seeds, the D errors in units of their std have an RMS near 1.

    Guards the 3-std test above: an inflated std would make it pass whatever the estimate. 35
    errors: the RMS of standard normals lies in [0.6, 1.4] with probability > 0.999.
    """
    z = np.concatenate([friction_experiment(seed=s).error_in_std("D") for s in SEEDS])
    rms = float(np.sqrt(np.mean(z**2)))
    assert 0.6 < rms < 1.4, rms


# --- inductance and resistance (Fig. 11) ----------------------------------------------------------


def test_winding_every_test_accepted(winding: ChangeExperiment) -> None:
    assert winding.accepted.all(), winding.reasons


@pytest.mark.parametrize("name", ["L", "R"])
def test_winding_change_recovered_within_2_points(winding: ChangeExperiment, name: str) -> None:
    error = winding.change_percent[name] - winding.true_change_percent[name]
    assert np.all(np.abs(error) < 2.0), error


def test_winding_mechanical_parameters_move_less_than_a_tenth_of_l(winding: ChangeExperiment) -> None:
    moved = winding.true_change_percent["L"] != 0.0
    assert moved.sum() == 2
    l_change = np.abs(winding.change_percent["L"][moved])
    for k in NOT_WINDING:
        ratio = np.abs(winding.change_percent[k][moved]) / l_change
        assert np.all(ratio < 0.1), f"{k}: moved {ratio} of the change in L"


# --- model fit (Figs. 4 and 9) -----------------------------------------------------------------


def test_fit_accepted_with_high_rt2(fit: FitExample) -> None:
    assert fit.accepted, fit.reasons
    # Reference noise (0.05 A, 1 rad/s) against a test whose current and speed swing by amps and
    # tens of rad/s: a correct model explains all but ~0.1 % of the current and ~1.5 % of the speed.
    assert fit.fit_percent["current"] > 99.5
    assert fit.fit_percent["speed"] > 98.0
    assert fit.fit_percent["overall"] > 98.8


@pytest.mark.parametrize("output", ["current", "speed"])
def test_fit_reaches_the_noise_floor(fit: FitExample, output: str) -> None:
    """The model explains the data as well as the true plant does (R_T^2 of a perfect model)."""
    assert fit.fit_percent[output] == pytest.approx(fit.noise_floor_percent[output], abs=0.02)


def test_fit_model_output_follows_the_noise_free_plant(fit: FitExample) -> None:
    """The model output is far closer to the truth than the measurement is (noise 0.05 A, 1 rad/s)."""
    noise = SensorNoise()
    err_i = np.sqrt(np.mean((fit.current_model - fit.current_true) ** 2))
    err_w = np.sqrt(np.mean((fit.speed_model - fit.speed_true) ** 2))
    assert err_i < 0.2 * noise.i, err_i
    assert err_w < 0.2 * noise.w, err_w
    assert fit.current_model.shape == fit.current.shape == fit.t.shape


def test_fit_example_is_test_1_of_the_friction_experiment() -> None:
    ex = fit_example(seed=2)
    exp = friction_experiment(seed=2)
    for k in PARAMETER_NAMES:
        assert ex.estimate[k] == pytest.approx(exp.estimate[k][0], rel=1e-12)


# --- a record that cannot support an estimate ---------------------------------------------------


def test_refused_tests_give_nan_not_numbers() -> None:
    """A test without excitation (the DC offset alone) is refused, and the experiment says so."""
    exp = winding_experiment(seed=0, design=PerturbationDesign(amplitude_v=0.0))
    assert not exp.accepted.any()
    assert all(any("no excitation" in r for r in reasons) for reasons in exp.reasons), exp.reasons
    for k in PARAMETER_NAMES:
        assert np.isnan(exp.change_percent[k]).all()
