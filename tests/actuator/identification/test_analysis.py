"""End-to-end estimation (actuator.identification.analysis): from a simulated test to R, L, D, J, Kt, Ke.

Oracle: the truth of the simulation. An accepted estimate must lie within 4 reported standard
deviations of the truth for every parameter (|z| > 4 has probability 6e-5 per parameter for a
correct std), with known constants, other parameter sets, amplifier gains and sample rates.
"""

from __future__ import annotations

import numpy as np
import pytest

from actuator.identification.analysis import AnalysisResult, analyze, fit_percent
from actuator.identification.perturbation import PerturbationDesign, run_test, split_seed
from actuator.model.params import PARAMETER_NAMES, REFERENCE, Constants, PhysicalParams
from actuator.model.simulate import Quantisation, SensorNoise, Trajectory, simulate

OTHER = PhysicalParams(R=2.0, L=3e-3, D=1e-3, J=5e-4, Kt=0.1, Ke=0.1)


def _assert_within(result: AnalysisResult, truth: PhysicalParams, n_std: float = 4.0) -> None:
    assert result.accepted, result.reasons
    assert list(result.parameters) == list(PARAMETER_NAMES)
    for k, t in truth.as_dict().items():
        est, std = result.parameters[k], result.std[k]
        assert abs(est - t) <= n_std * std + 1e-12 * abs(t), f"{k}: {est} vs {t} +/- {std}"


def _fits_sane(result: AnalysisResult) -> None:
    f = result.fit_percent
    assert 95.0 < f["current"] <= 100.0
    assert 85.0 < f["speed"] <= 100.0
    # overall is the mean of the unrounded fits; each is rounded to 1e-3.
    assert f["overall"] == pytest.approx(0.5 * (f["current"] + f["speed"]), abs=1.5e-3)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_default_test_of_the_reference_is_accepted_and_within_4_std(seed: int) -> None:
    traj = run_test(REFERENCE, seed=seed)
    result = analyze(traj.u, traj.i, traj.w, 1000.0, supply_v=24.0, current_limit_a=10.0)
    _assert_within(result, REFERENCE)
    _fits_sane(result)
    assert result.reasons == []
    # The relative precision of a 4 s test is well inside the acceptance threshold.
    assert all(result.std[k] < 0.05 * result.parameters[k] for k in PARAMETER_NAMES)
    assert result.parameters["Kt"] == result.parameters["Ke"]


def test_fit_percent_matches_the_definition_with_the_true_model() -> None:
    # With the true model output, 1 - var(noise)/var(y): the reported fit (at the estimate) is
    # within 0.1 percentage point of the fit of the truth, for both outputs.
    traj = run_test(REFERENCE, seed=4)
    result = analyze(traj.u, traj.i, traj.w, 1000.0)
    truth_current = 100 * (1 - np.var(traj.i - traj.i_true) / np.var(traj.i))
    truth_speed = 100 * (1 - np.var(traj.w - traj.w_true) / np.var(traj.w))
    assert result.fit_percent["current"] == pytest.approx(truth_current, abs=0.1)
    assert result.fit_percent["speed"] == pytest.approx(truth_speed, abs=0.1)


def test_fit_percent_closed_forms(rng: np.random.Generator) -> None:
    y = rng.standard_normal(5000)
    assert fit_percent(y, y) == 100.0
    assert fit_percent(y - y.mean(), np.zeros_like(y)) == pytest.approx(0.0, abs=1e-12)
    e = 0.5 * rng.standard_normal(5000)
    assert fit_percent(y, y - e) == pytest.approx(100 * (1 - np.var(e) / np.var(y)), rel=1e-12)
    assert fit_percent(np.full(10, 3.0), np.zeros(10)) == 0.0


def test_known_ke_fixes_ke_and_kt() -> None:
    traj = run_test(REFERENCE, seed=1)
    result = analyze(traj.u, traj.i, traj.w, 1000.0, known={"Ke": 0.05})
    _assert_within(result, REFERENCE)
    assert result.parameters["Ke"] == 0.05
    assert result.parameters["Kt"] == 0.05
    assert result.std["Ke"] == 0.0 and result.std["Kt"] == 0.0
    assert result.std["J"] > 0.0


