"""Detection quality of the health assessment on simulated fleets (issue 3, "Detection quality").

Every test is simulated by the core (`actuator.identification.perturbation.run_test`, default design,
reference sensor noise) and analysed by `actuator.identification.analysis.analyze`, exactly as the backend
would; the series of estimates then goes through `actuator.health.assess_series` with the default
thresholds. Actuators differ: each parameter of each actuator is the reference value times
``1 + 0.03 N(0, 1)`` (Kt = Ke share one factor, as the closure assumes), so nothing is tuned to
one actuator. One test a day.

Scenarios and targets:

(a) friction D +20 % as a step after 5 baseline and 5 healthy tests: flagged watch or alarm within
    3 tests;
(b) friction ramp from 0 to +50 % over 50 tests after the baseline: flagged before +20 %;
(c) L +20 % with R +13 %: blamed on the winding, not on friction;
(d) 2,000 fault-free tests across 20 actuators (100 each, the first 5 the baseline): at most 0.5 %
    of tests with status watch or alarm;
(e)-(i) the same at random temperatures in -10..60 C with the parameters referred to 20 C, and a
    unit worn from its first test among its like units (`bench/health_thermal.py`).

Run: ``.venv/bin/python bench/health.py [--workers 2] [--seed 1]``. Two worker processes,
single-threaded BLAS each; about a minute on two cores.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from dataclasses import dataclass  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actuator.health import PointHealth, SeriesHealth, TestEstimate, assess_series  # noqa: E402
from actuator.identification.analysis import analyze  # noqa: E402
from actuator.identification.perturbation import run_test  # noqa: E402
from actuator.model.params import REFERENCE, PhysicalParams  # noqa: E402

DAY_S = 86400.0
SPREAD = 0.03  # between-actuator spread of every parameter, relative std
N_BASELINE = 5
NAMES = ("R", "L", "D", "J", "Kt", "Ke")


@dataclass(frozen=True)
class Job:
    """One test to simulate: the true plant and the test's seed."""

    actuator: int
    index: int
    truth: PhysicalParams
    seed: int


