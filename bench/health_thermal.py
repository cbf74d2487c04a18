"""Detection at random temperatures and among like units (issue 13), for ``bench/health.py``.

Every test runs at a random winding temperature, uniform in -10..60 C: the true plant is the
unit's 20 C parameters through the temperature law of `actuator.model.thermal` with the unit's own
coefficients (copper and NdFeB with a unit-to-unit spread of 2 % in alpha_R and 5 % in beta_K,
so the defaults the assessment uses are not exactly the truth). The record carries the
temperature as the DBC does (0.1 K steps) after a sensor error of 0.5 K std. The assessment uses
the referred parameters (`actuator.model.thermal.refer`, default coefficients, 1 K temperature std),
exactly as the backend does for a record with a temperature; the "as measured" figures assess the
same tests without the referral, to show what it removes.

Scenarios and targets:

(e) 2,000 fault-free tests across 20 actuators (3 % spread): 0 tests at watch or alarm; the
    coefficients fitted from each unit's 5 baseline tests, none flagged far from the material;
    no unit an outlier of its model;
(f) R +8 % (winding) at 20 C after the baseline and 3 healthy tests: flagged within 5 tests and
    blamed on R, not D;
(g) Kt = Ke -6 % (magnet loss): flagged within 5 tests and blamed on Kt/Ke, not R;
(h) friction D +20 %: flagged within 3 tests, as at constant temperature;
(i) a new unit worn +40 % in D from its first test joins the 20 healthy units of its model:
    flagged as a fleet outlier within 3 tests (and at watch or alarm against the model's fleet
    baseline, while its own baseline forms).
"""

from __future__ import annotations

from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from actuator.health import SeriesHealth, TestEstimate, assess_series
from actuator.health.like_units import distribution, fleet_baseline, outliers, unit_value
from actuator.identification.analysis import analyze
from actuator.identification.perturbation import run_test
from actuator.model.params import REFERENCE, PhysicalParams
from actuator.model.thermal import Thermal, at_temperature, estimate_coefficients, refer

__all__ = ["run_all"]

DAY_S = 86400.0
SPREAD = 0.03
N_BASELINE = 5
T_RANGE = (-10.0, 60.0)
SENSOR_STD_K = 0.5
NAMES = ("R", "L", "D", "J", "Kt", "Ke")


@dataclass(frozen=True)
class Unit:
    """A simulated unit: its 20 C parameters and its own temperature coefficients."""

    p20: PhysicalParams
    thermal: Thermal


@dataclass(frozen=True)
class Job:
    """One test: the unit's 20 C truth (after any fault), its coefficients, the seed."""

    actuator: int
    index: int
    truth20: PhysicalParams
    thermal: Thermal
    seed: int


@dataclass(frozen=True)
class Result:
    """One analysed test: as measured, referred to 20 C, and the temperature in the record."""

    measured: TestEstimate
    referred: TestEstimate
    temperature_c: float
    raw: dict[str, float]


def fleet(n: int, seed: int) -> list[Unit]:
    """``n`` units around the reference, 3 % spread, their coefficients scattered too."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        fr, fl, fd, fj, fk = 1.0 + SPREAD * rng.standard_normal(5)
        alpha = 0.00393 * (1.0 + 0.02 * rng.standard_normal())
        beta = -0.0012 * (1.0 + 0.05 * rng.standard_normal())
        out.append(Unit(REFERENCE.scaled(R=fr, L=fl, D=fd, J=fj, Kt=fk, Ke=fk), Thermal(alpha, beta)))
    return out


def run_job(job: Job) -> Result:
    """Simulate one test at a random temperature and analyse it (in a worker process)."""
    rng = np.random.default_rng(job.seed)
    t_true = float(rng.uniform(*T_RANGE))
    t_record = round(t_true + SENSOR_STD_K * float(rng.standard_normal()), 1)
    plant = PhysicalParams(**at_temperature(job.truth20.as_dict(), t_true, job.thermal))
    tr = run_test(plant, seed=job.seed)
    res = analyze(tr.u, tr.i, tr.w, 1000.0)
    tid, time_s = f"A{job.actuator:02d}-T{job.index:03d}", job.index * DAY_S
    measured = TestEstimate(tid, time_s, res.parameters, res.std, res.accepted)
    if res.accepted:
        ref = refer(res.parameters, res.std, t_record)
        referred = TestEstimate(tid, time_s, ref["parameters"], ref["std"], True)
    else:
        referred = measured
    return Result(measured, referred, t_record, dict(res.parameters))


def _seeds(seed: int, scenario: int, actuator: int, n: int) -> list[int]:
    ss = np.random.SeedSequence([seed, 13, scenario, actuator])
    return [int(s.generate_state(1)[0]) for s in ss.spawn(n)]


def simulate(
    pool: ProcessPoolExecutor,
    units: Sequence[Unit],
    plans: Sequence[Sequence[PhysicalParams]],
    seed: int,
    sc: int,
) -> list[list[Result]]:
    """Results per unit; a plan is the unit's 20 C truth at each of its tests."""
    jobs = [
        Job(a, i, truth, units[a].thermal, s)
        for a, plan in enumerate(plans)
        for i, (truth, s) in enumerate(zip(plan, _seeds(seed, sc, a, len(plan)), strict=True))
    ]
    out: list[list[Result]] = [[] for _ in plans]
    for job, res in zip(jobs, pool.map(run_job, jobs, chunksize=8), strict=True):
        out[job.actuator].append(res)
    return out


