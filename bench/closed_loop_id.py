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

Run: ``.venv/bin/python bench/closed_loop_id.py [--seeds 100] [--data PATH]``.
"""

from __future__ import annotations

import os

if __name__ == "__main__":  # one BLAS thread ("one core") when run as the benchmark; not on import
    for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[_var] = "1"

import argparse
import itertools
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import io, signal

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actuator.control.loop_experiment import LoopExperiment, LoopRecord, run_loop_experiment
from actuator.identification import LOAD_PARAMETER_NAMES, LoopIdResult, identify_loop

EMPS_RELATIVE = Path("shared") / "data" / "emps" / "DATA_EMPS.mat"  # beside the repository clone
EMPS_PATH = Path(
    os.environ.get("EMA_EMPS_DATA") or Path(__file__).resolve().parents[1] / ".." / EMPS_RELATIVE
)
NAMES = LOAD_PARAMETER_NAMES
NOMINAL_2STD = 0.9545  # P(|z| <= 2) for a normal error and an exact std
SHORT = {
    "mass_kg": "M [kg]",
    "viscous_Ns_per_m": "Fv [N s/m]",
    "coulomb_N": "Fc [N]",
    "offset_N": "offset [N]",
}


# --- EMPS and the peer ---------------------------------------------------------------------


@dataclass(frozen=True)
class Emps:
    """The EMPS estimation record: time [s], motor position [m], reference [m], voltage [V], gain [N/V]."""

    t: np.ndarray
    qm: np.ndarray
    qg: np.ndarray
    vir: np.ndarray
    gtau: float

    @property
    def rate_hz(self) -> float:
        return float(round(1.0 / float(np.median(np.diff(self.t)))))


def load_emps(path: Path = EMPS_PATH) -> Emps:
    """Read ``DATA_EMPS.mat``; a clear error if it is not there."""
    if not path.is_file():
        raise FileNotFoundError(
            f"the EMPS record is not at {path}: the benchmark data must sit in shared/data/emps/ "
            "beside the repository clone"
        )
    d = io.loadmat(str(path))
    return Emps(
        np.ravel(d["t"]).astype(float),
        np.ravel(d["qm"]).astype(float),
        np.ravel(d["qg"]).astype(float),
        np.ravel(d["vir"]).astype(float),
        float(np.ravel(d["gtau"])[0]),
    )


def _central(x: np.ndarray, dt: float) -> np.ndarray:
    """Central differences, one-sided at the ends (the benchmark's ``diffcent``)."""
    y = np.empty_like(x)
    y[1:-1] = (x[2:] - x[:-2]) / (2.0 * dt)
    y[0] = (x[1] - x[0]) / dt
    y[-1] = (x[-1] - x[-2]) / dt
    return y


@dataclass(frozen=True)
class Idim:
    """The IDIM-LS estimate and its observation matrix (decimated)."""

    theta: np.ndarray  # M, Fv, Fc, offset
    std: np.ndarray
    X: np.ndarray
    y: np.ndarray
    t: np.ndarray

    def relative_force_error(self, theta: np.ndarray, rows: slice | np.ndarray = slice(None)) -> float:
        """``100 |y - X theta| / |y|`` [%] on the decimated force (the benchmark's figure)."""
        y = self.y[rows]
        return float(100.0 * np.linalg.norm(y - self.X[rows] @ theta) / np.linalg.norm(y))


def idim_ls(
    qm: np.ndarray, force: np.ndarray, rate_hz: float, *, cutoff_hz: float = 100.0, decim_hz: float = 40.0
) -> Idim:
    """The EMPS benchmark's IDIM-LS.

    Butterworth low-pass of order 4 at ``cutoff_hz`` applied forward and backward (``filtfilt``),
    central differences for velocity and acceleration, the first 49 samples dropped (edge effects),
    every column and the force decimated (Chebyshev type I, zero phase, factor
    ``round(0.8 fnyq / decim_hz)``), least squares on ``[x'', x', sign(x'), 1]``; the std from the
    residual's std and ``(X' X)^-1``.
    """
    dt = 1.0 / rate_hz
    b, a = signal.butter(4, cutoff_hz / (rate_hz / 2.0))
    q = signal.filtfilt(b, a, qm)
    dq = _central(q, dt)
    ddq = _central(dq, dt)
    border = 49
    X0 = np.column_stack([ddq, dq, np.sign(dq), np.ones_like(dq)])[border:]
    y0 = force[border:]
    ndecim = round(0.8 * rate_hz / 2.0 / decim_hz)
    X = np.column_stack([signal.decimate(X0[:, c], ndecim) for c in range(4)])
    y = signal.decimate(y0, ndecim)
    t = np.arange(y0.size)[::ndecim][: y.size] * dt + border * dt
    theta, *_ = np.linalg.lstsq(X, y, rcond=None)
    err = y - X @ theta
    std = float(np.std(err, ddof=1)) * np.sqrt(np.diag(np.linalg.inv(X.T @ X)))
    return Idim(theta, std, X, y, t)


def _vector(r: LoopIdResult) -> np.ndarray:
    return np.array([r.parameters[k] for k in NAMES])


def _std(r: LoopIdResult) -> np.ndarray:
    return np.array([r.std[k] for k in NAMES])


def emps_comparison(data: Emps) -> dict[str, Any]:
    """Both methods on EMPS, force errors, fit, and the std against a split of the record."""
    force = data.gtau * data.vir
    peer = idim_ls(data.qm, force, data.rate_hz)
    t0 = time.perf_counter()
    ours = identify_loop(data.vir, data.qm, data.rate_hz, data.gtau, keep_simulated=True)
    seconds = time.perf_counter() - t0
    if not ours.accepted:
        raise RuntimeError(f"EMPS refused: {ours.reasons}")
    theta = _vector(ours)
    half = peer.y.size // 2
    first, second = slice(0, half), slice(half, None)
    # Cross-validation: each method fitted on one half, its inverse model judged on the other.
    n = data.qm.size
    cut = n // 2
    peer_a = idim_ls(data.qm[:cut], force[:cut], data.rate_hz)
    peer_b = idim_ls(data.qm[cut:], force[cut:], data.rate_hz)
    ours_a = identify_loop(data.vir[:cut], data.qm[:cut], data.rate_hz, data.gtau)
    ours_b = identify_loop(data.vir[cut:], data.qm[cut:], data.rate_hz, data.gtau)
    cv = {
        "IDIM-LS": 0.5
        * (peer.relative_force_error(peer_a.theta, second) + peer.relative_force_error(peer_b.theta, first)),
        "closed-loop SRIV": 0.5
        * (
            peer.relative_force_error(_vector(ours_a), second)
            + peer.relative_force_error(_vector(ours_b), first)
        ),
    }
    return {
        "peer": peer,
        "ours": ours,
        "seconds": seconds,
        "force_error": {
            "IDIM-LS": peer.relative_force_error(peer.theta),
            "closed-loop SRIV": peer.relative_force_error(theta),
        },
        "force_error_cv": cv,
        "halves": {"ours": (ours_a, ours_b), "peer": (peer_a, peer_b)},
    }


def _refined(theta: np.ndarray, idim: Idim, free: list[int]) -> np.ndarray:
    """``theta`` with its ``free`` entries re-fitted by least squares on ``idim``'s force equation."""
    held = [i for i in range(4) if i not in free]
    coef, *_ = np.linalg.lstsq(idim.X[:, free], idim.y - idim.X[:, held] @ theta[held], rcond=None)
    out = theta.copy()
    out[free] = coef
    return out


def _position_fit(data: Emps, theta: np.ndarray, a: int, b: int) -> float:
    """R_T^2 [%] of the position simulated from the demand on samples ``a:b`` (from the measured
    position and its central-difference speed there)."""
    from actuator.identification import simulate_position

    q = data.qm[a:b]
    v0 = 0.5 * (data.qm[a + 1] - data.qm[a - 1]) * data.rate_hz if a > 0 else 0.0
    x, _ = simulate_position(
        dict(zip(NAMES, theta.tolist(), strict=True)), data.vir[a:b], data.rate_hz, data.gtau, x0=q[0], v0=v0
    )
    return float(100.0 * (1.0 - np.var(q - x) / np.var(q)))


def held_out_trials(data: Emps, cmp: dict[str, Any]) -> dict[str, tuple[float, float, float]]:
    """Each method's figures held out, and the refinement tried to close the force-error gap.

    Returns per row ``(force error on the record [%], force error held out [%], position R_T^2
    [%])``; the position of the rows "held out" is simulated on one half with the parameters of
    the other (the mean of both ways), that of the refined row on the whole record.
    """
    peer, ours = cmp["peer"], cmp["ours"]
    a, b = cmp["halves"]["ours"]
    pa, pb = cmp["halves"]["peer"]
    n = data.qm.size
    cut = n // 2
    half = peer.y.size // 2
    first, second = slice(0, half), slice(half, None)

    def held(ta: np.ndarray, tb: np.ndarray) -> float:
        return 0.5 * (peer.relative_force_error(ta, second) + peer.relative_force_error(tb, first))

    out = {}
    for name, ta, tb in (("IDIM-LS", pa.theta, pb.theta), ("closed-loop SRIV", _vector(a), _vector(b))):
        position = 0.5 * (_position_fit(data, ta, cut, n) + _position_fit(data, tb, 0, cut))
        whole = peer.theta if name == "IDIM-LS" else _vector(ours)
        out[name] = (peer.relative_force_error(whole), held(ta, tb), position)
    # The refinement tried: Coulomb friction and offset re-fitted on the force, M and Fv held.
    free = [2, 3]
    t = _refined(_vector(ours), peer, free)
    ta, tb = _refined(_vector(a), pa, free), _refined(_vector(b), pb, free)
    out["ours, Fc and offset refined on the force"] = (
        peer.relative_force_error(t),
        held(ta, tb),
        _position_fit(data, t, 0, n),
    )
    return out


def split_check(data: Emps, parts: int) -> tuple[np.ndarray, np.ndarray]:
    """Estimates on ``parts`` consecutive pieces: their spread and the mean reported std.

    If the std is honest, the spread of the pieces' estimates about their mean is close to the
    mean std of one piece: returns (sample std of the estimates, RMS of the reported std).
    """
    n = data.qm.size
    edges = np.linspace(0, n, parts + 1).astype(int)
    est, std = [], []
    for a, b in itertools.pairwise(edges):
        r = identify_loop(data.vir[a:b], data.qm[a:b], data.rate_hz, data.gtau)
        if not r.accepted:
            continue
        est.append(_vector(r))
        std.append(_std(r))
    e, s = np.array(est), np.array(std)
    return e.std(axis=0, ddof=1), np.sqrt(np.mean(s**2, axis=0))


def bootstrap_check(data: Emps, reps: int = 40, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Moving-block residual bootstrap of the whole record: (bootstrap std, reported std).

    The measured position is replaced by the simulated one plus the residual resampled in blocks
    (the batch-means block length, so its colour is kept), and identified again from the same
    demand. The spread of those estimates is what the residual's noise alone does to them: it
    checks the batch-means std against the data's own noise, but (unlike the split) not the
    model error (a force that changes along the record, such as the offset's).
    """
    ours = identify_loop(data.vir, data.qm, data.rate_hz, data.gtau, keep_simulated=True)
    assert ours.simulated is not None
    resid = data.qm - ours.simulated
    n = resid.size
    block = int(ours.diagnostics.get("std_block_samples") or 1000)
    rng = np.random.default_rng(seed)
    est = []
    for _ in range(reps):
        starts = rng.integers(0, n - block, size=n // block + 1)
        e = np.concatenate([resid[s : s + block] for s in starts])[:n]
        r = identify_loop(data.vir, ours.simulated + e - e.mean() + resid.mean(), data.rate_hz, data.gtau)
        if r.accepted:
            est.append(_vector(r))
    return np.array(est).std(axis=0, ddof=1), _std(ours)


# --- simulator: Cramer-Rao bound --------------------------------------------------------------


def _scipy_position(p: np.ndarray, u: np.ndarray, shape: np.ndarray, g: float, dt: float) -> np.ndarray:
    """Position of ``M x'' + Fv x' + Fc shape + c0 = g u`` from ``(x0, v0)``, via cont2discrete."""
    m, fv, fc, c0, x0, v0 = p
    A = np.array([[0.0, 1.0], [0.0, -fv / m]])
    B = np.array([[0.0], [1.0 / m]])
    Ad, Bd, _, _, _ = signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 1))), dt, method="zoh")
    force = g * u - fc * shape - c0
    # The recursion of (Ad, Bd): v(k+1) = a22 v(k) + b2 f(k), x(k+1) = x(k) + a12 v(k) + b1 f(k).
    a12, a22, b1, b2 = Ad[0, 1], Ad[1, 1], Bd[0, 0], Bd[1, 0]
    v = signal.lfilter([0.0, b2], [1.0, -a22], force) + v0 * a22 ** np.arange(u.size)
    dx = np.zeros(u.size)
    dx[1:] = a12 * v[:-1] + b1 * force[:-1]
    return np.asarray(x0 + np.cumsum(dx), dtype=float)


