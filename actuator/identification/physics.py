"""The algebraic transform between transfer functions and the six physical parameters.

The five coefficients of the monic continuous model (``s^2 + a1 s + a0``, ``I/u = (c1 s + c0)/.``,
``w/u = g0/.``) fix five combinations of the physical parameters::

    L = Ag / c1        D/J = c0 / c1        R = L (a1 - D/J)
    Kt/J = g0 / c1     Ke = (a0 L - R D/J) / (Kt/J)

so the input-output data determine R, L and Ke, and only the ratios D/J and Kt/J of the mechanical
side: J, D and Kt scale together. A sixth relation fixes that scale (`Closure`): Kt = Ke (SI units,
true for a permanent-magnet motor, the default), or a known Kt, or a known J.

A known Ke is *not* a sixth relation: Ke is one of the five identified combinations already, so
knowing it says nothing about the scale of J, D and Kt. It fixes Ke (it is not estimated, which
makes the other estimates a little more precise), and the scale still comes from Kt = Ke unless
Kt or J is known too. On a motor with Kt != Ke and only Ke known, J, D and Kt therefore come out
scaled by Ke / Kt; no analysis of u, i and w can tell (`Closure.describe` says which relation
was used).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from actuator.model.params import PhysicalParams
from actuator.model.statespace import ContinuousTF

__all__ = [
    "IDENTIFIABLE_NAMES",
    "Closure",
    "identifiable_from_physical",
    "identifiable_from_tf",
    "numerical_jacobian",
    "physical_jacobian",
    "with_coulomb",
]

Array = NDArray[np.float64]

IDENTIFIABLE_NAMES: tuple[str, ...] = ("R", "L", "Ke", "D/J", "Kt/J")


def identifiable_from_tf(tf: ContinuousTF, amplifier_gain: float = 1.0) -> Array:
    """The identifiable set ``q = [R, L, Ke, D/J, Kt/J]`` from monic continuous transfer functions.

    Parameters
    ----------
    tf : ContinuousTF
        Monic continuous model; the s-coefficient of the speed numerator is ignored (it is zero for
        the physical model).
    amplifier_gain : float
        Ag [V/V].

    Returns
    -------
    ndarray, shape (5,)
        R [ohm], L [H], Ke [V s/rad], D/J [1/s], Kt/J [N m/(A kg m^2)].
    """
    _, a1, a0 = tf.den
    c1, c0 = tf.num_i
    g0 = tf.num_w[1]
    L = amplifier_gain / c1
    beta = c0 / c1
    R = L * (a1 - beta)
    gamma = g0 / c1
    Ke = (a0 * L - R * beta) / gamma
    return np.array([R, L, Ke, beta, gamma])


def identifiable_from_physical(p: PhysicalParams) -> Array:
    """``q = [R, L, Ke, D/J, Kt/J]`` of a physical parameter set."""
    return np.array([p.R, p.L, p.Ke, p.D / p.J, p.Kt / p.J])


@dataclass(frozen=True)
class Closure:
    """The sixth relation that fixes the mechanical scale, from the record's ``known`` block.

    Parameters
    ----------
    Ke : float or None
        Known back-emf constant [V s/rad]: Ke is not estimated, and Kt = Ke unless Kt is known.
    Kt : float or None
        Known torque constant [N m/A].
    J : float or None
        Known inertia [kg m^2].
    """

    Ke: float | None = None
    Kt: float | None = None
    J: float | None = None

    @classmethod
    def from_known(cls, known: Mapping[str, float] | None) -> Closure:
        """Build from a ``known`` mapping such as ``{"Ke": 0.05}``.

        Raises
        ------
        ValueError
            On an unknown key, a value that is not a finite positive number, or both Kt and J
            (the scale is fixed once).
        """
        known = dict(known or {})
        bad = set(known) - {"Ke", "Kt", "J"}
        if bad:
            raise ValueError(f"known: unsupported key(s) {sorted(bad)}; use Ke, Kt or J")
        for k, v in known.items():
            number = isinstance(v, int | float) and not isinstance(v, bool)
            if not (number and np.isfinite(v) and v > 0):
                raise ValueError(f"known: {k} must be a positive number, got {v!r}")
        if "Kt" in known and "J" in known:
            raise ValueError("known: give Kt or J, not both (either one fixes the mechanical scale)")
        return cls(Ke=known.get("Ke"), Kt=known.get("Kt"), J=known.get("J"))

    def describe(self) -> str:
        """The sixth relation in words, e.g. ``"Kt = Ke (assumed); Ke known"``."""
        if self.J is not None:
            scale = "J known"
        elif self.Kt is not None:
            scale = "Kt known"
        else:
            scale = "Kt = Ke (assumed)"
        return scale + ("; Ke known" if self.Ke is not None else "")

    @property
    def fixes_ke(self) -> bool:
        """True when Ke is given rather than estimated."""
        return self.Ke is not None

    def physical(self, q: Array) -> PhysicalParams:
        """Map ``q = [R, L, Ke, D/J, Kt/J]`` to the six physical parameters."""
        R, L, Ke, beta, gamma = (float(v) for v in q)
        if self.Ke is not None:
            Ke = self.Ke
        if self.J is not None:
            J = self.J
            Kt = gamma * J
        else:
            Kt = self.Kt if self.Kt is not None else Ke
            J = Kt / gamma
        return PhysicalParams(R=R, L=L, D=beta * J, J=J, Kt=Kt, Ke=Ke)


def with_coulomb(q: Array, tau: float, closure: Closure, mean_speed: float) -> tuple[PhysicalParams, float]:
    """Physical parameters when Coulomb friction was estimated, and the Coulomb torque [N m].

    ``D`` is then the equivalent viscous friction at the test's mean speed,
    ``D_viscous + Tc / mean|w|``: it rises with the Coulomb friction as the paper's brake did,
    so trends of D see both kinds of friction.

    Parameters
    ----------
    q : ndarray, shape (5,)
        ``[R, L, Ke, D/J, Kt/J]``.
    tau : float
        ``Tc / J`` [rad/s^2].
    closure : Closure
        The sixth relation.
    mean_speed : float
        Mean absolute motor speed during the test [rad/s].
    """
    p = closure.physical(q)
    tc = tau * p.J
    return p.with_values(D=p.D + tc / mean_speed), tc


def physical_jacobian(q: Array, closure: Closure) -> Array:
    """Jacobian ``d p / d q`` of `Closure.physical`, shape (6, 5), in closed form.

    Rows ``[R, L, D, J, Kt, Ke]``, columns ``q = [R, L, Ke, D/J, Kt/J]``: with J known,
    ``Kt = gamma J`` and ``D = beta J``; otherwise ``J = Kt / gamma`` and ``D = beta J`` with
    ``Kt`` known or equal to ``Ke`` (itself known or ``q[2]``).
    """
    _, _, Ke, beta, gamma = (float(v) for v in q)
    jac = np.zeros((6, 5))
    jac[0, 0] = jac[1, 1] = 1.0
    dke = 0.0 if closure.Ke is not None else 1.0  # d Ke / d q[2]
    jac[5, 2] = dke
    if closure.J is not None:
        jac[4, 4] = jac[2, 3] = closure.J  # Kt = gamma J, D = beta J
        return jac
    kt = closure.Kt if closure.Kt is not None else (closure.Ke if closure.Ke is not None else Ke)
    dkt = 0.0 if closure.Kt is not None else dke  # d Kt / d q[2]
    J = kt / gamma
    jac[4, 2] = dkt
    jac[3, 2], jac[3, 4] = dkt / gamma, -J / gamma  # J = Kt / gamma
    jac[2, 2], jac[2, 3], jac[2, 4] = beta * jac[3, 2], J, beta * jac[3, 4]  # D = beta J
    return jac


def numerical_jacobian(fn: Callable[[Array], Array], x: Array) -> Array:
    """Central-difference Jacobian of ``fn`` at ``x``.

    The step is relative (1e-6 of each coordinate, absolute 1e-9 at zero), accurate to ~1e-10
    for the smooth rational maps of this module.
    """
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        h = 1e-6 * abs(x[k]) or 1e-9
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        cols.append((fn(xp) - fn(xm)) / (2 * h))
    return np.column_stack(cols)
