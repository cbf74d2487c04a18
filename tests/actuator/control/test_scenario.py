"""Closed-loop scenarios (actuator.control.scenario): the TOML contract, the CSV contract, and the issue's
control and accommodation targets, run on the scenario files of docs/scenarios (the same runs that
draw the documentation's figures).

Oracles: the design's own predictions (overshoot, 2 % settling time) with the issue's tolerances;
the true plant (for the identified design); the fault-free run of the same scenario.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from actuator.control import CSV_COLUMNS, Scenario, ScenarioError, parse_scenario, run_scenario
from actuator.control.loop import ControlStep, design_loop
from actuator.control.pip import design_pip, step_metrics
from actuator.model.drive import Drive, SensorFault
from actuator.model.simulate import SensorNoise

SCENARIOS = Path(__file__).resolve().parents[3] / "docs" / "scenarios"

DOCS_EXAMPLE = """
duration_s = 10.0
rate_hz = 1000.0
seed = 1
[plant]
scale = {R = 1.0, L = 1.0, D = 1.2, J = 1.0, Kt = 1.0}
coulomb_Nm = 0.0
[setpoint]
kind = "steps"
amplitude_m = 0.005
period_s = 4.0
[control]
wn_hz = 2.0
zeta = 0.5
[fdia]
enabled = true
[[fault]]
sensor = "velocity"
kind = "loss"
start_s = 2.8
end_s = 7.4
magnitude = 0.0
"""


def _load(name: str, **changes: Any) -> Scenario:
    data = tomllib.loads((SCENARIOS / name).read_text())
    data.update(changes)
    return parse_scenario(data)


def _rms(c: dict[str, np.ndarray], t0: float = 0.0, t1: float = math.inf) -> float:
    on = (c["t"] >= t0) & (c["t"] < t1)
    return float(np.sqrt(np.mean((c["x_true"][on] - c["x_demand"][on]) ** 2)))


# --- the TOML contract -----------------------------------------------------------------------------


def test_the_docs_example_parses() -> None:
    s = parse_scenario(tomllib.loads(DOCS_EXAMPLE))
    assert s.duration_s == 10.0 and s.seed == 1 and s.fdia_enabled
    assert s.plant.D == pytest.approx(1.2 * 3.0e-4)
    assert s.setpoint.kind == "steps" and s.setpoint.amplitude_m == 0.005
    (f,) = s.faults
    assert (f.sensor, f.kind, f.start_s, f.end_s) == ("velocity", "loss", 2.8, 7.4)


def test_the_plant_is_the_nameplate_times_the_scale() -> None:
    s = parse_scenario({"plant": {"nameplate": {"R": 2.0, "J": 5e-4}, "scale": {"J": 1.1}, "quantise": True}})
    assert (s.nameplate.R, s.nameplate.J, s.nameplate.L) == (2.0, 5e-4, 1.25e-3)
    assert (s.plant.R, s.plant.J) == (2.0, pytest.approx(5.5e-4)) and s.quantise


def test_an_empty_scenario_takes_the_documented_defaults() -> None:
    s = parse_scenario({})
    assert (s.duration_s, s.rate_hz, s.wn_hz, s.zeta, s.design_model) == (10.0, 1000.0, 2.0, 0.5, "nominal")
    assert s.faults == () and s.fdia_enabled


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"durations": 3}, r"scenario: unknown key 'durations'; allowed: control, duration_s"),
        ({"plant": {"scal": {}}}, r"\[plant\]: unknown key 'scal'; allowed: coulomb_Nm"),
        ({"plant": {"scale": {"Q": 1.0}}}, r"\[plant\] scale: unknown key 'Q'; allowed: D, J, Ke, Kt, L, R"),
        ({"plant": {"scale": {"D": 0.0}}}, r"\[plant\] scale D: must be > 0"),
        ({"plant": {"nameplate": {"R": -2.0}}}, r"\[plant\] nameplate R: must be > 0"),
        ({"plant": {"nameplate": {"Rs": 2.0}}}, r"\[plant\] nameplate: unknown key 'Rs'"),
        ({"plant": {"quantise": 1}}, r"\[plant\] quantise: must be true or false"),
        ({"duration_s": -1.0}, r"scenario duration_s: must be > 0"),
        ({"duration_s": "ten"}, r"scenario duration_s: must be a finite number, got 'ten' \(str\)"),
        ({"rate_hz": True}, r"scenario rate_hz: must be a finite number, got True \(bool\)"),
        ({"seed": 1.5}, r"scenario seed: must be a non-negative integer"),
        ({"setpoint": {"kind": "ramp"}}, r"\[setpoint\] kind: must be one of steps, sine, hold; got 'ramp'"),
        ({"control": {"design_model": "estimated"}}, r"design_model: must be one of nominal, identified"),
        ({"control": {"zeta": 0}}, r"\[control\] zeta: must be > 0"),
        ({"fdia": {"enabled": "yes"}}, r"\[fdia\] enabled: must be true or false"),
        ({"fdia": 3}, r"\[fdia\] must be a table"),
        (
            {"fault": [{"sensor": "speed", "kind": "loss", "start_s": 1}]},
            r"#1 sensor: must be one of current",
        ),
        ({"fault": [{"sensor": "current", "kind": "spike", "start_s": 1}]}, r"#1 kind: must be one of loss"),
        ({"fault": [{"sensor": "current", "kind": "loss"}]}, r"\[\[fault\]\] #1: missing key 'start_s'"),
        (
            {"fault": [{"sensor": "current", "kind": "loss", "start_s": 2, "end_s": 1}]},
            r"#1 end_s: must be > 2",
        ),
        (
            {"fault": [{"sensor": "current", "kind": "loss", "start_s": 1, "magnitude": 2}]},
            r"kind 'loss' takes no magnitude",
        ),
        (
            {"fault": [{"sensor": "current", "kind": "bias", "start_s": 1, "size": 2}]},
            r"#1: unknown key 'size'",
        ),
    ],
)
def test_bad_scenarios_are_refused_naming_the_key_and_what_is_allowed(
    data: dict[str, Any], message: str
) -> None:
    with pytest.raises(ScenarioError, match=message):
        parse_scenario(data)


def test_scenario_error_is_a_value_error() -> None:
    assert issubclass(ScenarioError, ValueError)


# --- the CSV contract, determinism -----------------------------------------------------------------


def test_columns_are_the_csv_contract_one_row_per_step_and_deterministic() -> None:
    s = parse_scenario(tomllib.loads(DOCS_EXAMPLE) | {"duration_s": 3.2})
    a = run_scenario(s).csv_columns()
    b = run_scenario(s).csv_columns()
    assert tuple(a) == CSV_COLUMNS == (
        "t", "x_demand", "x_true", "x_meas", "x_used", "w_true", "w_meas", "w_used",
        "i_true", "i_meas", "i_used", "i_demand", "fault_current", "fault_velocity", "fault_position",
    )  # fmt: skip
    assert all(v.shape == (3200,) for v in a.values())
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert np.allclose(np.diff(a["t"]), 1e-3)
    other = run_scenario(parse_scenario(tomllib.loads(DOCS_EXAMPLE) | {"duration_s": 3.2, "seed": 2}))
    assert not np.array_equal(a["w_meas"], other.columns["w_meas"])


def test_used_signals_are_the_measurement_or_the_reconstruction_while_flagged() -> None:
    c = run_scenario(_load("fig8_current_then_speed.toml", duration_s=6.0)).columns
    for flag, used, meas, hat in (
        ("fault_current", "i_used", "i_meas", "i_hat"),
        ("fault_velocity", "w_used", "w_meas", "w_hat"),
    ):
        on = c[flag] > 0.5
        assert on.any() and (~on).any()
        assert np.array_equal(c[used][~on], c[meas][~on])
        assert np.array_equal(c[used][on], c[hat][on])
    assert set(np.unique(c["fault_current"])) <= {0.0, 1.0}


# --- control -------------------------------------------------------------------------------------------


def test_matched_step_has_the_designed_overshoot_settling_and_no_steady_state_error() -> None:
    r = run_scenario(_load("fig5_step.toml"))
    c, d = r.columns, r.design.pip
    up = c["t"] < 2.0
    overshoot, settling = step_metrics(c["t"][up], c["x_true"][up], 0.001)
    assert overshoot == pytest.approx(16.3, abs=2.0)
    assert settling == pytest.approx(d.settling_s, rel=0.15)
    hold = (c["t"] >= 1.5) & (c["t"] < 2.0)  # 1.5 s after the step: settled
    assert abs(np.mean(c["x_true"][hold] - 0.001)) < 0.5e-6  # 0.05 % of the step
    assert not any(c[k].any() for k in ("fault_current", "fault_velocity", "fault_position"))


def test_a_step_that_saturates_the_current_overshoots_at_most_5_points_more() -> None:
    small = run_scenario(_load("fig5_step.toml", duration_s=2.0)).columns
    big = run_scenario(_load("fig5_saturating_step.toml", duration_s=2.0)).columns
    assert np.sum(np.abs(big["i_demand"]) >= 10.0 - 1e-12) >= 10  # it does saturate
    assert np.abs(small["i_demand"]).max() < 10.0
    ov_small, _ = step_metrics(small["t"], small["x_true"], 0.001)
    ov_big, settling = step_metrics(big["t"], big["x_true"], 0.005)
    assert ov_big <= ov_small + 5.0
    assert settling < 1.0  # and it settles: no wind-up


def test_d_and_j_off_by_30_percent_stays_stable_and_identified_design_brings_it_back() -> None:
    nominal = run_scenario(_load("fig5_friction_inertia_nominal.toml"))
    identified = run_scenario(_load("fig5_friction_inertia_identified.toml"))
    truth = identified.design.params
    plant = _load("fig5_friction_inertia_nominal.toml").plant
    assert identified.identification is not None and identified.identification.accepted
    assert truth.D == pytest.approx(plant.D, rel=0.05) and truth.J == pytest.approx(plant.J, rel=0.02)
    # The identified gains are those designed on the true plant.
    on_truth = design_pip(plant)
    got = identified.design.pip
    assert (got.k_w, got.k_x, got.k_i) == pytest.approx((on_truth.k_w, on_truth.k_x, on_truth.k_i), rel=0.02)
    results = {}
    for name, r in (("nominal", nominal), ("identified", identified)):
        c = r.columns
        up = c["t"] < 2.0
        ov, st = step_metrics(c["t"][up], c["x_true"][up], 0.001)
        results[name] = (ov, st)
        assert abs(c["x_true"][1900:2000].mean() - 0.001) < 1e-6  # stable: it settles on the demand
    design = identified.design.pip
    ov_id, st_id = results["identified"]
    assert ov_id == pytest.approx(16.3, abs=2.0)
    assert st_id == pytest.approx(design.settling_s, rel=0.15)
    assert abs(ov_id - design.overshoot_percent) < abs(results["nominal"][0] - design.overshoot_percent)


# --- accommodation (the paper's Figs. 6, 7, 8) ---------------------------------------------------


def test_speed_loss_oscillates_without_accommodation_and_is_accommodated_with_it() -> None:
    off = run_scenario(_load("fig6_speed_loss_fdia_off.toml")).columns
    on = run_scenario(_load("fig7_speed_loss_fdia_on.toml")).columns
    base = run_scenario(_load("fig7_speed_loss_fdia_on.toml", fault=[])).columns
    window = (2.8, 7.4)  # tracking RMS over the fault
    assert _rms(off, *window) >= 3.0 * _rms(base, *window)
    assert _rms(on, *window) <= 1.25 * _rms(base, *window)
    assert _rms(on) <= 1.25 * _rms(base)
    for c in (off, on):  # detection runs either way: the flag is the same
        flagged = np.flatnonzero(c["fault_velocity"] > 0.5)
        assert 2.8 <= c["t"][flagged[0]] <= 2.8 + 0.030
        assert 7.4 <= c["t"][flagged[-1]] + 1e-3 <= 7.4 + 0.100  # clears within 100 ms
        assert not c["fault_current"].any() and not c["fault_position"].any()


def test_current_then_speed_loss_are_both_accommodated() -> None:
    c = run_scenario(_load("fig8_current_then_speed.toml")).columns
    base = run_scenario(_load("fig8_current_then_speed.toml", fault=[])).columns
    t_current = c["t"][np.flatnonzero(c["fault_current"] > 0.5)[0]]
    t_speed = c["t"][np.flatnonzero(c["fault_velocity"] > 0.5)[0]]
    assert 1.0 <= t_current <= 1.030 and 4.5 <= t_speed <= 4.530
    assert c["fault_current"][c["t"] >= t_current].all() and c["fault_velocity"][c["t"] >= t_speed].all()
    assert not c["fault_position"].any()
    assert _rms(c) <= 1.5 * _rms(base)
    assert _rms(c, 4.5) <= 1.5 * _rms(base, 4.5)


def test_identified_design_is_refused_with_the_analysis_reasons_when_the_test_cannot_support_it() -> None:
    s = parse_scenario({"control": {"design_model": "identified"}, "plant": {"noise": 1000.0}})
    with pytest.raises(ScenarioError, match="perturbation test was refused"):
        run_scenario(s)


def test_redesign_from_an_estimate_mid_run_is_bumpless_and_keeps_the_flags() -> None:
    s = _load("fig5_friction_inertia_identified.toml")
    truth = s.plant
    drive = Drive(truth, noise=SensorNoise(), faults=[SensorFault("current", "loss", 0.5)], seed=2)
    loop = ControlStep(design_loop(s.plant.scaled(D=1 / 1.3, J=1 / 1.3)))  # the nominal model
    demands, flags = [], []
    for k in range(3000):
        r = drive.read()
        if k == 1000:  # at rest, the current sensor flagged: the estimate arrives
            before = loop.bank.flags.copy()
            loop.redesign(design_loop(truth))
            assert loop.bank.flags == before == [True, False, False]
        out = loop.step(r.i, r.w, r.x, 0.001 if k < 2000 else 0.0)
        demands.append(out.i_demand)
        flags.append(out.fdia.fault_current)
        drive.step(out.i_demand)
    jump = abs(demands[1000] - demands[999])
    typical = np.median(np.abs(np.diff(demands[900:1000])))
    assert jump < 5 * typical  # no bump: the incremental law carries its demand over
    assert all(flags[600:]) and loop.design.pip.k_w == pytest.approx(design_pip(truth).k_w)
