"""The common model: continuous state space, exact ZOH discretisation, transfer functions.

States ``x = [I, w, x]``: motor current [A], motor shaft speed [rad/s], ballscrew position [m];
input ``u`` [V] at the amplifier input::

    dI/dt = (-R I - Ke w + Ag u) / L
    dw/dt = (Kt I - D w) / J
    dx/dt = lead / (2 pi N) * w

From u to I and w the transfer functions share one denominator
``Delta(s) = L J s^2 + (R J + L D) s + (R D + Kt Ke)``.

Only five combinations of the six parameters reach the input-output behaviour: R, L, Ke, D/J and
Kt/J (scaling J, D and Kt together leaves both transfer functions unchanged). The sixth relation
that closes the set (Kt = Ke, or a known Kt or J) lives in `actuator.identification.physics`.
"""

from __future__ import annotations

import cmath
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import linalg, signal

from actuator.model.params import Constants, PhysicalParams

__all__ = [
    "ContinuousTF",
    "DiscreteTF",
    "continuous_tf",
    "discrete_tf",
    "electromechanical_ss",
    "identifiable_ss",
    "inverse_zoh",
    "state_space",
    "zoh",
]

Array = NDArray[np.float64]


def state_space(p: PhysicalParams, c: Constants) -> tuple[Array, Array, Array]:
    """Continuous state space ``(A, B, C)`` of docs/model.md, states ``[I, w, x]``.

    Parameters
    ----------
    p : PhysicalParams
        Physical parameters [SI].
    c : Constants
        Amplifier gain, gear ratio and screw lead.

    Returns
    -------
    A : ndarray, shape (3, 3)
        State matrix [1/s and mixed units].
    B : ndarray, shape (3, 1)
        Input matrix [A/(V s) in the first row].
    C : ndarray, shape (3, 3)
        Identity: all three states are measured.
    """
    A = np.array(
        [
            [-p.R / p.L, -p.Ke / p.L, 0.0],
            [p.Kt / p.J, -p.D / p.J, 0.0],
            [0.0, c.position_per_rad, 0.0],
        ]
    )
    B = np.array([[c.amplifier_gain / p.L], [0.0], [0.0]])
    return A, B, np.eye(3)


def electromechanical_ss(p: PhysicalParams, amplifier_gain: float = 1.0) -> tuple[Array, Array]:
    """The two-state (current, speed) part of the model, ``(A, B)`` with A 2x2 and B 2x1."""
    A = np.array([[-p.R / p.L, -p.Ke / p.L], [p.Kt / p.J, -p.D / p.J]])
    B = np.array([[amplifier_gain / p.L], [0.0]])
    return A, B


def identifiable_ss(q: Array, amplifier_gain: float = 1.0) -> tuple[Array, Array]:
    """Two-state model from the identifiable set ``q = [R, L, Ke, D/J, Kt/J]``.

    Parameters
    ----------
    q : array_like, shape (5,)
        R [ohm], L [H], Ke [V s/rad], D/J [1/s], Kt/J [A^-1 s^-2 N m/(kg m^2)].
    amplifier_gain : float
        Ag [V/V].
    """
    R, L, Ke, beta, gamma = np.asarray(q)  # complex q is allowed (complex-step derivatives)
    A = np.array([[-R / L, -Ke / L], [gamma, -beta]])
    B = np.array([[amplifier_gain / L], [0.0 * L]])
    return A, B


def zoh(A: Array, B: Array, dt: float) -> tuple[Array, Array]:
    """Exact zero-order-hold discretisation.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        Continuous state matrix.
    B : ndarray, shape (n, m)
        Continuous input matrix.
    dt : float
        Sample period [s].

    Returns
    -------
    Ad, Bd : ndarray
        ``Ad = exp(A dt)``, ``Bd = int_0^dt exp(A s) ds B``, from one exponential of the
        augmented matrix ``[[A, B], [0, 0]]``.
    """
    n, m = B.shape
    M = np.zeros((n + m, n + m), dtype=np.result_type(A, B))
    M[:n, :n] = A
    M[:n, n:] = B
    E = linalg.expm(M * dt)
    return E[:n, :n], E[:n, n:]


def inverse_zoh(Ad: Array, Bd: Array, dt: float) -> tuple[Array, Array]:
    """Exact inverse of `zoh` by the principal matrix logarithm.

    Raises
    ------
    ValueError
        If ``Ad`` has an eigenvalue on the closed negative real axis: such a discrete system is the
        sample of no real continuous one.
    """
    eig = np.linalg.eigvals(Ad)
    if np.any((np.abs(eig.imag) < 1e-12) & (eig.real <= 0.0)):
        raise ValueError(
            f"the discrete model has a pole at {eig.real.min():.3g} on the negative real axis; "
            "it is the sample of no continuous system"
        )
    n, m = Bd.shape
    M = np.eye(n + m)
    M[:n, :n] = Ad
    M[:n, n:] = Bd
    logM = _real_logm(M) / dt
    return logM[:n, :n], logM[:n, n:]


