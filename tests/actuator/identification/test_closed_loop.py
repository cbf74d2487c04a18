"""Closed-loop identification (actuator.identification.closed_loop) on the simulator and on the EMPS rig.

Oracles: the truth of the simulation (an ideal current loop: the method's assumption exactly),
the Cramer-Rao bound computed independently (bench/closed_loop_id_sim.py: scipy's ZOH and finite
differences), the open-loop six-parameter analysis through the EMA mapping, the effective mass of
a plant behind a 500 Hz PI current loop (closed form), and the benchmark's IDIM-LS on EMPS.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest

from actuator.control.loop_experiment import LoopRecord, effective_load_parameters, run_loop_experiment
from actuator.identification import (
    LOAD_PARAMETER_NAMES,
    ema_load_parameters,
    identify_loop,
    simulate_position,
)
from actuator.identification.analysis import analyze
from actuator.identification.perturbation import run_test
from actuator.model.params import REFERENCE, REFERENCE_CONSTANTS
from bench.closed_loop_id_emps import EMPS_RELATIVE, emps_comparison, idim_ls, load_emps, split_check
from bench.closed_loop_id_sim import monte_carlo

# Beside the clone, as in CI; EMA_EMPS_DATA points elsewhere (a work tree in another folder).
EMPS = Path(os.environ.get("EMA_EMPS_DATA") or Path(__file__).resolve().parents[3] / ".." / EMPS_RELATIVE)


@pytest.fixture(scope="module")
def emps():  # type: ignore[no-untyped-def]
    assert EMPS.is_file(), (
        f"the EMPS record must be at {EMPS} (shared/data/emps/DATA_EMPS.mat beside the clone); "
        "this test does not skip"
    )
    return load_emps(EMPS)


# --- the model and the mapping ----------------------------------------------------------------


def test_noise_free_record_is_recovered_exactly() -> None:
    t = np.arange(10000) / 1000.0
    noise = np.repeat(np.random.default_rng(3).standard_normal(400), 25)
    u = 3.0 * np.sin(2 * np.pi * 0.4 * t) + 0.3 * noise  # reverses crisply, a few times
    truth = {"mass_kg": 12.0, "viscous_Ns_per_m": 30.0, "coulomb_N": 1.5, "offset_N": -0.4}
    x, _ = simulate_position(truth, u, 1000.0, 20.0, v_band=1e-3, sweeps=50)
    r = identify_loop(u, x, 1000.0, 20.0, v_band=1e-3)
    assert r.accepted, r.reasons
    for k in LOAD_PARAMETER_NAMES:
        assert r.parameters[k] == pytest.approx(truth[k], rel=1e-6, abs=1e-7), k
    assert r.fit_percent["position"] > 99.999


def test_ema_mapping_closed_form() -> None:
    p = ema_load_parameters(REFERENCE.J, REFERENCE.D, REFERENCE.Kt, 10.0, 0.005, coulomb_nm=0.01)
    r = 2 * math.pi * 10.0 / 0.005
    assert p["mass_kg"] == pytest.approx(REFERENCE.J * r**2, rel=1e-12)
    assert p["viscous_Ns_per_m"] == pytest.approx(REFERENCE.D * r**2, rel=1e-12)
    assert p["force_per_unit"] == pytest.approx(REFERENCE.Kt * r, rel=1e-12)
    assert p["coulomb_N"] == pytest.approx(0.01 * r, rel=1e-12)


def test_closed_loop_estimate_agrees_with_the_open_loop_six_through_the_mapping() -> None:
    """The same plant identified both ways: J, D from the open-loop test, M, Fv in closed loop."""
    plant = REFERENCE.scaled(D=1.3, J=0.9)
    open_loop = analyze(*(lambda t: (t.u, t.i, t.w))(run_test(plant, seed=4)), 1000.0)
    assert open_loop.accepted, open_loop.reasons
    c = REFERENCE_CONSTANTS
    p, s = open_loop.parameters, open_loop.std
    mapped = ema_load_parameters(p["J"], p["D"], p["Kt"], c.gear_ratio, c.screw_lead_m)
    rec = run_loop_experiment(plant, seed=4, current_loop_hz=None)
    closed = identify_loop(rec.demand, rec.x, rec.rate_hz, mapped["force_per_unit"])
    assert closed.accepted, closed.reasons
    # The open-loop std dominates (Kt enters the force per unit): compare within 4 of them.
    rel_j = math.hypot(s["J"] / p["J"], s["Kt"] / p["Kt"])
    rel_d = math.hypot(s["D"] / p["D"], s["Kt"] / p["Kt"])
    assert closed.parameters["mass_kg"] == pytest.approx(mapped["mass_kg"], rel=4 * rel_j + 1e-4)
    assert closed.parameters["viscous_Ns_per_m"] == pytest.approx(
        mapped["viscous_Ns_per_m"], rel=4 * rel_d + 1e-4
    )
    # ... and both are the truth of the simulation.
    truth = ema_load_parameters(plant.J, plant.D, plant.Kt, c.gear_ratio, c.screw_lead_m)
    assert closed.parameters["mass_kg"] == pytest.approx(truth["mass_kg"], rel=1e-3)


def test_behind_a_500_hz_current_loop_the_mass_is_the_effective_one() -> None:
    """The back-emf leaks through the drive's PI: 0.9 % more mass, as the closed form says."""
    rec = run_loop_experiment(seed=2)  # the drive's 500 Hz PI current loop
    r = identify_loop(rec.demand, rec.x, rec.rate_hz, rec.force_per_unit)
    assert r.accepted, r.reasons
    eff = effective_load_parameters(REFERENCE)
    assert eff["mass_kg"] / rec.truth["mass_kg"] == pytest.approx(1.0089, abs=2e-4)
    assert r.parameters["mass_kg"] == pytest.approx(eff["mass_kg"], rel=5e-4)
    assert r.parameters["viscous_Ns_per_m"] == pytest.approx(eff["viscous_Ns_per_m"], rel=2e-3)