def crb_load(rec: LoopRecord, noise_m: float) -> np.ndarray:
    """Cramer-Rao bound of (M, Fv, Fc, offset), shape (4,) std, for one record (x0, v0 nuisance).

    The friction shape is the sign of the true (noise-free) velocity, held fixed: its derivative
    with respect to the parameters is zero almost everywhere.
    """
    dt = 1.0 / rec.rate_hz
    truth = np.array([rec.truth[k] for k in NAMES] + [0.0, 0.0])
    base = _scipy_position(truth, rec.demand, np.zeros(rec.demand.size), rec.force_per_unit, dt)
    shape = np.sign(np.gradient(base, dt))
    cols = []
    scales = np.array([truth[0], truth[1], max(abs(truth[2]), 1.0), 1.0, 1e-3, 1e-3])
    for k in range(6):
        h = 1e-6 * scales[k]
        up, down = truth.copy(), truth.copy()
        up[k] += h
        down[k] -= h
        cols.append(
            (
                _scipy_position(up, rec.demand, shape, rec.force_per_unit, dt)
                - _scipy_position(down, rec.demand, shape, rec.force_per_unit, dt)
            )
            / (2 * h)
        )
    S = np.column_stack(cols)
    fisher = S.T @ S / noise_m**2
    return np.asarray(np.sqrt(np.diag(np.linalg.inv(fisher)))[:4], dtype=float)