def _real_logm(M: Array) -> Array:
    """Principal logarithm of a real matrix with no eigenvalue on the closed negative real axis.

    By eigen-decomposition when the eigenvalues are well separated (fast for the 3x3 augmented
    matrix of a 2-state model), else by `scipy.linalg.logm`.
    """
    lam, V = np.linalg.eig(M)
    gaps = np.abs(lam[:, None] - lam[None, :]) + np.eye(lam.size)
    if gaps.min() > 1e-6 and np.linalg.cond(V) < 1e8:
        logM = (V * np.log(lam.astype(complex))) @ np.linalg.inv(V)
    else:
        logM = linalg.logm(M)
    if np.max(np.abs(np.imag(logM))) > 1e-9 * max(np.max(np.abs(np.real(logM))), 1.0):
        raise ValueError("the matrix logarithm of the discrete model is not real")
    return np.asarray(np.real(logM), dtype=float)


def _inverse_zoh_companion(a1: float, a2: float, dt: float) -> tuple[Array, Array] | None:
    """`inverse_zoh` of the controllable-canonical realisation of ``1 + a1 z^-1 + a2 z^-2``, in
    closed form; None when its poles are close to each other or to 1 (then the general path).

    With the poles mu_1, mu_2 of ``Ad`` and ``lambda_i = log(mu_i) / dt``, every function of the
    2x2 ``Ad`` is its interpolation at the two poles: ``Ac = log(Ad) / dt = alpha0 I + alpha1 Ad``
    and ``Bc = Psi^-1 Bd`` with ``Psi = int_0^dt exp(Ac s) ds``, whose inverse interpolates
    ``lambda / (mu - 1)``. Python scalars: the eigen-decomposition of the 3x3 augmented matrix
    cost ten times more for the same numbers.

    Parameters
    ----------
    a1, a2 : float
        Denominator coefficients (dimensionless).
    dt : float
        Sample period [s].

    Raises
    ------
    ValueError
        If a pole is on the closed negative real axis (as `inverse_zoh`).
    """
    if not (np.isfinite(a1) and np.isfinite(a2)):
        return None  # the general path refuses it (cmath would carry NaN through silently)
    root = cmath.sqrt(a1 * a1 - 4.0 * a2)
    mu1, mu2 = (-a1 + root) / 2.0, (-a1 - root) / 2.0
    for mu in (mu1, mu2):
        if abs(mu.imag) < 1e-12 and mu.real <= 0.0:
            raise ValueError(
                f"the discrete model has a pole at {min(mu1.real, mu2.real):.3g} on the negative real axis; "
                "it is the sample of no continuous system"
            )
    scale = max(abs(mu1), abs(mu2), 1.0)
    if min(abs(mu1 - mu2), abs(mu1 - 1.0), abs(mu2 - 1.0)) < 1e-3 * scale:
        return None
    lam1, lam2 = cmath.log(mu1) / dt, cmath.log(mu2) / dt
    gap = mu1 - mu2
    alpha1, alpha0 = (lam1 - lam2) / gap, (mu1 * lam2 - mu2 * lam1) / gap
    k1, k2 = lam1 / (mu1 - 1.0), lam2 / (mu2 - 1.0)
    gamma1, gamma0 = (k1 - k2) / gap, (mu1 * k2 - mu2 * k1) / gap
    if max(abs(alpha1.imag), abs(alpha0.imag)) > 1e-9 * max(abs(alpha1.real) + abs(alpha0.real), 1.0):
        return None  # not a real logarithm: the general path says so
    al1, al0, ga1, ga0 = alpha1.real, alpha0.real, gamma1.real, gamma0.real
    # Ad = [[-a1, -a2], [1, 0]], Bd = [1, 0]'.
    Ac = np.array([[al0 - al1 * a1, -al1 * a2], [al1, al0]])
    Bc = np.array([[ga0 - ga1 * a1], [ga1]])
    return Ac, Bc


@dataclass(frozen=True)
class ContinuousTF:
    """Monic continuous transfer functions from u to I and to w with one denominator.

    ``den = [1, a1, a0]`` is ``s^2 + a1 s + a0``; ``num_i = [c1, c0]`` and ``num_w = [g1, g0]`` are
    the numerators of I/u and w/u (g1 is zero for the physical model).
    """

    den: Array
    num_i: Array
    num_w: Array


