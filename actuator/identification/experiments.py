"""The condition-monitoring experiments of the paper (section 6), run on the project's simulator.

Each experiment simulates a series of perturbation tests (`actuator.identification.perturbation.run_test`, the
default `PerturbationDesign` and the reference sensor noise of docs/model.md), analyses each record with
`actuator.identification.analysis.analyze` exactly as the backend would, and returns the truth, the estimates,
their standard deviations and the percentage change of every parameter against the nominal
(fault-free) actuator:

* `friction_experiment` -- Fig. 10: seven 4 s tests, viscous friction D rising linearly from
  nominal to +60 %, every other parameter unchanged;
* `winding_experiment` -- Fig. 11: nominal, then L +20 % with R +13 %, then L +50 % with R +20 %
  (the hand-wound series inductors of the paper add resistance with inductance);
* `fit_example` -- Figs. 4 and 9: one test with the measured and the model current and speed and
  their R_T^2.

The percentage changes are taken against the true nominal parameters (the "nominal value" of the
paper's figures), so that the estimate of a test and its standard deviation are compared with the
truth directly; `ChangeExperiment.change_vs_first_percent` gives the change against the first
test's estimate instead, which is what the product's baseline does.

Every test of an experiment has its own seed (excitation and sensor noise), derived from the one
experiment seed by `numpy.random.SeedSequence`, as separate runs on a rig would have. Nothing here
does I/O.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TypedDict, Unpack

import numpy as np
from numpy.typing import NDArray

from actuator.identification.analysis import AnalysisResult, analyze, fit_percent
from actuator.identification.perturbation import PerturbationDesign, run_test
from actuator.model.params import (
    PARAMETER_NAMES,
    REFERENCE,
    REFERENCE_CONSTANTS,
    REFERENCE_LIMITS,
    PhysicalParams,
)
from actuator.model.simulate import SensorNoise

__all__ = [
    "FIT_NAMES",
    "WINDING_STEPS",
    "ChangeExperiment",
    "FitExample",
    "RunSettings",
    "change_experiment",
    "derive_seeds",
    "fit_example",
    "friction_experiment",
    "winding_experiment",
]

Array = NDArray[np.float64]

FIT_NAMES: tuple[str, ...] = ("current", "speed", "overall")
"""Keys of the R_T^2 fit, as in the analysis-result contract."""

WINDING_STEPS: tuple[tuple[float, float], ...] = ((1.0, 1.0), (1.20, 1.13), (1.50, 1.20))
"""``(L factor, R factor)`` of the three tests of the paper's section 6.2 (Fig. 11)."""


class RunSettings(TypedDict, total=False):
    """How each test of an experiment runs (the keywords of `change_experiment` after ``name``)."""

    duration_s: float  # [s]
    rate_hz: float  # [Hz]
    design: PerturbationDesign | None
    noise: SensorNoise | None


