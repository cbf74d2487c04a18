"""The observer bank (actuator.control.fdia): its filters, its statistics, detection, isolation, recovery.

Oracles: scipy's Riccati solution and an independent covariance recursion for the gains; plain
numpy Kalman filters run on the same readings for the bank's observers; the unit variance of a
matched filter's innovations; and the truth of the simulation for every fault (which sensor, when it
became observable as the issue defines it: the first sample at which the faulty reading differs from
the true value by more than five noise standard deviations).
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy import linalg

from actuator.control import (
    FdiaConfig,
    ObserverBank,
    design_fdia,
    kalman_gains,
    model_error_from_estimate,
    parse_scenario,
    run_scenario,
)
from actuator.control.loop import ControlStep, design_from_estimate, design_loop
from actuator.model.drive import Drive, SensorFault
from actuator.model.params import PARAMETER_NAMES, REFERENCE
from actuator.model.simulate import SensorNoise

NOISE = SensorNoise()
STD = {"current": NOISE.i, "velocity": NOISE.w, "position": NOISE.x}
TRUE = {"current": "i_true", "velocity": "w_true", "position": "x_true"}
MEAS = {"current": "i_meas", "velocity": "w_meas", "position": "x_meas"}
FLAG = {"current": "fault_current", "velocity": "fault_velocity", "position": "fault_position"}
STEPS = {"kind": "steps", "amplitude_m": 0.001, "period_s": 4.0}


def _run(**kw: object) -> dict[str, np.ndarray]:
    spec = {"duration_s": 10.0, "setpoint": STEPS} | kw
    return run_scenario(parse_scenario(spec)).columns


def _first(c: dict[str, np.ndarray], key: str, t0: float = 0.0) -> float | None:
    idx = np.flatnonzero((c[key] > 0.5) & (c["t"] >= t0))
    return float(c["t"][idx[0]]) if idx.size else None


# --- the filters ---------------------------------------------------------------------------------


def test_kalman_gains_follow_the_riccati_recursion_to_the_dare_solution() -> None:
    d = design_fdia(REFERENCE)
    Phi = np.array(d.phi)
    H = np.array([1.0, 0.0, 0.0])
    Q = np.diag([0.0, 0.3**2, 5.0**2])
    r = 1e-12
    P0 = np.diag([r, 1.0, 125.0**2])
    g = kalman_gains(Phi, H, Q, r, P0)
    P = P0.copy()
    for k in range(len(g.gain) - 1):  # the textbook recursion, written out independently
        S = H @ P @ H + r
        K = P @ H / S
        assert_allclose(g.gain[k], K, rtol=1e-10)
        assert g.variance[k] == pytest.approx(S, rel=1e-10)
        P = Phi @ (np.eye(3) - np.outer(K, H)) @ P @ Phi.T + Q
    P_ss = linalg.solve_discrete_are(Phi.T, H[:, None], Q, np.array([[r]]))
    assert_allclose(g.steady_gain, P_ss @ H / (H @ P_ss @ H + r), rtol=1e-9)
    assert_allclose(g.gain[-2], g.steady_gain, rtol=2e-3)  # the start-up has converged


def _readings(n: int, seed: int) -> list[tuple[float, float, float, float]]:
    """(demand, i, w, x) of an open-loop drive with a smooth current demand."""
    drive = Drive(REFERENCE, noise=NOISE, seed=seed)
    out = []
    for k in range(n):
        r = drive.read()
        u = 1.5 * math.sin(2 * math.pi * 3.0 * k * 1e-3)
        out.append((u, r.i, r.w, r.x))
        drive.step(u)
    return out


def test_bank_observers_equal_plain_kalman_filters_on_the_same_readings() -> None:
    d = design_fdia(REFERENCE)
    bank = ObserverBank(d)
    data = _readings(600, seed=5)
    steps = []
    for u, i, w, x in data:
        steps.append(bank.update(i, w, x))
        bank.set_demand(u)
    assert not any(s.fault_current or s.fault_velocity or s.fault_position for s in steps)
    i, w, x = (np.array([row[j] for row in data]) for j in (1, 2, 3))
    # P: [x, w, d] driven by the current averaged over each sample, corrected by the position.
    Phi, Gam = np.array(d.phi), np.array(d.gam)
    s = np.array([x[0], w[0], 0.0])
    alpha = d.c * d.dt / 2
    xk = x[0]
    for k in range(len(data)):
        i_avg = d.i_now * i[k] + d.i_prev * i[max(k - 1, 0)]
        prior = Phi @ s + Gam * i_avg
        gain = np.array(d.p_obs.gain[min(k, len(d.p_obs.gain) - 1)])
        s = prior + gain * (x[k] - prior[0])
        assert steps[k].w_hat == pytest.approx(s[1], rel=1e-9, abs=1e-9)
        # K: the position integrated from the measured speed, corrected by the position sensor.
        xk_prior = xk + alpha * (w[max(k - 1, 0)] + w[k])
        assert steps[k].x_hat == pytest.approx(xk_prior, rel=1e-12, abs=1e-15)
        kk = d.k_obs.gain[min(k, len(d.k_obs.gain) - 1)][0]
        xk = xk_prior + kk * (x[k] - xk_prior)


def test_kinematic_residual_has_unit_variance_from_the_first_sample() -> None:
    # The start-up gains scale the first residuals correctly: pooled over many starts, var = 1.
    # (With the steady-state gain from the start the pooled variance is 1.16.)
    z = []
    for seed in range(100):
        bank = ObserverBank(design_fdia(REFERENCE))
        for u, i, w, x in _readings(30, seed):
            z.append(bank.update(i, w, x).z[1])
            bank.set_demand(u)
    assert np.var(z) == pytest.approx(1.0, abs=0.08)


def test_closed_loop_residuals_are_unit_variance_or_conservative() -> None:
    c = _run(duration_s=20.0)
    assert np.std(c["z_k"]) == pytest.approx(1.0, abs=0.03)  # exact: kinematics, noise only
    for key in ("z_c", "z_v", "z_p"):  # model-error allowance: never tighter than the noise
        assert 0.6 < np.std(c[key]) <= 1.0


def test_design_refuses_a_noise_free_sensor_specification() -> None:
    with pytest.raises(ValueError, match="positive noise level"):
        design_fdia(REFERENCE, config=FdiaConfig(noise=SensorNoise(0.05, 0.0, 1e-6)))


# --- single faults: detection delay, isolation ------------------------------------------------------


@cache
def _ranges() -> dict[str, float]:
    """Each signal's range (max - min of the truth) in the fault-free run: the base of '5 %'."""
    c = _run(duration_s=4.0)
    return {s: float(c[TRUE[s]].max() - c[TRUE[s]].min()) for s in TRUE}