def _first_flag(h: SeriesHealth, start: int = 0) -> int | None:
    return next(
        (i for i, pt in enumerate(h.points) if i >= start and not pt.in_baseline and pt.status != "ok"), None
    )


def _counts(values: Sequence[int]) -> str:
    if not values:
        return "none"
    uniq, n = np.unique(values, return_counts=True)
    return ", ".join(f"{u}: {c}x" for u, c in zip(uniq.tolist(), n.tolist(), strict=True))


def fault_free(
    pool: ProcessPoolExecutor, seed: int, n_act: int = 20, n_tests: int = 100
) -> list[list[Result]]:
    units = fleet(n_act, seed + 505)
    series = simulate(pool, units, [[u.p20] * n_tests for u in units], seed, 5)
    flagged_ref = flagged_meas = assessed = 0
    for s in series:
        for key in ("referred", "measured"):
            h = assess_series([getattr(r, key) for r in s])
            n = sum(pt.status in ("watch", "alarm") for pt in h.points if not pt.in_baseline)
            if key == "referred":
                flagged_ref += n
                assessed += sum(not pt.in_baseline for pt in h.points)
            else:
                flagged_meas += n
    refused = sum(not r.measured.accepted for s in series for r in s)
    print(
        f"(e) fault-free at random temperatures {T_RANGE[0]:g}..{T_RANGE[1]:g} C: {n_act} actuators x "
        f"{n_tests} tests = {n_act * n_tests} tests, {assessed} assessed ({refused} refused)"
    )
    print(
        f"    tests at watch or alarm, referred to 20 C: {flagged_ref} (target: 0)  "
        f"{'PASS' if flagged_ref == 0 else 'FAIL'}; as measured (no referral): {flagged_meas}"
    )
    alphas, betas, far = [], [], 0
    for s in series:
        base = [r for r in s if r.measured.accepted][:N_BASELINE]
        est = estimate_coefficients([r.temperature_c for r in base], [r.raw for r in base])
        for name, acc in (("alpha_R", alphas), ("beta_K", betas)):
            e = est[name]
            if e is not None:
                acc.append((e.value, e.std))
                far += e.far
    a, b = np.array(alphas), np.array(betas)
    print(
        f"    coefficients from each unit's {N_BASELINE} baseline tests: alpha_R {a[:, 0].mean():.5f} "
        f"(unit-to-unit std {a[:, 0].std():.5f}, mean reported std {a[:, 1].mean():.5f}) /K, beta_K "
        f"{b[:, 0].mean():.5f} (std {b[:, 0].std():.5f}, reported {b[:, 1].mean():.5f}) /K; "
        f"flagged far from the material: {far} (target: 0)  {'PASS' if far == 0 else 'FAIL'}"
    )
    values = [
        unit_value([r.referred.parameters for r in s if r.referred.accepted][:N_BASELINE]) for s in series
    ]
    dist = distribution(values)
    false_out = sum(bool(outliers(v, dist)) for v in values)
    worst = max(abs(dist[p].z(v[p])) for v in values for p in NAMES)
    print(
        f"    fleet outliers among the healthy units: {false_out} (target: 0; largest |robust z| "
        f"{worst:.2f}, threshold 5)  {'PASS' if false_out == 0 else 'FAIL'}"
    )
    return series