@dataclass(frozen=True)
class ChangeExperiment:
    """A series of perturbation tests on one actuator whose parameters change from test to test.

    Every per-parameter mapping has the keys of `actuator.model.params.PARAMETER_NAMES` and arrays of
    shape ``(n_tests,)``, in test order (test 1 first). A refused test has NaN estimates, std and
    changes, ``accepted`` False and its reasons.

    Attributes
    ----------
    name : str
        What the experiment is (for titles and logs).
    seed : int
        The experiment seed the per-test seeds were derived from.
    test_seeds : tuple of int
        The seed given to `run_test` for each test.
    nominal : dict of str to float
        The fault-free parameters the changes are taken against [SI].
    truth : dict of str to ndarray
        True parameters of each test [SI].
    estimate : dict of str to ndarray
        Estimated parameters [SI].
    std : dict of str to ndarray
        Standard deviations of the estimates [SI].
    true_change_percent : dict of str to ndarray
        ``100 (truth / nominal - 1)`` [%].
    change_percent : dict of str to ndarray
        ``100 (estimate / nominal - 1)`` [%]: the apparent change.
    std_percent : dict of str to ndarray
        ``100 std / nominal`` [%]: the standard deviation of ``change_percent``.
    fit_percent : dict of str to ndarray
        R_T^2 x 100 of each test, keys ``current``, ``speed``, ``overall`` [%].
    accepted : ndarray of bool
        Whether each record was accepted by the analysis.
    reasons : tuple of tuple of str
        Why each refused test was refused (empty for accepted tests).
    """

    name: str
    seed: int
    test_seeds: tuple[int, ...]
    nominal: dict[str, float]
    truth: dict[str, Array]
    estimate: dict[str, Array]
    std: dict[str, Array]
    true_change_percent: dict[str, Array]
    change_percent: dict[str, Array]
    std_percent: dict[str, Array]
    fit_percent: dict[str, Array]
    accepted: NDArray[np.bool_]
    reasons: tuple[tuple[str, ...], ...]

    @property
    def n_tests(self) -> int:
        """Number of tests."""
        return len(self.test_seeds)

    @property
    def test_numbers(self) -> NDArray[np.int_]:
        """Test numbers ``1 .. n_tests``, the x axis of the paper's figures."""
        return np.arange(1, self.n_tests + 1)

    def error_in_std(self, name: str) -> Array:
        """Estimation error of one parameter in units of its own standard deviation [-].

        ``(estimate - truth) / std`` per test: for a calibrated estimator, standard normal.
        """
        return (self.estimate[name] - self.truth[name]) / self.std[name]

    def change_vs_first_percent(self) -> dict[str, Array]:
        """Change of every estimate against the first test's estimate, ``100 (p_k / p_1 - 1)`` [%].

        This is the trend the product shows once the first test has become the baseline; unlike
        `change_percent` it carries the noise of the first test as well.
        """
        return {k: 100.0 * (v / v[0] - 1.0) for k, v in self.estimate.items()}


@dataclass(frozen=True)
class FitExample:
    """One perturbation test with the measured and the model outputs (the paper's Figs. 4 and 9).

    Attributes
    ----------
    seed : int
        Experiment seed.
    test_seed : int
        Seed given to `run_test` (excitation and sensor noise).
    truth : dict of str to float
        True parameters [SI].
    t : ndarray, shape (n,)
        Sample instants [s].
    u : ndarray, shape (n,)
        Amplifier input [V].
    current, speed : ndarray, shape (n,)
        Measured current [A] and speed [rad/s].
    current_model, speed_model : ndarray, shape (n,)
        Model output of the accepted estimate [A], [rad/s] (NaN when refused).
    current_true, speed_true : ndarray, shape (n,)
        Noise-free plant outputs [A], [rad/s].
    fit_percent : dict of str to float
        R_T^2 x 100 of the model against the measurement: ``current``, ``speed``, ``overall`` [%].
    noise_floor_percent : dict of str to float
        R_T^2 x 100 of the noise-free plant output against the measurement, same keys [%]: the fit
        of a perfect model, the most any estimate can reach at this noise level.
    estimate, std : dict of str to float
        Estimated parameters and their standard deviations [SI] (empty when refused).
    accepted : bool
        Whether the analysis accepted the record.
    reasons : tuple of str
        Why it was refused.
    """

    seed: int
    test_seed: int
    truth: dict[str, float]
    t: Array
    u: Array
    current: Array
    speed: Array
    current_model: Array
    speed_model: Array
    current_true: Array
    speed_true: Array
    fit_percent: dict[str, float]
    noise_floor_percent: dict[str, float]
    estimate: dict[str, float]
    std: dict[str, float]
    accepted: bool
    reasons: tuple[str, ...]


def derive_seeds(seed: int, n: int) -> tuple[int, ...]:
    """Independent seeds for ``n`` tests from one experiment seed.

    Parameters
    ----------
    seed : int
        Experiment seed (non-negative).
    n : int
        Number of tests.

    Returns
    -------
    tuple of int
        One 32-bit seed per test, the same for the same ``(seed, n)``; the first ``k`` seeds do
        not depend on ``n``.
    """
    return tuple(int(c.generate_state(1)[0]) for c in np.random.SeedSequence(seed).spawn(n))


