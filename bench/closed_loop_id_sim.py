"""The simulator study for ``bench/closed_loop_id.py``: Monte-Carlo seeds against the Cramer-Rao bound.

The experiment of `actuator.control.loop_experiment` over many seeds, identified by
`actuator.identification.closed_loop`; the bound is computed here independently of the estimator:
Fisher information of the position output with white noise of the true standard deviation, with
sensitivities by central differences of a simulation through scipy's own ZOH discretisation
(``scipy.signal.cont2discrete``) and ``lfilter``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from scipy import signal

from actuator.control.loop_experiment import LoopExperiment, LoopRecord, run_loop_experiment
from actuator.identification import identify_loop
from bench.closed_loop_id_emps import NAMES, as_vector, std_vector

NOMINAL_2STD = 0.9545  # P(|z| <= 2) for a normal error and an exact std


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
        errors.append(as_vector(r) - np.array([rec.truth[k] for k in NAMES]))
        stds.append(std_vector(r))
        crbs.append(crb_load(rec, 1e-6))
    return MonteCarlo(np.array(errors), np.array(stds), np.array(crbs), refused, np.array(secs))


def wilson_interval(p: np.ndarray, n: int, z: float = 1.96) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval of a binomial proportion ``p`` over ``n`` trials."""
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return centre - half, centre + half