def test_known_j_fixes_j_and_estimates_kt() -> None:
    traj = run_test(REFERENCE, seed=1)
    result = analyze(traj.u, traj.i, traj.w, 1000.0, known={"J": 1e-4})
    _assert_within(result, REFERENCE)
    assert result.parameters["J"] == 1e-4
    assert result.std["J"] == 0.0 and result.std["Kt"] > 0.0


@pytest.mark.parametrize("known_key", ["J", "Kt"])
def test_known_j_or_kt_recovers_a_motor_with_kt_unequal_to_ke(known_key: str) -> None:
    truth = REFERENCE.with_values(Kt=0.06)
    traj = run_test(truth, seed=1)
    result = analyze(traj.u, traj.i, traj.w, 1000.0, known={known_key: getattr(truth, known_key)})
    _assert_within(result, truth)
    assert result.parameters["Kt"] != pytest.approx(result.parameters["Ke"], rel=0.05)


def test_kt_equals_ke_on_a_motor_with_kt_unequal_to_ke_scales_the_mechanics() -> None:
    # Without a known constant the Kt = Ke closure gives J, D and Kt scaled by Ke/Kt (5/6):
    # R, L and Ke are still right, the others are off by many std.
    truth = REFERENCE.with_values(Kt=0.06)
    traj = run_test(truth, seed=1)
    result = analyze(traj.u, traj.i, traj.w, 1000.0)
    scaled = truth.scaled(J=5 / 6, D=5 / 6, Kt=5 / 6)
    _assert_within(result, scaled)
    assert abs(result.parameters["J"] - truth.J) > 10 * result.std["J"]


KT_NE_KE = REFERENCE.with_values(Kt=0.05, Ke=0.045)


@pytest.mark.parametrize(
    "known", [{"Kt": 0.05}, {"J": 1e-4}, {"Kt": 0.05, "Ke": 0.045}, {"J": 1e-4, "Ke": 0.045}]
)
def test_kt_unequal_to_ke_is_recovered_within_3_std_when_kt_or_j_is_known(known: dict[str, float]) -> None:
    traj = run_test(KT_NE_KE, seed=21)
    result = analyze(traj.u, traj.i, traj.w, 1000.0, known=known)
    _assert_within(result, KT_NE_KE, n_std=3.0)
    for k, v in known.items():
        assert result.parameters[k] == v and result.std[k] == 0.0
    assert result.diagnostics["closure"] == ("Kt known" if "Kt" in known else "J known") + (
        "; Ke known" if "Ke" in known else ""
    )


@pytest.mark.parametrize("known", [None, {"Ke": 0.045}])
def test_with_ke_known_or_nothing_kt_unequal_to_ke_is_accepted_with_the_scale_of_kt_equal_ke(
    known: dict[str, float] | None,
) -> None:
    # The identifiability limit (actuator.identification.physics): R, L, Ke, D/J and Kt/J are identified, the
    # scale of J, D and Kt is not. A known Ke does not fix it, so Kt = Ke still does: J, D and Kt
    # come out scaled by Ke/Kt = 0.9 (10 % low, far outside their std), the rest is right.
    traj = run_test(KT_NE_KE, seed=21)
    result = analyze(traj.u, traj.i, traj.w, 1000.0, known=known)
    _assert_within(result, KT_NE_KE.scaled(J=0.9, D=0.9, Kt=0.9), n_std=3.0)
    assert result.parameters["Kt"] == result.parameters["Ke"]
    assert (KT_NE_KE.J - result.parameters["J"]) > 20 * result.std["J"]
    assert result.diagnostics["closure"].startswith("Kt = Ke (assumed)")