def _analyse(
    p: PhysicalParams,
    seed: int,
    duration_s: float,
    rate_hz: float,
    design: PerturbationDesign | None,
    noise: SensorNoise | None,
    keep_model_output: bool,
) -> tuple[AnalysisResult, Array, Array, Array, Array, Array]:
    """Run one test and analyse it; the result and ``t, u, i, w`` measured plus ``[i, w]`` true."""
    traj = run_test(
        p,
        duration_s=duration_s,
        rate_hz=rate_hz,
        seed=seed,
        design=design,
        noise=noise,
        constants=REFERENCE_CONSTANTS,
        limits=REFERENCE_LIMITS,
    )
    result = analyze(
        traj.u,
        traj.i,
        traj.w,
        rate_hz,
        amplifier_gain=REFERENCE_CONSTANTS.amplifier_gain,
        supply_v=REFERENCE_LIMITS.supply_v,
        current_limit_a=REFERENCE_LIMITS.current_limit_a,
        keep_model_output=keep_model_output,
    )
    return result, traj.t, traj.u, traj.i, traj.w, np.vstack([traj.i_true, traj.w_true])


def change_experiment(
    truths: Sequence[PhysicalParams],
    *,
    seed: int,
    nominal: PhysicalParams | None = None,
    name: str = "parameter change",
    duration_s: float = 4.0,
    rate_hz: float = 1000.0,
    design: PerturbationDesign | None = None,
    noise: SensorNoise | None = None,
) -> ChangeExperiment:
    """Run and analyse one perturbation test per parameter set, and compare with the nominal.

    Parameters
    ----------
    truths : sequence of PhysicalParams
        True plant of each test [SI], in test order.
    seed : int
        Experiment seed; test k gets ``derive_seeds(seed, len(truths))[k]``.
    nominal : PhysicalParams, optional
        The fault-free actuator the changes are taken against (default: ``truths[0]``).
    name : str
        Label of the experiment.
    duration_s : float
        Length of each test [s].
    rate_hz : float
        Sample rate [Hz].
    design : PerturbationDesign, optional
        Excitation (default: `PerturbationDesign()`, the product's default test).
    noise : SensorNoise, optional
        Sensor noise (default: the reference noise of docs/model.md, 0.05 A and 1 rad/s).

    Returns
    -------
    ChangeExperiment

    Raises
    ------
    ValueError
        If ``truths`` is empty.
    """
    if not truths:
        raise ValueError("an experiment needs at least one test")
    nominal = nominal or truths[0]
    seeds = derive_seeds(seed, len(truths))
    results = [
        _analyse(p, s, duration_s, rate_hz, design, noise, False)[0]
        for p, s in zip(truths, seeds, strict=True)
    ]
    nan = float("nan")
    nom = nominal.as_dict()
    truth = {k: np.array([p.as_dict()[k] for p in truths]) for k in PARAMETER_NAMES}
    est = {k: np.array([r.parameters.get(k, nan) for r in results]) for k in PARAMETER_NAMES}
    std = {k: np.array([r.std.get(k, nan) for r in results]) for k in PARAMETER_NAMES}
    return ChangeExperiment(
        name=name,
        seed=seed,
        test_seeds=seeds,
        nominal=nom,
        truth=truth,
        estimate=est,
        std=std,
        true_change_percent={k: 100.0 * (truth[k] / nom[k] - 1.0) for k in PARAMETER_NAMES},
        change_percent={k: 100.0 * (est[k] / nom[k] - 1.0) for k in PARAMETER_NAMES},
        std_percent={k: 100.0 * std[k] / nom[k] for k in PARAMETER_NAMES},
        fit_percent={k: np.array([r.fit_percent.get(k, nan) for r in results]) for k in FIT_NAMES},
        accepted=np.array([r.accepted for r in results], dtype=bool),
        reasons=tuple(tuple(r.reasons) for r in results),
    )


