"""Acceptance rules (actuator.identification.acceptance) through `actuator.identification.analysis.analyze`.

Every rule gets a record built to trip it: the result must be refused, carry no numbers, and say
what is wrong. The oracle is the construction of the record (we know what we broke), plus a
control (the same record unbroken is accepted).
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest

from actuator.identification.acceptance import AcceptanceConfig, check_estimate, check_raw
from actuator.identification.analysis import AnalysisResult, analyze
from actuator.identification.perturbation import PerturbationDesign, run_test
from actuator.model.params import REFERENCE, DriveLimits, PhysicalParams
from actuator.model.simulate import SensorNoise, Trajectory, simulate

RATE = 1000.0


@cache
def _good() -> Trajectory:
    """A default 4 s test of the reference actuator (accepted: see the control test)."""
    return run_test(REFERENCE, seed=1)


def _signals() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = _good()
    return t.u.copy(), t.i.copy(), t.w.copy()


def _refused(result: AnalysisResult, *fragments: str) -> None:
    assert result.accepted is False
    assert result.parameters == {}
    assert result.std == {}
    text = " | ".join(result.reasons)
    for fragment in fragments:
        assert fragment in text, text


def test_control_the_unbroken_record_is_accepted() -> None:
    u, i, w = _signals()
    result = analyze(u, i, w, RATE, supply_v=24.0, current_limit_a=10.0)
    assert result.accepted, result.reasons
    assert result.reasons == []


def test_missing_sample_rate() -> None:
    u, i, w = _signals()
    _refused(analyze(u, i, w, None), "the sample rate is missing")


@pytest.mark.parametrize("rate", [0.0, -1000.0, float("nan"), float("inf")])
def test_non_positive_or_non_finite_sample_rate(rate: float) -> None:
    u, i, w = _signals()
    _refused(analyze(u, i, w, rate), "the sample rate must be a positive number of Hz", repr(rate))


def test_unequal_lengths() -> None:
    u, i, w = _signals()
    _refused(analyze(u, i, w[:-1], RATE), "unequal lengths", "u: 4000", "w: 3999")


def test_a_few_nan_output_samples_are_missing_data_not_a_refusal() -> None:
    u, i, w = _signals()
    i[100] = np.nan
    i[200] = np.nan
    result = analyze(u, i, w, RATE)
    assert result.accepted, result.reasons
    assert result.missing_samples == {"current": 2, "speed": 0}
    assert result.to_json()["missing_samples"] == {"current": 2, "speed": 0}


def test_nan_in_the_input_still_refuses() -> None:
    u, i, w = _signals()
    u[100] = np.nan
    _refused(analyze(u, i, w, RATE), "voltage u has 1 non-finite sample(s)")


def test_null_samples_from_json_are_missing() -> None:
    u, i, w = _signals()
    i_list: list[float | None] = [float(v) for v in i]
    i_list[5] = None
    w_list: list[float | None] = [float(v) for v in w]
    w_list[5] = None
    result = analyze(u.tolist(), i_list, w_list, RATE)
    assert result.accepted, result.reasons
    assert result.missing_samples == {"current": 1, "speed": 1}


def test_more_missing_samples_than_the_fraction_refuses_with_the_count_and_the_limit() -> None:
    u, i, w = _signals()
    lost = np.random.default_rng(5).choice(np.arange(10, u.size), size=81, replace=False)
    w[lost] = np.nan  # 81 of 4000 = 2.03 %, one more than the 2 % (80) allowed
    result = analyze(u, i, w, RATE)
    _refused(result, "speed w has 81 missing sample(s)", "2.02 % of 4000", "at most 2 % (80)")
    assert result.missing_samples == {"current": 0, "speed": 81}
    w[lost[0]] = w[lost[0] - 1]  # 80: at the limit, accepted
    assert analyze(u, i, w, RATE).accepted


def test_a_long_gap_refuses_with_its_length_and_the_limit() -> None:
    u, i, w = _signals()
    i[1000:1021] = np.nan  # 21 in a row, one more than allowed
    _refused(analyze(u, i, w, RATE), "current i misses 21 consecutive samples from sample 1000", "at most 20")
    i[1020] = 0.0
    assert analyze(u, i, w, RATE).accepted


def test_the_missing_limits_are_configurable() -> None:
    u, i, w = _signals()
    i[1000:1005] = np.nan
    config = AcceptanceConfig(max_missing_run=4)
    _refused(analyze(u, i, w, RATE, config=config), "misses 5 consecutive samples", "at most 4")
    _refused(analyze(u, i, w, RATE, config=AcceptanceConfig(max_missing_fraction=0.001)), "at most 0.1 % (4)")


def test_infinite_sample() -> None:
    u, i, w = _signals()
    w[7] = np.inf
    u[8] = -np.inf
    _refused(
        analyze(u, i, w, RATE),
        "speed w has 1 infinite sample(s)",
        "voltage u has 1 non-finite sample(s)",
    )


def test_shorter_than_one_second() -> None:
    u, i, w = _signals()
    _refused(analyze(u[:500], i[:500], w[:500], RATE), "the record lasts 0.5 s; at least 1 s is needed")


def test_empty_record() -> None:
    _refused(analyze([], [], [], RATE), "the record lasts 0 s")


def test_min_duration_is_configurable() -> None:
    u, i, w = _signals()
    config = AcceptanceConfig(min_duration_s=5.0)
    _refused(analyze(u, i, w, RATE, config=config), "the record lasts 4 s; at least 5 s is needed")


def test_constant_input_has_no_excitation() -> None:
    traj = simulate(REFERENCE, np.full(3000, 2.0), RATE, noise=SensorNoise(), seed=2)
    _refused(analyze(traj.u, traj.i, traj.w, RATE), "the input u is constant: no excitation")


@pytest.mark.parametrize(("name", "label"), [("i", "current i"), ("w", "speed w")])
def test_dead_sensor(name: str, label: str) -> None:
    u, i, w = _signals()
    signals = {"i": i, "w": w}
    signals[name] = np.zeros_like(u)
    _refused(analyze(u, signals["i"], signals["w"], RATE), f"{label} never changes", "dead")


def test_too_little_excitation_from_a_tiny_amplitude() -> None:
    # 10 mV RMS against 0.05 A / 1 rad/s sensor noise: the estimate is far too uncertain.
    traj = run_test(REFERENCE, seed=1, design=PerturbationDesign(amplitude_v=0.01, offset_v=0.0))
    _refused(analyze(traj.u, traj.i, traj.w, RATE), "too little excitation", "raise the test amplitude")


def test_too_little_excitation_by_the_relative_std_threshold() -> None:
    # The same good record against a threshold below its relative std (~0.05 % for R).
    u, i, w = _signals()
    config = AcceptanceConfig(max_relative_std=1e-5)
    result = analyze(u, i, w, RATE, config=config)
    _refused(result, "too little excitation: the estimate is too uncertain")
    assert len(result.reasons) == 1


def test_clipped_current() -> None:
    u, i, w = _signals()
    level = float(np.quantile(i, 0.9))
    clipped = np.minimum(i, level)  # 10 % of the samples sit at the top
    _refused(analyze(u, clipped, w, RATE), "current i is clipped", "maximum", "10.0 % of the samples")


def test_clipped_speed_at_its_minimum() -> None:
    u, i, w = _signals()
    level = float(np.quantile(w, 0.2))
    _refused(analyze(u, i, np.maximum(w, level), RATE), "speed w is clipped", "minimum")


def test_commanded_voltage_beyond_the_supply() -> None:
    # The same samples through an amplifier gain of 2.5: up to ~28 V at the motor.
    u, i, w = _signals()
    assert 2.5 * np.abs(u).max() > 24.0 > np.abs(u).max()
    _refused(
        analyze(u, i, w, RATE, amplifier_gain=2.5, supply_v=24.0),
        "the commanded motor voltage exceeds the 24 V supply",
    )
    assert analyze(u, i, w, RATE, amplifier_gain=1.0, supply_v=24.0).accepted


def test_current_at_the_drive_limit() -> None:
    traj = run_test(REFERENCE, seed=1, limits=DriveLimits(supply_v=24.0, current_limit_a=3.0))
    assert traj.current_limited
    _refused(
        analyze(traj.u, traj.i, traj.w, RATE, current_limit_a=3.0),
        "at the drive's 3 A limit",
        "the drive saturated",
    )


def test_fit_below_threshold_with_an_unrelated_speed() -> None:
    u, i, _ = _signals()
    other = run_test(REFERENCE, seed=2)  # a speed record of another test: starts at rest, plausible
    result = analyze(u, i, other.w, RATE)
    _refused(result, "the model fit R_T^2 is", "below the 90 % threshold")
    assert result.fit_percent["overall"] < 90.0


def test_fit_below_threshold_with_a_nonlinear_speed_sensor() -> None:
    # A saturating (tanh) speed sensor: the linear model cannot explain it.
    u, i, w = _signals()
    m = float(np.abs(w).max())
    _refused(analyze(u, i, m * np.tanh(3.0 * w / m), RATE), "the model fit R_T^2 is", "below the 90 %")


def test_record_not_starting_at_rest() -> None:
    # The last 4 s of a 5 s test: the motor is already turning at the first sample.
    traj = run_test(REFERENCE, seed=1, duration_s=5.0)
    cut = slice(1000, None)
    _refused(analyze(traj.u[cut], traj.i[cut], traj.w[cut], RATE), "does not start at rest")


def test_non_physical_transform_from_a_model_with_negative_ke() -> None:
    # Stable plant (R D + Kt Ke > 0) with Ke < 0: with Kt = Ke the mechanical side comes out negative.
    bad = PhysicalParams(R=1.0, L=1.25e-3, D=3e-4, J=1e-4, Kt=0.05, Ke=-0.001)
    traj = run_test(bad, seed=1)
    _refused(analyze(traj.u, traj.i, traj.w, RATE), "non-physical parameters", "Ke = -0.001")


def test_negative_ke_data_with_a_known_ke_gives_a_clear_answer() -> None:
    # The same data with Ke given: Ke is not estimated, so the negative estimate of Ke must either
    # be ignored or refused with reasons, never crash the analysis.
    bad = PhysicalParams(R=1.0, L=1.25e-3, D=3e-4, J=1e-4, Kt=0.05, Ke=-0.001)
    traj = run_test(bad, seed=1)
    result = analyze(traj.u, traj.i, traj.w, RATE, known={"Ke": 0.05})
    assert result.accepted or result.reasons
    if not result.accepted:
        assert result.parameters == {}


def test_check_estimate_refuses_non_physical_values() -> None:
    params = {"R": 1.0, "L": 1e-3, "D": -1e-4, "J": 1e-4, "Kt": 0.05, "Ke": float("nan")}
    reasons = check_estimate(params, dict.fromkeys(params, 0.0), {"overall": 99.0}, AcceptanceConfig())
    assert len(reasons) == 1
    assert "non-physical parameters" in reasons[0]
    assert "D = -0.0001" in reasons[0] and "Ke = nan" in reasons[0]
    assert "R =" not in reasons[0]


def test_check_estimate_refuses_one_poor_output_even_with_a_good_overall_fit() -> None:
    params = REFERENCE.as_dict()
    std = {k: 0.01 * v for k, v in params.items()}
    fits = {"current": 75.0, "speed": 99.0, "overall": 90.5}
    reasons = check_estimate(params, std, fits, AcceptanceConfig())
    assert reasons == ["the current fit R_T^2 is 75.0 %, below the 80 % threshold for one output"]
    assert (
        check_estimate(params, std, {"current": 95.0, "speed": 99.0, "overall": 97.0}, AcceptanceConfig())
        == []
    )


def test_check_estimate_names_every_vague_parameter() -> None:
    params = REFERENCE.as_dict()
    std = {k: 0.01 * v for k, v in params.items()}
    std["D"] = 0.5 * params["D"]
    std["J"] = 0.3 * params["J"]
    reasons = check_estimate(
        params, std, {"current": 99.0, "speed": 99.0, "overall": 99.0}, AcceptanceConfig()
    )
    assert len(reasons) == 1
    assert "D +/-50 %" in reasons[0] and "J +/-30 %" in reasons[0] and "R +/-" not in reasons[0]


def test_unsupported_known_key() -> None:
    u, i, w = _signals()
    _refused(analyze(u, i, w, RATE, known={"R": 1.0}), "unsupported key(s) ['R']", "use Ke, Kt or J")


@pytest.mark.parametrize(
    ("known", "fragment"),
    [({"Ke": -0.05}, "Ke must be a positive number"), ({"Kt": 0.05, "J": 1e-4}, "give Kt or J, not both")],
)
def test_bad_known_values(known: dict[str, float], fragment: str) -> None:
    u, i, w = _signals()
    _refused(analyze(u, i, w, RATE, known=known), fragment)


def test_check_raw_reports_every_structural_problem_at_once() -> None:
    signals = {"u": np.ones(10), "i": np.array([np.nan] * 9), "w": np.zeros(10)}
    reasons = check_raw(signals, None, AcceptanceConfig())
    assert len(reasons) == 3
    assert "sample rate is missing" in reasons[0]
    assert "unequal lengths" in reasons[1]
    assert "current i has 9 missing sample(s)" in reasons[2] and "at most 2 % (0)" in reasons[2]
