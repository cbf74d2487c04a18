"""Benchmark of the condition-monitoring estimator: accuracy against the Cramer-Rao bound, speed,
a side-by-side with a grey-box fit and ARX, robustness to unmodelled effects, and the test design.

Run: ``make bench`` or ``.venv/bin/python bench/estimation.py [--seeds 300]``. Prints tables (with
the spread of z = error / reported std, 1 for a calibrated std, and a calibration table at the
gateway's default design with and without a timing jitter of the node's loop); with
``--json F`` also writes the figures as JSON. Single-threaded BLAS ("one core").

The Cramer-Rao lower bound is computed here independently of the estimator: Fisher information of
the output-error model with white Gaussian noise of the true standard deviations, with output
sensitivities by central differences of a simulation through scipy's own ZOH discretisation
(``scipy.signal.cont2discrete``) and ``lfilter``, for the five free parameters R, L, D, J and
K = Kt = Ke; the bound of each seed's record is averaged over the seeds.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import TypeVar  # noqa: E402

import numpy as np  # noqa: E402
from scipy import optimize, signal  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actuator.identification.analysis import analyze  # noqa: E402
from actuator.identification.perturbation import PerturbationDesign, run_test, split_seed  # noqa: E402
from actuator.identification.physics import Closure, identifiable_from_tf  # noqa: E402
from actuator.identification.sriv import arx, sriv  # noqa: E402
from actuator.model.params import REFERENCE, PhysicalParams  # noqa: E402
from actuator.model.simulate import Quantisation, SensorNoise, Trajectory, simulate  # noqa: E402
from actuator.model.statespace import DiscreteTF, discrete_tf, electromechanical_ss  # noqa: E402

T = TypeVar("T")
NAMES = ("R", "L", "D", "J", "Kt", "Ke")
FREE = ("R", "L", "D", "J", "K")  # Kt = Ke = K
NOISE = SensorNoise()
RATED_TORQUE_NM = REFERENCE.Kt * 10.0  # Kt times the 10 A current limit


def _vec(p: PhysicalParams) -> np.ndarray:
    return np.array([p.R, p.L, p.D, p.J, p.Kt, p.Ke])


def _from_free(x: np.ndarray) -> PhysicalParams:
    R, L, D, J, K = x
    return PhysicalParams(R=R, L=L, D=D, J=J, Kt=K, Ke=K)


# --- an independent simulation of the noise-free outputs (scipy's ZOH and lfilter) --------------


def _scipy_outputs(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    R, L, D, J, K = x
    A = np.array([[-R / L, -K / L], [K / J, -D / J]])
    B = np.array([[1.0 / L], [0.0]])
    Ad, Bd, Cd, Dd, _ = signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
    num, den = signal.ss2tf(Ad, Bd, Cd, Dd)
    return np.vstack([signal.lfilter(num[j], den, u) for j in range(2)])


def crlb_free(u: np.ndarray, dt: float, truth: PhysicalParams, noise: SensorNoise) -> np.ndarray:
    """Inverse Fisher information for (R, L, D, J, K) of one record's input, shape (5, 5)."""
    x0 = np.array([truth.R, truth.L, truth.D, truth.J, truth.Kt])
    cols = []
    for k in range(5):
        h = 1e-5 * x0[k]
        xp, xm = x0.copy(), x0.copy()
        xp[k] += h
        xm[k] -= h
        cols.append((_scipy_outputs(xp, u, dt) - _scipy_outputs(xm, u, dt)) / (2 * h))
    S = np.stack(cols, axis=-1)  # (2, n, 5)
    fisher = S[0].T @ S[0] / noise.i**2 + S[1].T @ S[1] / noise.w**2
    return np.linalg.inv(fisher)


def crlb_six(cov_free: np.ndarray) -> np.ndarray:
    """Variances of the six parameters (Kt and Ke are the same K)."""
    d = np.diag(cov_free)
    return np.array([d[0], d[1], d[2], d[3], d[4], d[4]])