def continuous_tf(p: PhysicalParams, amplifier_gain: float = 1.0) -> ContinuousTF:
    """The continuous transfer functions of docs/model.md, normalised by L J.

    ``I/u = Ag (J s + D) / Delta(s)``, ``w/u = Ag Kt / Delta(s)``.
    """
    LJ = p.L * p.J
    den = np.array([1.0, (p.R * p.J + p.L * p.D) / LJ, (p.R * p.D + p.Kt * p.Ke) / LJ])
    num_i = np.array([amplifier_gain * p.J / LJ, amplifier_gain * p.D / LJ])
    num_w = np.array([0.0, amplifier_gain * p.Kt / LJ])
    return ContinuousTF(den, num_i, num_w)


def ss_to_continuous_tf(A: Array, B: Array) -> ContinuousTF:
    """Monic transfer functions of a 2-state system with outputs I = x1 and w = x2."""
    a1 = -np.trace(A)
    a0 = np.linalg.det(A)
    b = B[:, 0]
    # adj(sI - A) = [[s - A22, A12], [A21, s - A11]]
    num_i = np.array([b[0], -A[1, 1] * b[0] + A[0, 1] * b[1]])
    num_w = np.array([b[1], A[1, 0] * b[0] - A[0, 0] * b[1]])
    return ContinuousTF(np.array([1.0, a1, a0]), num_i, num_w)


@dataclass(frozen=True)
class DiscreteTF:
    """Discrete transfer functions from u to I and w with one denominator, for ZOH input.

    ``y_j(k) = (b_j1 q^-1 + b_j2 q^-2) / (1 + a1 q^-1 + a2 q^-2) u(k)``.

    Attributes
    ----------
    a : ndarray, shape (2,)
        Denominator coefficients ``[a1, a2]``.
    b : ndarray, shape (2, 2)
        Numerators, row 0 for current, row 1 for speed: ``[[b_i1, b_i2], [b_w1, b_w2]]``.
    dt : float
        Sample period [s].
    """

    a: Array
    b: Array
    dt: float

    @property
    def theta(self) -> Array:
        """Parameter vector ``[a1, a2, b_i1, b_i2, b_w1, b_w2]``."""
        return np.concatenate([self.a, self.b.ravel()])

    @classmethod
    def from_theta(cls, theta: Array, dt: float) -> DiscreteTF:
        """Inverse of `theta`."""
        theta = np.asarray(theta, dtype=float)
        return cls(theta[:2].copy(), theta[2:6].reshape(2, 2).copy(), dt)

    def simulate(self, u: Array) -> Array:
        """Noise-free outputs from rest, shape (2, len(u)): current [A] and speed [rad/s]."""
        den = np.array([1.0, self.a[0], self.a[1]])
        return np.vstack([signal.lfilter([0.0, bj[0], bj[1]], den, u) for bj in self.b])

    def state_space(self) -> tuple[Array, Array, Array]:
        """Controllable-canonical realisation ``(Ad, Bd, C)`` with C of shape (2, 2)."""
        Ad = np.array([[-self.a[0], -self.a[1]], [1.0, 0.0]])
        Bd = np.array([[1.0], [0.0]])
        return Ad, Bd, self.b.copy()

    def to_continuous(self) -> ContinuousTF:
        """Exact inverse ZOH to monic continuous transfer functions.

        The realisation's outputs are the rows of C; the continuous system is brought to the basis
        in which its states are the two outputs (possible whenever C is invertible).
        """
        Ad, Bd, C = self.state_space()
        fast = _inverse_zoh_companion(float(self.a[0]), float(self.a[1]), self.dt)
        Ac, Bc = fast if fast is not None else inverse_zoh(Ad, Bd, self.dt)
        if abs(np.linalg.det(C)) < 1e-300:
            raise ValueError("the identified numerators are linearly dependent")
        T = C  # new state z = C x = [I, w]
        A_io = T @ Ac @ np.linalg.inv(T)
        B_io = T @ Bc
        return ss_to_continuous_tf(A_io, B_io)


def discrete_tf(A: Array, B: Array, dt: float) -> DiscreteTF:
    """ZOH transfer functions of a continuous 2-state system whose states are I and w."""
    Ad, Bd = zoh(A, B, dt)
    a1 = -np.trace(Ad)
    a2 = np.linalg.det(Ad)
    b = Bd[:, 0]
    # Numerator of C_j adj(zI - Ad) Bd, with the outputs I = x1 and w = x2.
    b_i = np.array([b[0], -Ad[1, 1] * b[0] + Ad[0, 1] * b[1]])
    b_w = np.array([b[1], Ad[1, 0] * b[0] - Ad[0, 0] * b[1]])
    return DiscreteTF(np.array([a1, a2]), np.vstack([b_i, b_w]), dt)
