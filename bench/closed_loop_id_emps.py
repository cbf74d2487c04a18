"""EMPS and its peer for ``bench/closed_loop_id.py``: the rig's record and the benchmark's IDIM-LS.

The EMPS record (``../shared/data/emps/DATA_EMPS.mat``, Janot, Gautier and Brunot 2019) read from
its ``.mat`` file; the benchmark's own inverse-model least squares (IDIM-LS) as the peer of
`actuator.identification.closed_loop`; the comparisons of both on the record (force errors on the
record and held out, simulated-position fit) and the checks of our std (split and bootstrap).
"""

from __future__ import annotations

import itertools
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import io, signal

from actuator.identification import LOAD_PARAMETER_NAMES, LoopIdResult, identify_loop

EMPS_RELATIVE = Path("shared") / "data" / "emps" / "DATA_EMPS.mat"  # beside the repository clone
EMPS_PATH = Path(
    os.environ.get("EMA_EMPS_DATA") or Path(__file__).resolve().parents[1] / ".." / EMPS_RELATIVE
)
NAMES = LOAD_PARAMETER_NAMES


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


def as_vector(r: LoopIdResult) -> np.ndarray:
    """The estimates of ``r`` in the order of `NAMES` (M [kg], Fv [N s/m], Fc [N], offset [N])."""
    return np.array([r.parameters[k] for k in NAMES])


def std_vector(r: LoopIdResult) -> np.ndarray:
    """The reported std of ``r`` in the order of `NAMES`, in the estimates' units."""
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
    theta = as_vector(ours)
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
            peer.relative_force_error(as_vector(ours_a), second)
            + peer.relative_force_error(as_vector(ours_b), first)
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
    for name, ta, tb in (("IDIM-LS", pa.theta, pb.theta), ("closed-loop SRIV", as_vector(a), as_vector(b))):
        position = 0.5 * (_position_fit(data, ta, cut, n) + _position_fit(data, tb, 0, cut))
        whole = peer.theta if name == "IDIM-LS" else as_vector(ours)
        out[name] = (peer.relative_force_error(whole), held(ta, tb), position)
    # The refinement tried: Coulomb friction and offset re-fitted on the force, M and Fv held.
    free = [2, 3]
    t = _refined(as_vector(ours), peer, free)
    ta, tb = _refined(as_vector(a), pa, free), _refined(as_vector(b), pb, free)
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
        est.append(as_vector(r))
        std.append(std_vector(r))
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
            est.append(as_vector(r))
    return np.array(est).std(axis=0, ddof=1), std_vector(ours)