# --- the estimators compared --------------------------------------------------------------------


def est_ours(u: np.ndarray, i: np.ndarray, w: np.ndarray, rate: float) -> np.ndarray | None:
    r = analyze(u, i, w, rate)
    return np.array([r.parameters[k] for k in NAMES]) if r.accepted else None


def est_arx(u: np.ndarray, i: np.ndarray, w: np.ndarray, rate: float) -> np.ndarray | None:
    m = arx(u, np.vstack([i, w]))
    try:
        q = identifiable_from_tf(DiscreteTF(m.a, m.b, 1.0 / rate).to_continuous())
    except ValueError:
        return None
    return _vec(Closure().physical(q))


def _greybox(simulate: Callable[[np.ndarray, np.ndarray, float], np.ndarray]) -> Callable[..., np.ndarray]:
    """Output-error fit of (R, L, D, J, K) with scipy.optimize.least_squares from the nominal values
    off by 10 %, log-parameters, residuals weighted by the sensor noise of the datasheet."""

    def fit(u: np.ndarray, i: np.ndarray, w: np.ndarray, rate: float) -> np.ndarray:
        dt = 1.0 / rate
        x0 = np.log(np.array([REFERENCE.R, REFERENCE.L, REFERENCE.D, REFERENCE.J, REFERENCE.Kt]) * 1.1)

        def resid(z: np.ndarray) -> np.ndarray:
            y = simulate(np.exp(z), u, dt)
            return np.concatenate([(i - y[0]) / NOISE.i, (w - y[1]) / NOISE.w])

        sol = optimize.least_squares(resid, x0, method="trf", x_scale="jac")
        return _vec(_from_free(np.exp(sol.x)))

    return fit