def friction_experiment(
    *,
    seed: int,
    n_tests: int = 7,
    final_increase: float = 0.6,
    params: PhysicalParams = REFERENCE,
    **test: Unpack[RunSettings],
) -> ChangeExperiment:
    """Increasing friction (the paper's section 6.1, Fig. 10).

    Test 1 is the nominal actuator; over the following tests the viscous friction rises linearly,
    ``D_k = D (1 + final_increase (k - 1) / (n_tests - 1))``, to ``D (1 + final_increase)`` at the
    last test. Nothing else changes.

    Parameters
    ----------
    seed : int
        Experiment seed (see `derive_seeds`).
    n_tests : int
        Number of tests, at least 2.
    final_increase : float
        Relative friction increase at the last test [-] (0.6: +60 %).
    params : PhysicalParams
        Nominal actuator [SI] (default: the reference actuator).
    **test
        ``duration_s``, ``rate_hz``, ``design``, ``noise``: each test's length [s], sample rate
        [Hz], excitation and sensor noise, as in `change_experiment` (`RunSettings`).

    Returns
    -------
    ChangeExperiment
        Changes against ``params``.
    """
    if n_tests < 2:
        raise ValueError(f"the friction experiment needs at least 2 tests, got {n_tests}")
    factors = 1.0 + final_increase * np.linspace(0.0, 1.0, n_tests)
    truths = [params.scaled(D=float(f)) for f in factors]
    return change_experiment(
        truths,
        seed=seed,
        nominal=params,
        name=f"increasing friction: D +0 to +{100 * final_increase:g} % over {n_tests} tests",
        **test,
    )


def winding_experiment(
    *,
    seed: int,
    steps: Sequence[tuple[float, float]] = WINDING_STEPS,
    params: PhysicalParams = REFERENCE,
    **test: Unpack[RunSettings],
) -> ChangeExperiment:
    """Increased inductance and resistance (the paper's section 6.2, Fig. 11).

    One test per ``(L factor, R factor)`` step; by default the nominal actuator, then L +20 % with
    R +13 %, then L +50 % with R +20 %, as the paper's series inductors did.

    Parameters
    ----------
    seed : int
        Experiment seed (see `derive_seeds`).
    steps : sequence of (float, float)
        Multipliers of L and R for each test [-].
    params : PhysicalParams
        Nominal actuator [SI] (default: the reference actuator).
    **test
        ``duration_s``, ``rate_hz``, ``design``, ``noise``: each test's length [s], sample rate
        [Hz], excitation and sensor noise, as in `change_experiment` (`RunSettings`).

    Returns
    -------
    ChangeExperiment
        Changes against ``params``.
    """
    truths = [params.scaled(L=fl, R=fr) for fl, fr in steps]
    return change_experiment(
        truths,
        seed=seed,
        nominal=params,
        name="increased inductance and resistance",
        **test,
    )


def fit_example(
    *,
    seed: int,
    params: PhysicalParams = REFERENCE,
    duration_s: float = 4.0,
    rate_hz: float = 1000.0,
    design: PerturbationDesign | None = None,
    noise: SensorNoise | None = None,
) -> FitExample:
    """One test with measured and model outputs and their R_T^2 (the paper's Figs. 4 and 9).

    Parameters
    ----------
    seed : int
        Experiment seed: the test is run with ``derive_seeds(seed, 1)[0]``, so with the default
        arguments it is test 1 of ``friction_experiment(seed=seed)`` (as the paper's Fig. 9 is).
    params : PhysicalParams
        True actuator [SI] (default: the reference actuator).
    duration_s : float
        Length of the test [s].
    rate_hz : float
        Sample rate [Hz].
    design : PerturbationDesign, optional
        Excitation (default: `PerturbationDesign()`).
    noise : SensorNoise, optional
        Sensor noise (default: the reference noise).

    Returns
    -------
    FitExample
    """
    test_seed = derive_seeds(seed, 1)[0]
    result, t, u, i, w, true = _analyse(params, test_seed, duration_s, rate_hz, design, noise, True)
    model = result.model_output if result.model_output is not None else np.full((2, t.size), np.nan)
    floor = {
        "current": fit_percent(i, true[0]),
        "speed": fit_percent(w, true[1]),
    }
    floor["overall"] = 0.5 * (floor["current"] + floor["speed"])
    return FitExample(
        seed=seed,
        test_seed=test_seed,
        truth=params.as_dict(),
        t=t,
        u=u,
        current=i,
        speed=w,
        current_model=np.asarray(model[0], dtype=float),
        speed_model=np.asarray(model[1], dtype=float),
        current_true=true[0],
        speed_true=true[1],
        fit_percent=dict(result.fit_percent),
        noise_floor_percent=floor,
        estimate=dict(result.parameters),
        std=dict(result.std),
        accepted=result.accepted,
        reasons=tuple(result.reasons),
    )
