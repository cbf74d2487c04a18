"""Benchmark of the closed-loop identification (paper, section 4.1), on a real rig and on the simulator.

1. **EMPS** (``../shared/data/emps/DATA_EMPS.mat``, Janot, Gautier and Brunot 2019): the benchmark's
   own inverse-model least squares (IDIM-LS: Butterworth-filtered position with ``filtfilt``,
   central differences for velocity and acceleration, decimation, least squares on
   ``[x'', x', sign(x'), 1]``) as the peer, side by side with `actuator.identification.closed_loop`; the
   relative force error of the inverse model of each, on the whole record and cross-validated
   between the two halves; the simulated-position fit; the std checked by splitting the record.
2. **Simulator**: the experiment of `actuator.control.loop_experiment` (PIP closed loop, 10 s, steps plus
   band-limited noise on the current demand, the sensor noise of the reference), many seeds:
   coverage of the 2-std intervals and the std against the Cramer-Rao bound. The bound is computed
   here independently of the estimator: Fisher information of the position output with white
   noise of the true standard deviation (1 um), with sensitivities by central differences of a
   simulation through scipy's own ZOH discretisation (``scipy.signal.cont2discrete``) and
   ``lfilter``, for the four parameters and the two initial conditions.
3. **Speed** on the 24.8 s EMPS record, single-threaded BLAS ("one core"): wall and CPU time.

This script runs the study and prints it; the record and its peer are in
``bench/closed_loop_id_emps.py``, the Monte-Carlo study and the bound in ``bench/closed_loop_id_sim.py``.

Run: ``.venv/bin/python bench/closed_loop_id.py [--seeds 100] [--data PATH]``.
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # one BLAS thread ("one core") when run as the benchmark; not on import
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_var] = "1"

import argparse
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actuator.control.loop_experiment import LoopExperiment, run_loop_experiment
from actuator.identification import identify_loop
from bench.closed_loop_id_emps import (
    EMPS_PATH,
    NAMES,
    Emps,
    as_vector,
    bootstrap_check,
    emps_comparison,
    held_out_trials,
    load_emps,
    split_check,
)
from bench.closed_loop_id_sim import monte_carlo, wilson_interval

SHORT = {
    "mass_kg": "M [kg]",
    "viscous_Ns_per_m": "Fv [N s/m]",
    "coulomb_N": "Fc [N]",
    "offset_N": "offset [N]",
}


def _pct(a: float, b: float) -> str:
    return f"{100.0 * (a / b - 1.0):+.1f} %"


def report_emps(data: Emps) -> dict[str, Any]:
    """Print the EMPS comparison; return its figures."""
    from actuator.identification import LoopAcceptance, simulate_position

    cmp = emps_comparison(data)
    peer, ours = cmp["peer"], cmp["ours"]
    print(f"\n== EMPS (DATA_EMPS.mat: {data.qm.size} samples, {data.qm.size / data.rate_hz:.1f} s) ==")
    print("IDIM-LS: Butterworth order 4 at 100 Hz (filtfilt), central differences, decimation by 10,")
    print("LS on [x'', x', sign(x'), 1]. Ours: SRIV output error on the position from the demand alone.")
    targets = {"mass_kg": 3.0, "viscous_Ns_per_m": 10.0, "coulomb_N": 15.0, "offset_N": None}
    print(f"{'parameter':<12}{'IDIM-LS':>20}{'closed-loop SRIV':>24}{'difference':>12}{'target':>9}")
    for i, k in enumerate(NAMES):
        tgt = targets[k]
        print(
            f"{SHORT[k]:<12}{peer.theta[i]:>11.3f} +/- {peer.std[i]:<6.3f}"
            f"{ours.parameters[k]:>13.3f} +/- {ours.std[k]:<7.3f}"
            f"{_pct(ours.parameters[k], peer.theta[i]):>12}{'' if tgt is None else f'{tgt:g} %':>9}"
        )
    print(
        f"  (our std: {ours.diagnostics['std_method']}; white-noise std would be "
        + ", ".join(f"{v:.3g}" for v in ours.diagnostics["white_noise_std"].values())
        + ")"
    )
    fe, cv = cmp["force_error"], cmp["force_error_cv"]
    print("relative force error of the inverse model, 100 |F - X theta| / |F| (decimated record):")
    print(
        f"  on the record:     IDIM-LS {fe['IDIM-LS']:.3f} %   ours {fe['closed-loop SRIV']:.3f} %"
        "   (the peer's own LS criterion: it is the minimum by construction)"
    )
    print(f"  held out (halves): IDIM-LS {cv['IDIM-LS']:.3f} %   ours {cv['closed-loop SRIV']:.3f} %")
    print("held out, and the refinement tried (force on the record / held out; position R_T^2):")
    for name, (fe_all, fe_held, pos) in held_out_trials(data, cmp).items():
        print(f"  {name:<42} {fe_all:.3f} % / {fe_held:.3f} %;  position {pos:.3f} %")
    print(
        "  (position of the first two rows: simulated on one half from the parameters of the other;\n"
        "   of the refined row: on the whole record, from the measured start)"
    )
    x_peer, _ = simulate_position(
        dict(zip(NAMES, peer.theta.tolist(), strict=True)), data.vir, data.rate_hz, data.gtau, x0=data.qm[0]
    )
    fit_peer = 100.0 * (1.0 - np.var(data.qm - x_peer) / np.var(data.qm))
    print(
        f"simulated position from the demand, R_T^2: ours {ours.fit_percent['position']:.3f} %, "
        f"IDIM-LS parameters simulated the same way {fit_peer:.3f} %"
    )
    a, b = cmp["halves"]["ours"]
    pa, pb = cmp["halves"]["peer"]
    print("the two halves of the record, each identified alone (ours | IDIM-LS):")
    for name, r, p in (("first", a, pa), ("second", b, pb)):
        print(
            f"  {name:<7}"
            + "".join(f"{SHORT[k]} {r.parameters[k]:.2f}+/-{r.std[k]:.2f}  " for k in NAMES)
            + "| "
            + " ".join(f"{v:.2f}" for v in p.theta)
        )
    print("honest std: spread of the estimates of consecutive pieces against their reported std")
    print(f"  {'pieces':<8}" + "".join(f"{SHORT[k] + ' spread/std':>24}" for k in NAMES))
    for parts in (2, 3, 4):
        spread, reported = split_check(data, parts)
        print(
            f"  {parts:<8}"
            + "".join(f"{sp:>12.3g}/{rp:<11.3g}" for sp, rp in zip(spread, reported, strict=True))
        )
    boot, reported = bootstrap_check(data)
    print(
        "  bootstrap (40 moving-block resamples of the residual, the whole record): "
        + ", ".join(f"{SHORT[k]} {b:.3g}/{r:.3g}" for k, b, r in zip(NAMES, boot, reported, strict=True))
        + "  (spread/std: the residual's noise only, not the model error)"
    )
    print("noise-model order (RIV with an AR noise model; 0 = SRIV, the default):")
    for order in (1, 2):
        r = identify_loop(
            data.vir, data.qm, data.rate_hz, data.gtau, config=LoopAcceptance(noise_order=order)
        )
        if r.accepted:
            th = as_vector(r)
            print(
                f"  order {order}: "
                + ", ".join(
                    f"{SHORT[k]} {r.parameters[k]:.2f} ({_pct(r.parameters[k], peer.theta[i])})"
                    for i, k in enumerate(NAMES)
                )
                + f"; force error {peer.relative_force_error(th):.3f} %"
            )
        else:
            print(f"  order {order}: refused: {r.reasons}")
    return cmp


def report_speed(data: Emps, repeats: int = 7) -> None:
    """Wall and CPU time of the identification of the whole EMPS record."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        identify_loop(data.vir, data.qm, data.rate_hz, data.gtau)
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    print(
        f"\n== speed: identification of the {data.qm.size / data.rate_hz:.1f} s EMPS record, "
        "one BLAS thread =="
    )
    print(
        f"  CPU time median {1e3 * np.median(cpu):.0f} ms (min {1e3 * min(cpu):.0f}); wall median "
        f"{1e3 * np.median(wall):.0f} ms (min {1e3 * min(wall):.0f}); target 200 ms"
    )
    print(
        f"  (load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores: "
        "wall time includes waiting for a core)"
    )