# --- acceptance rules -----------------------------------------------------------------------


def _good(n: int = 3000) -> tuple[np.ndarray, np.ndarray]:
    u = np.repeat(np.random.default_rng(5).standard_normal(n // 20), 20)
    truth = {"mass_kg": 2.0, "viscous_Ns_per_m": 6.0, "coulomb_N": 0.5, "offset_N": 0.0}
    x, _ = simulate_position(truth, u, 1000.0, 10.0)
    return u, x + 1e-7 * np.random.default_rng(6).standard_normal(n)


@pytest.mark.parametrize(
    ("case", "fragment"),
    [
        ("nan", "position x has 1 non-finite sample"),
        ("null", "demand has 1 non-finite sample"),
        ("unequal", "unequal lengths (demand: 3000, x: 2999)"),
        ("constant", "the demand is constant: no excitation"),
        ("frozen", "the position never moves"),
        ("short", "the record lasts 0.5 s"),
        ("rate", "the sample rate is missing"),
        ("force", "axis.force_per_unit must be a finite, non-zero number"),
    ],
)
def test_bad_records_are_refused_with_reasons(case: str, fragment: str) -> None:
    u, x = _good()
    rate: float | None = 1000.0
    g = 10.0
    uu: list[float | None] | np.ndarray = u
    if case == "nan":
        x[100] = np.nan
    elif case == "null":
        uu = [None, *u[1:].tolist()]
    elif case == "unequal":
        x = x[:-1]
    elif case == "constant":
        uu = np.full(u.size, 0.3)
    elif case == "frozen":
        x = np.full(u.size, 0.01)
    elif case == "short":
        uu, x = u[:500], x[:500]
    elif case == "rate":
        rate = None
    elif case == "force":
        g = float("nan")
    r = identify_loop(uu, x, rate, g)
    assert not r.accepted
    assert not r.parameters and not r.std
    assert any(fragment in reason for reason in r.reasons), r.reasons


def test_an_axis_that_never_reverses_is_refused() -> None:
    u = np.abs(np.repeat(np.random.default_rng(8).standard_normal(150), 20)) + 0.5
    truth = {"mass_kg": 2.0, "viscous_Ns_per_m": 6.0, "coulomb_N": 0.5, "offset_N": 0.1}
    x, _ = simulate_position(truth, u, 1000.0, 10.0)
    r = identify_loop(u, x, 1000.0, 10.0)
    assert not r.accepted
    assert any("never reverses" in reason for reason in r.reasons), r.reasons


# --- the simulator study (Monte-Carlo, fewer seeds than the bench's 100) ----------------------


@pytest.mark.slow
def test_simulator_coverage_and_std_against_the_cramer_rao_bound() -> None:
    mc = monte_carlo(32)
    assert mc.refused == 0
    # 2-std intervals: nominal 95.4 %; with 32 seeds a count of 28 or fewer (<= 87.5 %) would
    # happen by chance to an honest std in under 2 % of runs per parameter.
    assert np.all(mc.coverage >= 29 / 32), mc.coverage
    # The errors in units of the reported std: RMS 1 for an honest std. Over 32 seeds its 99 %
    # interval is sqrt(chi2(32) quantiles / 32) = 0.69-1.33 (a std 30 % too small fails), and the
    # mean (a bias) stays within 3 standard errors of 0.
    assert np.all((mc.rms_z >= 0.69) & (mc.rms_z <= 1.33)), mc.rms_z
    assert np.all(np.abs(mc.z.mean(axis=0)) <= 3.0 / np.sqrt(32)), mc.z.mean(axis=0)
    # The reported std is close to the bound, and the errors really are that small.
    assert np.all(mc.std_over_crb <= 1.5), mc.std_over_crb
    assert np.all(mc.std_over_crb >= 0.9), mc.std_over_crb
    assert np.all(mc.rms_error_over_crb <= 1.5), mc.rms_error_over_crb


# --- EMPS: the real rig -------------------------------------------------------------------------


def test_emps_peer_is_the_benchmark_idim_ls(emps) -> None:  # type: ignore[no-untyped-def]
    peer = idim_ls(emps.qm, emps.gtau * emps.vir, emps.rate_hz)
    # The benchmark's published IDIM-LS values (M 95.1 kg, Fv 203.5 N s/m, Fc 20.4 N, -3.2 N).
    assert peer.theta == pytest.approx([95.11, 203.5, 20.39, -3.16], rel=0.01)


def test_emps_agrees_with_the_peer_and_predicts_the_force_as_well(emps) -> None:  # type: ignore[no-untyped-def]
    cmp = emps_comparison(emps)
    ours, peer = cmp["ours"], cmp["peer"]
    assert ours.accepted, ours.reasons
    rel = {k: abs(ours.parameters[k] / peer.theta[i] - 1) for i, k in enumerate(LOAD_PARAMETER_NAMES)}
    assert rel["mass_kg"] <= 0.03 and rel["viscous_Ns_per_m"] <= 0.10 and rel["coulomb_N"] <= 0.15, rel
    # The force error of the inverse model is the very criterion IDIM-LS minimises, so on the
    # record the peer is best by construction; ours, an output-error fit of the position, must
    # come within 5 % of it (4.25 % against 4.12 %), on the record and held out (each method
    # fitted on one half, judged on the other).
    fe, cv = cmp["force_error"], cmp["force_error_cv"]
    assert fe["closed-loop SRIV"] <= 1.05 * fe["IDIM-LS"], fe
    assert cv["closed-loop SRIV"] <= 1.08 * cv["IDIM-LS"], cv
    # Where the peer has nothing to show, the simulated position: R_T^2 above 99.9 % (the peer's
    # parameters, simulated the same way, 99.65 %).
    assert ours.fit_percent["position"] >= 99.9


def test_emps_std_is_honest_against_a_split_of_the_record(emps) -> None:  # type: ignore[no-untyped-def]
    spread, reported = split_check(emps, 2)
    # Two halves give one degree of freedom: allow a factor 3 either way on mass and viscous.
    for j in (0, 1):
        assert spread[j] <= 3.0 * reported[j], (spread, reported)


def test_the_band_keeps_the_position_near_its_demand_and_the_estimate_holds() -> None:
    """Muting the injected noise outside a band bounds the excursion; the estimate is unaffected."""
    from actuator.control.loop_experiment import LoopExperiment

    free = run_loop_experiment(seed=3, current_loop_hz=None)
    banded = run_loop_experiment(seed=3, current_loop_hz=None, experiment=LoopExperiment(band_m=1e-5))
    t = np.arange(free.x.size) / free.rate_hz
    settled = (t % 1.0) > 0.7  # away from the step transients, where only the noise moves it

    def outside(rec: LoopRecord) -> float:
        return float(np.mean(np.abs(rec.x - rec.x_ref)[settled] > 1e-5))

    # The guard is soft (the loop brings the position back at its own pace): a quarter fewer
    # samples outside the band (0.17 against 0.23 of the time for this seed).
    assert outside(banded) < 0.8 * outside(free), (outside(banded), outside(free))
    r = identify_loop(banded.demand, banded.x, banded.rate_hz, banded.force_per_unit)
    assert r.accepted, r.reasons
    for k in ("mass_kg", "viscous_Ns_per_m"):
        assert abs(r.parameters[k] - banded.truth[k]) <= 4 * r.std[k], k