@pytest.mark.parametrize("known", [{"Kt": float("nan")}, {"J": -1e-4}, {"Ke": 0.0}, {"R": 1.0}])
def test_a_bad_known_block_is_refused_with_a_reason(known: dict[str, float]) -> None:
    traj = run_test(REFERENCE, seed=21)
    result = analyze(traj.u, traj.i, traj.w, 1000.0, known=known)
    assert not result.accepted and result.parameters == {}
    assert result.reasons[0].startswith("known: ")


@pytest.mark.parametrize("seed", [0, 1])
def test_another_parameter_set_is_recovered(seed: int) -> None:
    traj = run_test(OTHER, seed=seed)
    result = analyze(traj.u, traj.i, traj.w, 1000.0, supply_v=24.0, current_limit_a=10.0)
    _assert_within(result, OTHER)


def test_amplifier_gain_is_taken_into_account() -> None:
    c = Constants(amplifier_gain=2.0, gear_ratio=5.0, screw_lead_m=0.01)
    design = PerturbationDesign(amplitude_v=1.0, offset_v=1.0)
    traj = run_test(REFERENCE, seed=1, constants=c, design=design)
    _assert_within(analyze(traj.u, traj.i, traj.w, 1000.0, amplifier_gain=2.0), REFERENCE)
    # Ignoring the gain (c1 = Ag/L read as 1/L) halves L and R.
    wrong = analyze(traj.u, traj.i, traj.w, 1000.0, amplifier_gain=1.0)
    assert wrong.parameters["L"] == pytest.approx(0.5 * REFERENCE.L, rel=0.02)
    assert wrong.parameters["R"] == pytest.approx(0.5 * REFERENCE.R, rel=0.02)


@pytest.mark.parametrize("rate", [500.0, 2000.0])
def test_other_sample_rates(rate: float) -> None:
    traj = run_test(REFERENCE, seed=1, rate_hz=rate)
    _assert_within(analyze(traj.u, traj.i, traj.w, rate), REFERENCE)


def test_prbs_and_zero_mean_designs() -> None:
    for design in (PerturbationDesign(signal="prbs"), PerturbationDesign(offset_v=0.0)):
        traj = run_test(REFERENCE, seed=1, design=design)
        _assert_within(analyze(traj.u, traj.i, traj.w, 1000.0), REFERENCE)


def test_quantised_sensors_are_still_recovered() -> None:
    # 12-bit ADC steps (20 A / 2048, 0.5 rad/s) add ~LSB/sqrt(12) of white noise: below the
    # sensor noise, so the estimate stays within 4 std.
    traj = run_test(REFERENCE, seed=0, quantisation=Quantisation())
    _assert_within(analyze(traj.u, traj.i, traj.w, 1000.0), REFERENCE)


def test_a_larger_friction_is_seen() -> None:
    # +20 % friction is many std away from the nominal D.
    truth = REFERENCE.scaled(D=1.2)
    traj = run_test(truth, seed=2)
    result = analyze(traj.u, traj.i, traj.w, 1000.0)
    _assert_within(result, truth)
    assert result.parameters["D"] - REFERENCE.D > 10 * result.std["D"]


def test_keep_model_output_and_json_contract() -> None:
    traj = run_test(REFERENCE, seed=1)
    result = analyze(traj.u, traj.i, traj.w, 1000.0, keep_model_output=True)
    assert result.model_output is not None and result.model_output.shape == (2, traj.u.size)
    # The model output follows the true noise-free response to a small fraction of its range.
    assert np.abs(result.model_output[1] - traj.w_true).max() < 0.02 * np.abs(traj.w_true).max()
    data = result.to_json()
    assert {"parameters", "std", "fit_percent", "accepted", "reasons"} <= set(data)
    assert set(data["fit_percent"]) == {"current", "speed", "overall"}
    assert data["diagnostics"]["samples"] == traj.u.size
    assert analyze(traj.u, traj.i, traj.w, 1000.0).model_output is None