def report_simulator(seeds: int) -> None:
    """Print the Monte-Carlo study and the current-loop robustness check."""
    from actuator.control.loop_experiment import effective_load_parameters
    from actuator.identification import identify_loop as ident
    from actuator.model.params import REFERENCE

    e = LoopExperiment()
    print(
        f"\n== simulator: {seeds} seeds, PIP closed loop (wn {e.wn_hz:g} Hz, zeta {e.zeta:g}), "
        f"{e.duration_s:g} s =="
    )
    print(
        f"steps +/-{1e3 * e.step_m:g} mm every {e.step_period_s:g} s, band-limited noise "
        f"{e.noise_rms_a:g} A rms ({e.noise_bandwidth_hz:g} Hz) on the current demand; "
        "sensors 0.05 A, 1 rad/s, 1 um; ideal current loop"
    )
    mc = monte_carlo(seeds)
    print(
        f"refused: {mc.refused} of {seeds}; identification time median "
        f"{1e3 * np.median(mc.seconds):.0f} ms wall"
    )
    print(f"{'':<28}" + "".join(f"{SHORT[k]:>14}" for k in NAMES))
    print(
        f"{'within 2 std of the truth':<28}"
        + "".join(f"{100 * v:>13.1f}%" for v in mc.coverage)
        + "   (target >= 95 %)"
    )
    # Sampling noise of that count: an exactly honest std puts 95.45 % inside; over n seeds the
    # count scatters binomially, so the 95 % interval says what a given n can tell apart.
    n = mc.errors.shape[0]
    lo, hi = wilson_interval(mc.coverage, n)
    print(
        f"{'  95 % interval (Wilson)':<28}"
        + "".join(f"{f'{100 * a:.0f}-{100 * b:.0f}%':>14}" for a, b in zip(lo, hi, strict=True))
        + f"   (n = {n}; an honest std: 95.4 %)"
    )
    print(
        f"{'  P(this few | honest std)':<28}"
        + "".join(f"{100 * v:>13.0f}%" for v in mc.count_probability())
        + "   (binomial; < 5 %: the std would be too small)"
    )
    se = 1.0 / math.sqrt(2 * n)
    print(
        f"{'RMS error / reported std':<28}"
        + "".join(f"{v:>14.3f}" for v in mc.rms_z)
        + f"   (honest: 1 +/- {se:.3f})"
    )
    mean_z, se_z = mc.z.mean(0), mc.z.std(0, ddof=1) / math.sqrt(n)
    print(
        f"{'mean error / reported std':<28}"
        + "".join(f"{f'{m:+.3f}({s:.2f})':>14}" for m, s in zip(mean_z, se_z, strict=True))
        + "   (bias; its standard error)"
    )
    print(
        f"{'reported std / CRB':<28}" + "".join(f"{v:>14.3f}" for v in mc.std_over_crb) + "   (target <= 1.5)"
    )
    print(f"{'RMS error / CRB':<28}" + "".join(f"{v:>14.3f}" for v in mc.rms_error_over_crb))
    print(f"{'CRB (RMS over seeds)':<28}" + "".join(f"{v:>14.3g}" for v in np.sqrt(np.mean(mc.crb**2, 0))))
    print(
        "\nthe drive's 500 Hz PI current loop instead of an ideal one (10 seeds): the back-emf leaks through"
    )
    print("the PI (Kt Ke / Ki) and its lag turns viscous friction into inertia (D R / Ki):")
    eff = effective_load_parameters(REFERENCE)
    errs = []
    for seed in range(10):
        rec = run_loop_experiment(seed=seed)
        r = ident(rec.demand, rec.x, rec.rate_hz, rec.force_per_unit)
        if r.accepted:
            errs.append([100 * (r.parameters[k] / eff[k] - 1) for k in NAMES[:2]])
    err = np.array(errs)
    lift = 100 * (eff["mass_kg"] / rec.truth["mass_kg"] - 1)
    print(
        f"  mass: J r^2 {rec.truth['mass_kg']:.1f} kg, effective {eff['mass_kg']:.1f} kg (+{lift:.2f} %); "
        f"estimate - effective: {err[:, 0].mean():+.3f} % (+/- {err[:, 0].std():.3f} %)"
    )
    print(
        f"  viscous: estimate - truth {err[:, 1].mean():+.3f} % (+/- {err[:, 1].std():.3f} %); "
        f"accepted {len(errs)} of 10"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=100, help="Monte-Carlo seeds on the simulator (100)")
    parser.add_argument("--data", type=Path, default=EMPS_PATH, help="DATA_EMPS.mat")
    parser.add_argument("--skip-simulator", action="store_true")
    args = parser.parse_args()
    data = load_emps(args.data)
    report_emps(data)
    report_speed(data)
    if not args.skip_simulator:
        report_simulator(args.seeds)
    return 0


if __name__ == "__main__":
    sys.exit(main())