MAGNITUDE = {"loss": 0.0, "stuck": 0.0, "bias": 0.05, "drift": 0.05, "noise": 5.0, "gain": 0.5}


def _single(
    sensor: str, kind: str, start: float
) -> tuple[float | None, float | None, list[str], float | None]:
    m = MAGNITUDE[kind]
    if kind in ("bias", "drift"):
        m *= _ranges()[sensor]  # 5 % of the range (per second for a drift)
    elif kind == "noise":
        m *= STD[sensor]
    fault = {"sensor": sensor, "kind": kind, "start_s": start, "magnitude": m}
    c = _run(duration_s=start + 2.5, fault=[fault])
    after = c["t"] >= start
    observable = np.flatnonzero(after & (np.abs(c[MEAS[sensor]] - c[TRUE[sensor]]) > 5 * STD[sensor]))
    t_obs = float(c["t"][observable[0]]) if observable.size else None
    wrong = [s for s in FLAG if s != sensor and c[FLAG[s]].any()]
    return t_obs, _first(c, FLAG[sensor], start), wrong, _first(c, "unisolated", start)


SENSORS = ("current", "velocity", "position")
# 1.5 s: at rest at 1 mm; 2.02 s: moving, just after the step down; 3.5 s: at rest at 0.
STARTS = (1.5, 2.02)


@pytest.mark.parametrize("start", (*STARTS, 3.5))
@pytest.mark.parametrize("sensor", SENSORS)
def test_loss_is_detected_within_20_ms_of_becoming_observable(sensor: str, start: float) -> None:
    t_obs, t_det, wrong, _ = _single(sensor, "loss", start)
    assert wrong == []
    assert t_det is not None and t_obs is not None
    assert t_det - t_obs <= 0.020 + 1e-9


@pytest.mark.parametrize("start", STARTS)
@pytest.mark.parametrize("sensor", SENSORS)
def test_bias_of_5_percent_of_range_is_detected_within_200_ms(sensor: str, start: float) -> None:
    t_obs, t_det, wrong, _ = _single(sensor, "bias", start)
    assert wrong == []
    assert t_obs is not None and t_det is not None
    assert t_det - t_obs <= 0.200


@pytest.mark.parametrize("start", STARTS)
@pytest.mark.parametrize("kind", ["stuck", "noise", "gain"])
@pytest.mark.parametrize("sensor", SENSORS)
def test_other_faults_are_flagged_on_the_faulty_sensor_only(sensor: str, kind: str, start: float) -> None:
    t_obs, t_det, wrong, _ = _single(sensor, kind, start)
    assert wrong == []
    assert t_obs is not None and t_det is not None
    assert t_det - t_obs <= 0.100