def fleet(n: int, seed: int) -> list[PhysicalParams]:
    """``n`` actuators around the reference, each parameter scattered by `SPREAD`."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        fr, fl, fd, fj, fk = 1.0 + SPREAD * rng.standard_normal(5)
        out.append(REFERENCE.scaled(R=fr, L=fl, D=fd, J=fj, Kt=fk, Ke=fk))
    return out


def run_job(job: Job) -> TestEstimate:
    """Simulate and analyse one test (in a worker process)."""
    tr = run_test(job.truth, seed=job.seed)
    res = analyze(tr.u, tr.i, tr.w, 1000.0)
    return TestEstimate(
        test_id=f"A{job.actuator:02d}-T{job.index:03d}",
        time_s=job.index * DAY_S,
        parameters=res.parameters,
        std=res.std,
        accepted=res.accepted,
    )


def test_seeds(seed: int, scenario: int, actuator: int, n: int) -> list[int]:
    """Independent seeds for the tests of one actuator in one scenario."""
    ss = np.random.SeedSequence([seed, scenario, actuator])
    return [int(s.generate_state(1)[0]) for s in ss.spawn(n)]


def simulate(pool: ProcessPoolExecutor, plans: Sequence[Sequence[PhysicalParams]], seed: int, scenario: int):
    """Series of estimates, one per plan (a plan is the true plant of each test in order)."""
    jobs = [
        Job(a, i, truth, s)
        for a, plan in enumerate(plans)
        for i, (truth, s) in enumerate(zip(plan, test_seeds(seed, scenario, a, len(plan)), strict=True))
    ]
    results = list(pool.map(run_job, jobs, chunksize=8))
    series: list[list[TestEstimate]] = [[] for _ in plans]
    for job, est in zip(jobs, results, strict=True):
        series[job.actuator].append(est)
    return series


def first_flag(health: SeriesHealth) -> int | None:
    """Index (in the series) of the first assessed test with status watch or alarm."""
    for i, pt in enumerate(health.points):
        if not pt.in_baseline and pt.status in ("watch", "alarm"):
            return i
    return None


def refused(series: Sequence[Sequence[TestEstimate]]) -> int:
    return sum(not t.accepted for s in series for t in s)


def scenario_step(pool: ProcessPoolExecutor, seed: int, n_act: int = 20) -> None:
    healthy, after = 5, 4
    actuators = fleet(n_act, seed + 101)
    plans = [[p] * (N_BASELINE + healthy) + [p.scaled(D=1.2)] * after for p in actuators]
    series = simulate(pool, plans, seed, 1)
    step_at = N_BASELINE + healthy
    delays, early = [], 0
    for s in series:
        health = assess_series(s)
        flag = first_flag(health)
        if flag is not None and flag < step_at:
            early += 1
            flag = next((i for i in range(step_at, len(s)) if health.points[i].status != "ok"), None)
        delays.append(None if flag is None else flag - step_at + 1)
    found = [d for d in delays if d is not None]
    print(
        f"(a) friction D +20 % step, {n_act} actuators, {len(plans[0])} tests each "
        f"({refused(series)} refused)"
    )
    print(
        f"    tests after the step until flagged: {_counts(found)}; missed within {after}: "
        f"{len(delays) - len(found)}; flagged before the step: {early}"
    )
    print(
        f"    worst delay {max(found) if found else 'n/a'} tests (target: within 3)  "
        f"{'PASS' if found and len(found) == len(delays) and max(found) <= 3 and not early else 'FAIL'}"
    )


def scenario_ramp(pool: ProcessPoolExecutor, seed: int, n_act: int = 10) -> None:
    ramp = np.linspace(0.0, 0.5, 50)
    crossing = float(np.interp(0.2, ramp, np.arange(ramp.size)))  # test index where D is +20 %
    actuators = fleet(n_act, seed + 202)
    plans = [[p] * N_BASELINE + [p.scaled(D=1.0 + r) for r in ramp] for p in actuators]
    series = simulate(pool, plans, seed, 2)
    at_flag, at_alarm, horizon = [], [], []
    for s in series:
        health = assess_series(s)
        flag = first_flag(health)
        if flag is None:
            at_flag.append(np.inf)
            continue
        at_flag.append(100.0 * ramp[flag - N_BASELINE])
        alarm = next((i for i, pt in enumerate(health.points) if pt.status == "alarm"), None)
        if alarm is not None:
            at_alarm.append(100.0 * ramp[alarm - N_BASELINE])
        # What the prognostics said at the first flag, against when D truly reached +20 %.
        pr = assess_series(s[: flag + 1]).time_to_alarm
        if pr is not None:
            actual = crossing - (flag - N_BASELINE)
            horizon.append((pr.seconds / DAY_S, pr.low_s / DAY_S, pr.high_s / DAY_S, actual))
    worst = max(at_flag)
    print(f"(b) friction D ramp 0 -> +50 % over 50 tests, {n_act} actuators ({refused(series)} refused)")
    print(
        f"    true change of D when first flagged: mean {np.mean(at_flag):.1f} %, range "
        f"{min(at_flag):.1f}-{worst:.1f} % (target: before +20 %)  {'PASS' if worst < 20.0 else 'FAIL'}"
    )
    if at_alarm:
        print(
            f"    true change when the status reached alarm: mean {np.mean(at_alarm):.1f} %, "
            f"range {min(at_alarm):.1f}-{max(at_alarm):.1f} %"
        )
    print(f"    time to alarm projected at the first flag: {len(horizon)}/{n_act} actuators have one")
    if horizon:
        inside = sum(lo <= act <= hi for _, lo, hi, act in horizon)
        est = np.array([h[0] for h in horizon])
        print(
            f"    projected {np.mean(est):.2f} d (mean; 99 % interval {np.mean([h[1] for h in horizon]):.2f}-"
            f"{np.mean([h[2] for h in horizon]):.2f} d) vs {horizon[0][3]:.2f} d until D truly "
            "reached +20 %; "
            f"truth inside the interval {inside}/{len(horizon)}"
        )


def scenario_winding(pool: ProcessPoolExecutor, seed: int, n_act: int = 20) -> None:
    after = 3
    actuators = fleet(n_act, seed + 303)
    plans = [[p] * N_BASELINE + [p.scaled(L=1.2, R=1.13)] * after for p in actuators]
    series = simulate(pool, plans, seed, 3)
    winding, friction_blamed, delays = 0, 0, []
    blames: dict[str, int] = {}
    for s in series:
        health = assess_series(s)
        flag = first_flag(health)
        if flag is None:
            continue
        delays.append(flag - N_BASELINE + 1)
        pt: PointHealth = health.points[flag]
        winding += bool(pt.faults) and pt.faults[0] == "winding"
        friction_blamed += any("D" in q.blame for q in health.points)
        key = "+".join(sorted(pt.blame)) + " -> " + ",".join(pt.faults)
        blames[key] = blames.get(key, 0) + 1
    print(f"(c) L +20 % with R +13 %, {n_act} actuators ({refused(series)} refused)")
    print(f"    flagged after {_counts(delays)} tests; blame at the first flag: {blames}")
    ok = winding == n_act and friction_blamed == 0
    print(
        f"    primary fault winding: {winding}/{n_act}; D ever blamed: {friction_blamed}/{n_act}  "
        f"{'PASS' if ok else 'FAIL'}"
    )


def scenario_fault_free(pool: ProcessPoolExecutor, seed: int, n_act: int = 20, n_tests: int = 100) -> None:
    actuators = fleet(n_act, seed + 404)
    series = simulate(pool, [[p] * n_tests for p in actuators], seed, 4)
    flagged, assessed, projected, margin = 0, 0, 0, np.inf
    healths = [assess_series(s) for s in series]
    for health in healths:
        for pt in health.points:
            if pt.in_baseline:
                continue
            assessed += 1
            flagged += pt.status in ("watch", "alarm")
        projected += len(health.projections)
        margin = min(margin, _watch_margin(health))
    total = n_act * n_tests
    rate = flagged / total
    print(
        f"(d) fault-free: {n_act} actuators x {n_tests} tests = {total} tests, {assessed} assessed "
        f"after their baselines ({refused(series)} refused)"
    )
    print(
        f"    tests with status watch or alarm: {flagged} = {100 * rate:.2f} % of tests "
        f"(target: <= 0.5 %)  {'PASS' if rate <= 0.005 else 'FAIL'}"
    )
    print(
        f"    closest approach to a watch threshold: {margin:.1f} combined std below it; "
        f"spurious time-to-alarm projections after the last test: {projected} of {6 * n_act} parameters"
    )
    zs = {
        p: np.array([pt.parameters[p].z for h in healths for pt in h.points if not pt.in_baseline])
        for p in NAMES
    }
    print(
        "    change in combined std (z), fault-free: std "
        + ", ".join(f"{p} {v.std():.2f}" for p, v in zs.items())
        + " (<= 1: the combined uncertainty is not too small)"
    )


def _watch_margin(health: SeriesHealth) -> float:
    """Smallest (watch threshold - |change|) / std over the assessed tests, in combined std."""
    from actuator.health import Thresholds

    watch = Thresholds().watch_pct
    return min(
        (watch[p] - abs(ph.change_pct)) / ph.std_pct
        for pt in health.points
        if not pt.in_baseline
        for p, ph in pt.parameters.items()
    )


def _counts(values: Sequence[int]) -> str:
    if not values:
        return "none"
    uniq, n = np.unique(values, return_counts=True)
    return ", ".join(f"{u}: {c}x" for u, c in zip(uniq.tolist(), n.tolist(), strict=True))


def main(argv: Sequence[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", choices=("all", "constant", "thermal"), default="all", help="which scenarios")
    args = ap.parse_args(argv)
    from bench.health_thermal import run_all as run_thermal

    start = time.perf_counter()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        if args.only in ("all", "constant"):
            scenario_step(pool, args.seed)
            scenario_ramp(pool, args.seed)
            scenario_winding(pool, args.seed)
            scenario_fault_free(pool, args.seed)
        if args.only in ("all", "thermal"):
            run_thermal(pool, args.seed)
    print(f"runtime {time.perf_counter() - start:.0f} s ({args.workers} workers)")


if __name__ == "__main__":
    main()