def step_fault(
    pool: ProcessPoolExecutor,
    seed: int,
    label: str,
    factors: dict[str, float],
    family: str,
    not_blamed: str,
    within: int,
    sc: int,
    n_act: int = 20,
) -> None:
    healthy, after = 3, 6
    units = fleet(n_act, seed + 600 + sc)
    plans = [[u.p20] * (N_BASELINE + healthy) + [u.p20.scaled(**factors)] * after for u in units]
    series = simulate(pool, units, plans, seed, sc)
    at = N_BASELINE + healthy
    out = {}
    for key in ("referred", "measured"):
        delays, early, right, wrong = [], 0, 0, 0
        for s in series:
            h = assess_series([getattr(r, key) for r in s])
            flag = _first_flag(h)
            if flag is not None and flag < at:
                early += 1
                flag = _first_flag(h, at)
            if flag is None:
                continue
            delays.append(flag - at + 1)
            pt = h.points[flag]
            right += bool(pt.faults) and pt.faults[0] == family
            wrong += any(not_blamed in q.blame for q in h.points[at:])
        out[key] = (delays, early, right, wrong)
    delays, early, right, wrong = out["referred"]
    ok = len(delays) == n_act and max(delays) <= within and early == 0 and right == n_act and wrong == 0
    print(f"{label} at random temperatures, {n_act} actuators")
    print(
        f"    referred: flagged after {_counts(delays)} tests (target: within {within}); "
        f"missed {n_act - len(delays)}, flagged before the fault {early}; primary fault {family} "
        f"{right}/{n_act}; {not_blamed} ever blamed {wrong}/{n_act}  {'PASS' if ok else 'FAIL'}"
    )
    md, me, _, mw = out["measured"]
    print(
        f"    as measured (no referral): flagged after {_counts(md)}, missed {n_act - len(md)}, "
        f"flagged before the fault {me}/{n_act}, {not_blamed} ever blamed {mw}/{n_act}"
    )


def fleet_outlier(pool: ProcessPoolExecutor, seed: int, healthy: list[list[Result]], n_new: int = 10) -> None:
    siblings = [
        unit_value([r.referred.parameters for r in s if r.referred.accepted][:N_BASELINE]) for s in healthy
    ]
    model_base = fleet_baseline(distribution(siblings))
    assert model_base is not None
    tests = 3
    units = fleet(n_new, seed + 707)
    series = simulate(pool, units, [[u.p20.scaled(D=1.4)] * tests for u in units], seed, 7)
    delays, status_delays, blamed_d = [], [], 0
    for s in series:
        mine: list[dict[str, float]] = []
        for k, r in enumerate(s, 1):
            if r.referred.accepted:
                mine.append(r.referred.parameters)
            value = unit_value(mine)
            if value and outliers(value, distribution([*siblings, value])):
                delays.append(k)
                blamed_d += outliers(value, distribution([*siblings, value])) == ["D"]
                break
        h = assess_series([r.referred for r in s], None, model_base)
        flag = _first_flag(h)
        if flag is not None:
            status_delays.append(flag + 1)
    ok = len(delays) == n_new and max(delays) <= tests
    print(
        f"(i) a new unit worn D +40 % from its first test among 20 healthy units of its model, {n_new} trials"
    )
    print(
        f"    fleet outlier after {_counts(delays)} tests (target: within 3); outlier in D alone "
        f"{blamed_d}/{n_new}  {'PASS' if ok else 'FAIL'}"
    )
    print(
        f"    status against the model's fleet baseline while its own forms: watch or alarm after "
        f"{_counts(status_delays)} tests ({len(status_delays)}/{n_new})"
    )


def run_all(pool: ProcessPoolExecutor, seed: int) -> None:
    """Print the issue-13 figures."""
    healthy = fault_free(pool, seed)
    step_fault(pool, seed, "(f) winding R +8 %", {"R": 1.08}, "winding", "D", 5, 8)
    step_fault(pool, seed, "(g) magnet Kt = Ke -6 %", {"Kt": 0.94, "Ke": 0.94}, "magnet", "R", 5, 9)
    step_fault(pool, seed, "(h) friction D +20 %", {"D": 1.2}, "friction", "R", 3, 10)
    fleet_outlier(pool, seed, healthy)