@pytest.mark.parametrize("start", STARTS)
def test_current_drift_is_flagged_before_it_reaches_five_noise_std(start: float) -> None:
    t_obs, t_det, wrong, _ = _single("current", "drift", start)
    assert wrong == []
    assert t_obs is not None and t_det is not None and t_det <= t_obs


@pytest.mark.parametrize("start", STARTS)
@pytest.mark.parametrize("sensor", ["velocity", "position"])
def test_slow_speed_or_position_drift_is_detected_but_not_blamed_on_a_sensor(
    sensor: str, start: float
) -> None:
    # The documented limit: at rest in closed loop the two drifts leave the same readings, so the
    # kinematic test alarms (unisolated) and no sensor is flagged, rather than the wrong one.
    t_obs, t_det, wrong, t_unisolated = _single(sensor, "drift", start)
    assert wrong == [] and t_det is None
    assert t_obs is not None and t_unisolated is not None
    assert t_unisolated - t_obs <= 0.200


# --- two faults, recovery ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("first", "second"), [("current", "velocity"), ("current", "position"), ("velocity", "position")]
)
def test_two_faults_are_both_flagged_accommodated_and_cleared(first: str, second: str) -> None:
    faults = [
        {"sensor": first, "kind": "loss", "start_s": 1.0, "end_s": 8.0},
        {"sensor": second, "kind": "loss", "start_s": 4.5, "end_s": 8.5},
    ]
    base = _run()
    c = _run(fault=faults)
    assert [s for s in SENSORS if s not in (first, second) and c[FLAG[s]].any()] == []
    for sensor, start, end in ((first, 1.0, 8.0), (second, 4.5, 8.5)):
        on = np.flatnonzero(c[FLAG[sensor]] > 0.5)
        assert c["t"][on[0]] - start <= 0.030  # both at rest: the frozen reading gives them away
        assert end <= c["t"][on[-1]] + 1e-3 <= end + 0.100  # cleared within 100 ms of recovery
    rms = math.sqrt(np.mean((c["x_true"] - c["x_demand"]) ** 2))
    rms0 = math.sqrt(np.mean((base["x_true"] - base["x_demand"]) ** 2))
    assert rms <= 1.25 * rms0


def test_no_false_flags_with_a_plant_10_percent_off_and_coulomb_friction() -> None:
    # The short version of the bench's 600 s x 10 seeds: 10 seeds x 20 s.
    for seed in range(10):
        rng = np.random.default_rng(1000 + seed)
        scale = {k: float(1 + rng.uniform(-0.1, 0.1)) for k in PARAMETER_NAMES}
        c = _run(duration_s=20.0, seed=seed, plant={"scale": scale, "coulomb_Nm": 0.01})
        flags = {s: int(c[FLAG[s]].sum()) for s in SENSORS} | {"unisolated": int(c["unisolated"].sum())}
        assert flags == dict.fromkeys((*SENSORS, "unisolated"), 0), f"seed {seed}: {flags}"


# --- another actuator: nothing above is tuned to the reference one ---------------------------------

OTHER = {"R": 2.0, "L": 3e-3, "D": 1e-3, "J": 5e-4, "Kt": 0.1, "Ke": 0.1}
OTHER_STEPS = {"kind": "steps", "amplitude_m": 0.0005, "period_s": 4.0}


def _run_other(**kw: object) -> dict[str, np.ndarray]:
    plant = {"nameplate": OTHER} | dict(kw.pop("plant", {}))  # type: ignore[call-overload]
    spec = {"duration_s": 4.0, "setpoint": OTHER_STEPS, "plant": plant} | kw
    return run_scenario(parse_scenario(spec)).columns


def test_model_error_from_an_estimate_is_n_std_of_kt_over_j_between_floor_and_cap() -> None:
    p = {"Kt": 0.05, "J": 1e-4}
    assert model_error_from_estimate(p, {"Kt": 0.05 * 0.003, "J": 1e-4 * 0.004}) == pytest.approx(0.025 * 2)
    assert model_error_from_estimate(p, {"Kt": 0.0, "J": 1e-4 * 0.001}) == 0.05  # the floor
    assert model_error_from_estimate(p, {"Kt": 0.05 * 0.2, "J": 0.0}) == 0.25  # the cap


@pytest.mark.parametrize("start", STARTS)
@pytest.mark.parametrize("kind", ["loss", "bias"])
@pytest.mark.parametrize("sensor", SENSORS)
def test_another_actuator_identified_detects_and_isolates_loss_and_bias(
    sensor: str, kind: str, start: float
) -> None:
    ranges = {"current": 10.4, "velocity": 86.9, "position": 0.66e-3}  # its fault-free run's ranges
    m = 0.05 * ranges[sensor] if kind == "bias" else 0.0
    c = _run_other(
        duration_s=start + 1.0,
        control={"design_model": "identified"},
        fault=[{"sensor": sensor, "kind": kind, "start_s": start, "magnitude": m}],
    )
    after = c["t"] >= start
    observable = np.flatnonzero(after & (np.abs(c[MEAS[sensor]] - c[TRUE[sensor]]) > 5 * STD[sensor]))
    t_det = _first(c, FLAG[sensor], start)
    assert [s for s in SENSORS if s != sensor and c[FLAG[s]].any()] == []
    assert t_det is not None and t_det - c["t"][observable[0]] <= (0.020 if kind == "loss" else 0.200)