@dataclass
class MonteCarlo:
    """Per-seed errors, reported std and Cramer-Rao bounds of the simulator study."""

    errors: np.ndarray  # (seeds, 4)
    std: np.ndarray
    crb: np.ndarray
    refused: int
    seconds: np.ndarray

    @property
    def coverage(self) -> np.ndarray:
        """Fraction of seeds whose estimate is within 2 reported std of the truth, per parameter."""
        return np.asarray(np.mean(np.abs(self.errors) <= 2.0 * self.std, axis=0), dtype=float)

    @property
    def std_over_crb(self) -> np.ndarray:
        """RMS reported std over RMS bound, per parameter."""
        return np.asarray(np.sqrt(np.mean(self.std**2, 0) / np.mean(self.crb**2, 0)), dtype=float)

    @property
    def z(self) -> np.ndarray:
        """Per seed and parameter, the error in units of the reported std [-]; honest: N(0, 1)."""
        return np.asarray(self.errors / self.std, dtype=float)

    @property
    def rms_z(self) -> np.ndarray:
        """RMS of `z` per parameter: 1 for an honest std (a std too small shows as > 1)."""
        return np.asarray(np.sqrt(np.mean(self.z**2, axis=0)), dtype=float)

    def count_probability(self) -> np.ndarray:
        """Per parameter, the probability that an honest std puts this few seeds or fewer within
        2 std (binomial, p = 95.45 %): small (< 5 %) means the std is really too small."""
        from scipy import stats

        n = self.errors.shape[0]
        inside = np.round(self.coverage * n)
        return np.asarray(stats.binom.cdf(inside, n, NOMINAL_2STD), dtype=float)

    @property
    def rms_error_over_crb(self) -> np.ndarray:
        """RMS error over RMS bound, per parameter (the estimator's efficiency)."""
        return np.asarray(np.sqrt(np.mean(self.errors**2, 0) / np.mean(self.crb**2, 0)), dtype=float)


def monte_carlo(seeds: int, *, experiment: LoopExperiment | None = None, first_seed: int = 0) -> MonteCarlo:
    """The simulator study: ideal current loop, reference actuator and sensor noise."""
    errors, stds, crbs, secs = [], [], [], []
    refused = 0
    for seed in range(first_seed, first_seed + seeds):
        rec = run_loop_experiment(seed=seed, experiment=experiment, current_loop_hz=None)
        t0 = time.perf_counter()
        r = identify_loop(rec.demand, rec.x, rec.rate_hz, rec.force_per_unit)
        secs.append(time.perf_counter() - t0)
        if not r.accepted:
            refused += 1
            continue
        errors.append(_vector(r) - np.array([rec.truth[k] for k in NAMES]))
        stds.append(_std(r))
        crbs.append(crb_load(rec, 1e-6))
    return MonteCarlo(np.array(errors), np.array(stds), np.array(crbs), refused, np.array(secs))


def _wilson(p: np.ndarray, n: int, z: float = 1.96) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval of a binomial proportion ``p`` over ``n`` trials."""
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half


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
            th = _vector(r)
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
    lo, hi = _wilson(mc.coverage, n)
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