def test_analysis_is_deterministic() -> None:
    traj = run_test(REFERENCE, seed=1)
    a = analyze(traj.u, traj.i, traj.w, 1000.0)
    b = analyze(traj.u, traj.i, traj.w, 1000.0)
    assert a.parameters == b.parameters and a.std == b.std


def test_zero_mean_test_with_coulomb_friction_is_refused_with_a_reason() -> None:
    """Coulomb friction with a motor that keeps reversing biases J by ~5 % (bench/estimation.py):
    such a record is refused, naming the remedy, instead of giving numbers outside 3 std + 2 %."""
    tr = run_test(REFERENCE, seed=3, design=PerturbationDesign(offset_v=0.0), coulomb_nm=0.025)
    result = analyze(tr.u, tr.i, tr.w, 1000.0)
    assert result.accepted is False and result.parameters == {}
    assert "reverses" in result.reasons[0] and "DC offset" in result.reasons[0]
    # The same plant tested with the default design (a DC offset) is accepted and J is right.
    tr = run_test(REFERENCE, seed=3, coulomb_nm=0.025)
    result = analyze(tr.u, tr.i, tr.w, 1000.0)
    assert result.accepted
    assert abs(result.parameters["J"] / REFERENCE.J - 1) < 3 * result.std["J"] / REFERENCE.J + 0.02
    assert result.diagnostics["coulomb"]["torque_Nm"] == pytest.approx(0.025, rel=0.1)


def _lose_frames(
    traj_i: np.ndarray, traj_w: np.ndarray, fraction: float, seed: int
) -> tuple[np.ndarray, ...]:
    """Current and speed with a random ``fraction`` of the samples lost (NaN in both: one CAN
    frame carries both), as a gateway records lost TestData frames."""
    lost = np.random.default_rng(seed).random(traj_i.size) < fraction
    i, w = traj_i.copy(), traj_w.copy()
    i[lost] = np.nan
    w[lost] = np.nan
    return i, w, lost


@pytest.mark.parametrize("fraction", [0.001, 0.01])
def test_lost_output_samples_are_left_out_and_the_std_grows_accordingly(fraction: float) -> None:
    traj = run_test(REFERENCE, seed=11)
    complete = analyze(traj.u, traj.i, traj.w, 1000.0)
    i, w, lost = _lose_frames(traj.i, traj.w, fraction, seed=11)
    result = analyze(traj.u, i, w, 1000.0)
    assert result.accepted, result.reasons
    n_lost = int(lost.sum())
    assert n_lost > 0 and result.missing_samples == {"current": n_lost, "speed": n_lost}
    _assert_within(result, REFERENCE, n_std=3.0)
    # Random losses take information in proportion: std x sqrt(n / n_observed), within 10 %.
    scale = np.sqrt(lost.size / (lost.size - n_lost))
    for k in PARAMETER_NAMES:
        assert result.std[k] == pytest.approx(scale * complete.std[k], rel=0.1), k
    # The fit is computed on the observed samples.
    assert 95.0 < result.fit_percent["current"] <= 100.0


def test_independent_losses_of_each_output_are_counted_apart() -> None:
    traj = run_test(REFERENCE, seed=12)
    i, w = traj.i.copy(), traj.w.copy()
    i[[50, 700, 3000]] = np.nan
    w[[900, 2500]] = np.nan
    result = analyze(traj.u, i, w, 1000.0)
    assert result.missing_samples == {"current": 3, "speed": 2}
    _assert_within(result, REFERENCE, n_std=3.0)