@pytest.mark.parametrize("design_model", ["nominal", "identified"])
def test_another_actuator_raises_no_false_flags(design_model: str) -> None:
    for seed in range(3):
        rng = np.random.default_rng(2000 + seed)
        scale = {k: float(1 + rng.uniform(-0.1, 0.1)) for k in PARAMETER_NAMES}
        plant = {"scale": scale, "coulomb_Nm": 0.02, "quantise": True}  # 2 % of its rated torque
        c = _run_other(duration_s=20.0, seed=seed, plant=plant, control={"design_model": design_model})
        assert not any(c[k].any() for k in (*FLAG.values(), "unisolated")), f"seed {seed}"


def test_design_from_an_estimate_narrows_only_the_kt_over_j_allowance() -> None:
    params = REFERENCE.scaled(D=1.3, J=1.3).as_dict()
    std = {k: 0.002 * v for k, v in params.items()}
    d = design_from_estimate(params, std, wn_hz=3.0)
    cfg = d.fdia.config
    assert cfg.model_error == model_error_from_estimate(params, std) == 0.05  # 5 x 0.28 % < the floor
    assert cfg.friction_error == cfg.electrical_error == FdiaConfig().model_error == 0.25
    on_params = design_loop(REFERENCE.scaled(D=1.3, J=1.3), wn_hz=3.0)
    assert (d.pip.k_w, d.pip.k_x, d.pip.k_i) == (on_params.pip.k_w, on_params.pip.k_x, on_params.pip.k_i)


# --- suspended decisions (a loop that cannot keep its period) ----------------------------------


def _suspended_run(fault: SensorFault, suspend: tuple[float, float], seconds: float) -> dict[str, np.ndarray]:
    """1 mm steps on the reference drive with ``fault``; over ``suspend`` [s] the decisions are
    suspended and the drive holds (0 A: the loop's output is not applied), and at its end the
    loop restarts from the readings, as `gateway.control.loops` does with a degraded loop."""
    loop = ControlStep(design_loop(REFERENCE))
    drive = Drive(REFERENCE, noise=NOISE, faults=(fault,), seed=3)
    rows = []
    u = 0.0
    for k in range(round(seconds / 1e-3)):
        t = k * 1e-3
        held = suspend[0] <= t < suspend[1]
        if k == round(suspend[0] / 1e-3):
            loop.suspend_fdia(True)
        if k == round(suspend[1] / 1e-3):
            loop.reset(u)
            loop.suspend_fdia(False)
        r = drive.read()
        out = loop.step(r.i, r.w, r.x, 1e-3 if (t % 4.0) < 2.0 else 0.0)
        f = out.fdia
        rows.append((t, f.fault_current, f.fault_velocity, f.fault_position, f.w_used, f.w_hat, r.w))
        u = 0.0 if held else out.i_demand
        drive.step(u)
    a = np.array(rows, dtype=float)
    return {n: a[:, j] for j, n in enumerate(("t", "f_i", "f_w", "f_x", "w_used", "w_hat", "w_meas"))}


def test_suspended_decisions_raise_no_flag_and_clear_none_and_the_restart_detects_again() -> None:
    # a speed loss that starts while suspended (at rest at 1 mm) is not flagged then, and is within
    # 30 ms of the restart (a reading frozen at 0 for 25 samples)
    c = _suspended_run(SensorFault("velocity", "loss", 1.0, 2.5), (0.8, 1.6), 1.9)
    t = c["t"]
    assert not c["f_w"][t < 1.6].any() and not (c["f_i"].any() or c["f_x"].any())
    raised = _first(c, "f_w", 1.6)
    assert raised is not None and raised - 1.6 <= 0.030
    # a speed loss flagged before the suspension stays flagged (and reconstructed) through it, even
    # after the sensor is back (it would clear within 40 samples); none after the restart
    c = _suspended_run(SensorFault("velocity", "loss", 0.3, 0.8), (0.6, 1.4), 2.0)
    t = c["t"]
    raised = _first(c, "f_w")
    assert raised is not None and raised < 0.6
    during = (t >= 0.6) & (t < 1.4)
    assert c["f_w"][during].all()
    assert np.array_equal(c["w_used"][during], c["w_hat"][during])  # the reconstruction is used
    assert not c["f_w"][t >= 1.45].any() and not (c["f_i"].any() or c["f_x"].any())