def _dlsim_outputs(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    R, L, D, J, K = x
    A = np.array([[-R / L, -K / L], [K / J, -D / J]])
    B = np.array([[1.0 / L], [0.0]])
    sysd = signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
    _, y, _ = signal.dlsim(sysd, u)
    return np.asarray(y.T)


est_greybox_dlsim = _greybox(_dlsim_outputs)
est_greybox_lfilter = _greybox(_scipy_outputs)


# --- runs ---------------------------------------------------------------------------------------


@dataclass
class Series:
    """Estimates (rows) and times of one estimator over a set of records."""

    estimates: list[np.ndarray] = field(default_factory=list)
    seconds: list[float] = field(default_factory=list)
    cpu_seconds: list[float] = field(default_factory=list)
    refused: int = 0

    def add(self, est: np.ndarray | None, seconds: float, cpu_seconds: float = float("nan")) -> None:
        self.seconds.append(seconds)
        self.cpu_seconds.append(cpu_seconds)
        if est is None:
            self.refused += 1
        else:
            self.estimates.append(est)


def _timed(fn: Callable[..., T], *args: object) -> tuple[T, float, float]:
    """The result, the wall time and the CPU time of this process [s]: on a shared machine the
    CPU time is the steadier figure (a preempted call's wall time counts the other jobs)."""
    c0, t0 = time.process_time(), time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0, time.process_time() - c0


def accuracy(rate: float, seeds: int, greybox_seeds: int) -> dict[str, object]:
    truth = REFERENCE
    series = {k: Series() for k in ("ours", "arx", "greybox_dlsim", "greybox_lfilter")}
    crlb_vars = []
    z_scores = []
    thetas: dict[str, list[np.ndarray]] = {"sriv": [], "arx": []}
    for seed in range(seeds):
        tr = run_test(truth, rate_hz=rate, seed=seed)
        crlb_vars.append(crlb_six(crlb_free(tr.u, 1.0 / rate, truth, NOISE)))
        # Time the median of three calls: the machine is shared, a single call is noisy.
        runs = [_timed(analyze, tr.u, tr.i, tr.w, rate) for _ in range(3 if seed < 50 else 1)]
        reported = runs[0][0]
        estimate = np.array([reported.parameters[k] for k in NAMES]) if reported.accepted else None
        series["ours"].add(
            estimate, float(np.median([r[1] for r in runs])), float(np.median([r[2] for r in runs]))
        )
        if reported.accepted:
            z_scores.append([(reported.parameters[k] - getattr(truth, k)) / reported.std[k] for k in NAMES])
        series["arx"].add(*_timed(est_arx, tr.u, tr.i, tr.w, rate))
        if seed < 100:
            y = np.vstack([tr.i, tr.w])
            thetas["sriv"].append(sriv(tr.u, y).theta)
            thetas["arx"].append(arx(tr.u, y).theta)
        if seed < greybox_seeds:
            series["greybox_dlsim"].add(*_timed(est_greybox_dlsim, tr.u, tr.i, tr.w, rate))
            series["greybox_lfilter"].add(*_timed(est_greybox_lfilter, tr.u, tr.i, tr.w, rate))
        _progress(f"  {rate:g} Hz", seed + 1, seeds)
    crlb = np.sqrt(np.mean(crlb_vars, axis=0))
    crlb_sub = np.sqrt(np.mean(crlb_vars[:greybox_seeds], axis=0))
    t = _vec(truth)
    out: dict[str, object] = {
        "rate_hz": rate,
        "seeds": seeds,
        "crlb": dict(zip(NAMES, crlb.tolist(), strict=True)),
    }
    print(f"\n== accuracy at {rate:g} Hz, {seeds} seeds (4 s tests, reference actuator and noise) ==")
    print(
        f"{'param':<5}{'truth':>11}{'mean err':>11}{'std':>11}{'CRLB':>11}{'std/CRLB':>10}"
        f"{'bias/std':>10}{'z spread':>10}  target"
    )
    z_spread = np.std(z_scores, axis=0, ddof=1)
    e = np.array(series["ours"].estimates)
    std = e.std(axis=0, ddof=1)
    bias = e.mean(axis=0) - t
    rows = {}
    for k, name in enumerate(NAMES):
        limit = 1.25 if name == "D" else 1.1
        ok = std[k] / crlb[k] <= limit and abs(bias[k] / std[k]) <= 0.2
        rows[name] = {
            "std": std[k],
            "crlb": crlb[k],
            "ratio": std[k] / crlb[k],
            "bias_over_std": bias[k] / std[k],
            "z_spread": z_spread[k],
        }
        print(
            f"{name:<5}{t[k]:>11.4g}{bias[k]:>11.2e}{std[k]:>11.3e}{crlb[k]:>11.3e}{std[k] / crlb[k]:>10.3f}"
            f"{bias[k] / std[k]:>10.3f}{z_spread[k]:>10.3f}  <= {limit}x, |bias| <= 0.2 std: "
            f"{'ok' if ok else 'MISSED'}"
        )
    out["ours"] = rows
    out["ours_refused"] = series["ours"].refused
    print(f"refused: {series['ours'].refused} of {seeds}")
    print(f"\n-- side by side at {rate:g} Hz (grey-box on the first {greybox_seeds} of the same records) --")
    print(f"{'method':<34}{'median ms':>10}" + "".join(f"{n + ' RMS/CRLB':>14}" for n in NAMES))
    side = {}
    for name, label in (
        ("ours", "SRIV + ML refinement (ours)"),
        ("greybox_dlsim", "grey-box least_squares, dlsim"),
        ("greybox_lfilter", "grey-box least_squares, lfilter"),
        ("arx", "ARX least squares"),
    ):
        s = series[name]
        est = np.array(s.estimates if name not in ("ours", "arx") else s.estimates[:greybox_seeds])
        med = 1e3 * float(np.median(s.seconds))
        cpu = 1e3 * float(np.median(s.cpu_seconds))
        if est.size == 0:
            side[name] = {"median_ms": med, "median_cpu_ms": cpu, "refused": s.refused}
            print(f"{label:<34}{med:>10.2f}  no estimate: {s.refused} records without a continuous model")
            continue
        ref = crlb_sub
        err = est - t
        rms = np.sqrt(np.mean(err**2, axis=0))  # RMS error: includes the bias, which is ARX's flaw
        side[name] = {
            "median_ms": med,
            "median_cpu_ms": cpu,
            "rms_over_crlb": dict(zip(NAMES, (rms / ref).tolist(), strict=True)),
        }
        print(f"{label:<34}{med:>10.2f}" + "".join(f"{v:>14.2f}" for v in rms / ref))
    out["side_by_side"] = side
    ours_g = np.array(series["ours"].estimates[:greybox_seeds])
    grey = np.array(series["greybox_dlsim"].estimates)
    if len(grey) == len(ours_g) and len(grey):
        diff = np.max(np.abs(ours_g - grey) / crlb_sub, axis=0)
        print(
            "largest |ours - grey-box| per record, in CRLB units: "
            + ", ".join(f"{n} {d:.3f}" for n, d in zip(NAMES, diff, strict=True))
        )
        out["max_diff_ours_greybox_over_crlb"] = dict(zip(NAMES, diff.tolist(), strict=True))
    true_theta = discrete_tf(*electromechanical_ss(truth), 1.0 / rate).theta
    print("discrete coefficients [a1 a2 b_i1 b_i2 b_w1 b_w2], mean error in units of the SRIV std:")
    sd = np.std(thetas["sriv"], axis=0, ddof=1)
    for name in ("sriv", "arx"):
        bias = (np.mean(thetas[name], axis=0) - true_theta) / sd
        print(f"  {name.upper():<5}" + "".join(f"{v:>10.2f}" for v in bias))
        out[f"theta_bias_over_std_{name}"] = bias.tolist()
    speedup = side["greybox_dlsim"]["median_ms"] / side["ours"]["median_ms"]
    speedup_lf = side["greybox_lfilter"]["median_ms"] / side["ours"]["median_ms"]
    cpu_lf = side["greybox_lfilter"]["median_cpu_ms"] / side["ours"]["median_cpu_ms"]
    cpu_dl = side["greybox_dlsim"]["median_cpu_ms"] / side["ours"]["median_cpu_ms"]
    print(
        f"speed-up over grey-box in this run: {speedup:.0f}x (dlsim), {speedup_lf:.1f}x (lfilter); "
        "targets >= 50x (dlsim), >= 10x (lfilter)"
    )
    print(
        f"  in CPU time of this process (steadier on a shared machine): {cpu_dl:.0f}x (dlsim), "
        f"{cpu_lf:.1f}x (lfilter); ours {side['ours']['median_cpu_ms']:.2f} ms, grey-box lfilter "
        f"{side['greybox_lfilter']['median_cpu_ms']:.2f} ms CPU"
    )
    print(
        f"ours: median {side['ours']['median_ms']:.2f} ms, 90th percentile "
        f"{1e3 * float(np.percentile(series['ours'].seconds, 90)):.2f} ms per record "
        "(target: median <= 5 ms at 1 kHz)"
    )
    out["speedup_vs_greybox_dlsim"] = speedup
    out["speedup_vs_greybox_lfilter"] = speedup_lf
    out["cpu_speedup_vs_greybox_dlsim"] = cpu_dl
    out["cpu_speedup_vs_greybox_lfilter"] = cpu_lf
    return out


def robustness(seeds: int) -> dict[str, object]:
    """Unmodelled Coulomb friction, quantisation and 3x noise; zero-mean against offset design."""
    tc = 0.05 * RATED_TORQUE_NM
    cases = {
        "reference": {},
        "coulomb 5 %": {"coulomb_nm": tc},
        "12-bit quantisation": {"quantisation": Quantisation()},
        "3x noise": {"noise": NOISE.scaled(3.0)},
        "all three": {"coulomb_nm": tc, "quantisation": Quantisation(), "noise": NOISE.scaled(3.0)},
    }
    designs = {"offset 2 V (default)": PerturbationDesign(), "zero mean": PerturbationDesign(offset_v=0.0)}
    t = _vec(REFERENCE)
    out: dict[str, object] = {"coulomb_nm": tc}
    print(f"\n== robustness, 1 kHz, {seeds} seeds; Coulomb 5 % of rated torque = {tc:g} N m ==")
    print("R, L, J, Kt must stay within 3 std + 2 % of the truth (or be refused); D is equivalent viscous.")
    print(
        f"{'design':<22}{'case':<22}{'accepted':>9}"
        + "".join(f"{n + ' err%':>10}" for n in NAMES)
        + f"{'in 3sd+2%':>11}"
    )
    for dname, design in designs.items():
        for cname, kw in cases.items():
            errs, ok, accepted = [], [], 0
            for seed in range(seeds):
                tr = run_test(REFERENCE, seed=10_000 + seed, design=design, **kw)  # type: ignore[arg-type]
                r = analyze(tr.u, tr.i, tr.w, 1000.0, supply_v=24.0, current_limit_a=10.0)
                if not r.accepted:
                    ok.append(True)  # refused with a reason is an allowed outcome
                    continue
                accepted += 1
                est = np.array([r.parameters[k] for k in NAMES])
                sd = np.array([r.std[k] for k in NAMES])
                errs.append(100 * (est - t) / t)
                sel = [0, 1, 3, 4]
                ok.append(bool(np.all(np.abs(est - t)[sel] <= 3 * sd[sel] + 0.02 * t[sel])))
            mean_err = np.mean(errs, axis=0) if errs else np.full(6, np.nan)
            frac = float(np.mean(ok))
            out[f"{dname} / {cname}"] = {
                "accepted": accepted,
                "mean_err_pct": mean_err.tolist(),
                "pass": frac,
            }
            print(
                f"{dname:<22}{cname:<22}{accepted:>5}/{seeds:<3}"
                + "".join(f"{v:>10.2f}" for v in mean_err)
                + f"{100 * frac:>10.0f}%"
            )
        _progress("  robustness", 1, 1)
    print("\n-- D against Coulomb friction (offset design): the equivalent viscous friction rises --")
    d_series = []
    for frac in (0.0, 0.01, 0.025, 0.05):
        ds = []
        for seed in range(min(seeds, 10)):
            tr = run_test(REFERENCE, seed=20_000 + seed, coulomb_nm=frac * RATED_TORQUE_NM)
            r = analyze(tr.u, tr.i, tr.w, 1000.0)
            if r.accepted:
                ds.append(r.parameters["D"])
        mean_w = float(np.mean(tr.w_true))
        d_eq = REFERENCE.D + frac * RATED_TORQUE_NM / mean_w
        d_series.append({"coulomb_pct": 100 * frac, "D": float(np.mean(ds)), "D_eq_at_mean_speed": d_eq})
        print(
            f"  Coulomb {100 * frac:4.1f} % rated: D = {np.mean(ds):.3e} N m s/rad "
            f"(D + Tc/mean speed = {d_eq:.3e})"
        )
    out["d_vs_coulomb"] = d_series
    return out


def _gateway_default_test(seed: int, jitter_s: float) -> Trajectory:
    """The gateway's default test (4 s, 1 kHz, default design) as the protocol carries it: u on
    its 12.5 mV step, current and speed rounded to 5 mA and 0.25 rad/s, the node's loop ticking
    with a timing jitter of ``jitter_s``."""
    excitation, noise = split_seed(seed)
    u = 0.0125 * np.round(PerturbationDesign().input(4000, 1000.0, excitation) / 0.0125)
    q = Quantisation(i=0.005, w=0.25, x=5e-7)
    return simulate(REFERENCE, u, 1000.0, noise=NOISE, quantisation=q, seed=noise, jitter_s=jitter_s)


def calibration(seeds: int) -> dict[str, object]:
    """Spread of z = (estimate - truth) / std at the gateway's default design: 1 when calibrated.

    Both the reported std (the sandwich covariance) and the inverse information alone (the std
    if the residuals were white, ``diagnostics.std_white_noise``), on the same records.
    """
    cases = {
        "gateway default": 0.0,
        "+ 50 us loop jitter": 50e-6,
        "+ 100 us loop jitter": 100e-6,
    }
    t = _vec(REFERENCE)
    out: dict[str, object] = {}
    print(
        f"\n== std calibration at the gateway's default design, {seeds} seeds: "
        "spread of z (target 0.85-1.15) =="
    )
    print(f"{'case':<24}{'std':<14}" + "".join(f"{n:>8}" for n in NAMES))
    for name, jitter in cases.items():
        z, z_white = [], []
        for seed in range(seeds):
            tr = _gateway_default_test(40_000 + seed, jitter)
            r = analyze(tr.u, tr.i, tr.w, 1000.0)
            if not r.accepted:
                continue
            est = np.array([r.parameters[k] for k in NAMES])
            z.append((est - t) / np.array([r.std[k] for k in NAMES]))
            z_white.append((est - t) / np.array([r.diagnostics["std_white_noise"][k] for k in NAMES]))
        spread = np.std(z, axis=0, ddof=1)
        spread_white = np.std(z_white, axis=0, ddof=1)
        out[name] = {
            "accepted": len(z),
            "z_spread": dict(zip(NAMES, spread.tolist(), strict=True)),
            "z_spread_white_noise_std": dict(zip(NAMES, spread_white.tolist(), strict=True)),
        }
        print(f"{name:<24}{'reported':<14}" + "".join(f"{v:>8.3f}" for v in spread))
        print(f"{'':<24}{'white-only':<14}" + "".join(f"{v:>8.3f}" for v in spread_white))
        _progress("  calibration", 1, 1)
    return out


def design_comparison(seeds: int) -> dict[str, object]:
    """Relative std of each parameter for zero-mean noise, the default offset, and a PRBS."""
    designs = {
        "zero-mean noise 2 V": PerturbationDesign(offset_v=0.0),
        "noise 2 V + 2 V offset": PerturbationDesign(),
        "PRBS 2 V + 2 V offset": PerturbationDesign(signal="prbs"),
    }
    out = {}
    print(f"\n== perturbation design, 1 kHz, {seeds} seeds: relative std of each estimate (%) ==")
    print(f"{'design':<26}" + "".join(f"{n:>9}" for n in NAMES))
    t = _vec(REFERENCE)
    for name, design in designs.items():
        est = []
        for seed in range(seeds):
            tr = run_test(REFERENCE, seed=30_000 + seed, design=design)
            e = est_ours(tr.u, tr.i, tr.w, 1000.0)
            if e is not None:
                est.append(e)
        rel = 100 * np.std(est, axis=0, ddof=1) / t
        out[name] = dict(zip(NAMES, rel.tolist(), strict=True))
        print(f"{name:<26}" + "".join(f"{v:>9.3f}" for v in rel))
    return out


def _progress(label: str, done: int, total: int) -> None:
    if sys.stderr.isatty():
        sys.stderr.write(f"\r{label}: {done}/{total}" + ("\n" if done == total else ""))
        sys.stderr.flush()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=300, help="Monte-Carlo records per rate (default 300)")
    parser.add_argument("--greybox-seeds", type=int, default=30, help="records also fitted by the grey-box")
    parser.add_argument("--robust-seeds", type=int, default=30, help="records per robustness case")
    parser.add_argument("--calib-seeds", type=int, default=200, help="records per std-calibration case")
    parser.add_argument("--rates", type=float, nargs="+", default=[1000.0, 2000.0])
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    results: dict[str, object] = {
        "accuracy": [accuracy(r, args.seeds, args.greybox_seeds) for r in args.rates]
    }
    results["calibration"] = calibration(args.calib_seeds)
    results["robustness"] = robustness(args.robust_seeds)
    results["design"] = design_comparison(args.robust_seeds)
    if args.json:
        args.json.write_text(json.dumps(results, indent=2, default=float))
    return 0


if __name__ == "__main__":
    sys.exit(main())