@pytest.mark.slow
def test_z_scores_with_one_percent_lost_samples_have_unit_spread() -> None:
    # 40 seeded tests with 1 % of the frames lost: z = (estimate - truth) / std. With a correct
    # std the spread of 40 z-scores has a relative standard error 1/sqrt(78) = 11 %; the band
    # 0.7..1.3 is -2.7..+2.7 SE. The mean z is within 0.6 (3.8 SE of the mean).
    zs = []
    for seed in range(40):
        traj = run_test(REFERENCE, seed=500 + seed)
        i, w, _ = _lose_frames(traj.i, traj.w, 0.01, seed=500 + seed)
        r = analyze(traj.u, i, w, 1000.0)
        assert r.accepted, r.reasons
        zs.append([(r.parameters[k] - getattr(REFERENCE, k)) / r.std[k] for k in PARAMETER_NAMES])
    z = np.array(zs)
    spread = z.std(axis=0, ddof=1)
    assert np.all((spread > 0.7) & (spread < 1.3)), dict(zip(PARAMETER_NAMES, spread, strict=True))
    assert np.all(np.abs(z.mean(axis=0)) < 0.6), z.mean(axis=0)


def _gateway_default_test(seed: int, jitter_s: float) -> Trajectory:
    """The gateway's default test (`gateway.can.TestPlan()`: 4 s at 1 kHz of the default
    `PerturbationDesign`) as the protocol carries it: u on the 12.5 mV step the node applies,
    current and speed rounded to 5 mA and 0.25 rad/s, the reference sensor noise; and the node's
    loop ticking with a timing jitter of ``jitter_s``."""
    excitation, noise = split_seed(seed)
    u = PerturbationDesign().input(4000, 1000.0, excitation)
    u = 0.0125 * np.round(u / 0.0125)
    q = Quantisation(i=0.005, w=0.25, x=5e-7)
    return simulate(REFERENCE, u, 1000.0, noise=SensorNoise(), quantisation=q, seed=noise, jitter_s=jitter_s)


@pytest.mark.slow
@pytest.mark.parametrize("jitter_s", [0.0, 100e-6])
def test_std_is_calibrated_at_the_gateway_default_design(jitter_s: float) -> None:
    # z = (estimate - truth) / std over 200 seeded tests: for a calibrated std its spread has a
    # relative standard error 1/sqrt(398) = 5 %, so 0.85..1.15 is +/-3 SE. A 100 us jitter of the
    # node's loop (10 % of the period) adds a current error ~ d dI/dt, which is what L is fitted
    # on: the inverse information alone (white residuals assumed) then understates the std of L
    # by ~15-25 % (z spread 1.1-1.3); the sandwich covariance of actuator.identification.refine does not.
    z, white_over_reported = [], []
    for seed in range(200):
        tr = _gateway_default_test(9000 + seed, jitter_s)
        r = analyze(tr.u, tr.i, tr.w, 1000.0)
        assert r.accepted, r.reasons
        z.append([(r.parameters[k] - getattr(REFERENCE, k)) / r.std[k] for k in PARAMETER_NAMES])
        white_over_reported.append(r.diagnostics["std_white_noise"]["L"] / r.std["L"])
    spread = dict(zip(PARAMETER_NAMES, np.std(z, axis=0, ddof=1), strict=True))
    assert all(0.85 <= s <= 1.15 for s in spread.values()), spread
    assert np.all(np.abs(np.mean(z, axis=0)) < 0.25)  # 3.5 standard errors of the mean
    ratio = float(np.mean(white_over_reported))
    if jitter_s > 0:
        assert ratio < 0.92, ratio  # the effect is real: the white-noise std of L is too small
    else:
        assert 0.97 < ratio < 1.03, ratio  # white residuals: the sandwich is the information


def test_lost_samples_with_coulomb_friction_still_give_the_friction_torque() -> None:
    # The score test, the larger fit and its likelihood ratio all use the observed samples only.
    traj = run_test(REFERENCE, seed=3, coulomb_nm=0.025)
    i, w, lost = _lose_frames(traj.i, traj.w, 0.01, seed=3)
    result = analyze(traj.u, i, w, 1000.0)
    assert result.accepted, result.reasons
    assert result.missing_samples == {"current": int(lost.sum()), "speed": int(lost.sum())}
    assert result.diagnostics["coulomb"]["torque_Nm"] == pytest.approx(0.025, rel=0.1)
    assert abs(result.parameters["J"] / REFERENCE.J - 1) < 3 * result.std["J"] / REFERENCE.J + 0.02
