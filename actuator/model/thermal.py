"""Temperature laws of the motor: parameters referred to 20 C, and the coefficients from history.

The winding resistance follows copper and the torque and back-emf constants follow the magnet's
flux, both linear about the reference temperature ``T_REF_C`` = 20 C:

    R(T)  = R20 (1 + alpha_R (T - 20))
    Kt(T) = Ke(T) = K20 (1 + beta_K (T - 20))

L, D and J are taken as independent of temperature (the law says nothing of them; their change
with temperature is within the tests' scatter for the reference actuator).

Over a -10 to 60 C day R swings by +-14 % and Kt = Ke by +-4 %: the order of the faults the health
assessment must find. Referring every test to 20 C (`refer`) removes the swing; the temperature's
own uncertainty (default 1 K, `DEFAULT_TEMPERATURE_STD_K`) is propagated into the referred std.

`estimate_coefficients` fits alpha_R and beta_K per actuator from its own tests (a straight line
of R and Kt against T - 20), with their std, and flags a coefficient far from its material's
value: a sensor that reads the wrong place (housing lagging the winding) or a winding hot spot.

Temperatures are degrees Celsius [C], differences kelvin [K], coefficients per kelvin [1/K].
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from contract.limits import ALPHA_COPPER, BETA_NDFEB, COEFFICIENT_RANGES, TEMPERATURE_RANGE_C

__all__ = [
    "ALPHA_COPPER",
    "BETA_NDFEB",
    "COEFFICIENT_RANGES",
    "DEFAULT_TEMPERATURE_STD_K",
    "FAR_REL",
    "FAR_Z",
    "MIN_SPAN_K",
    "MIN_TESTS",
    "TEMPERATURE_RANGE_C",
    "T_REF_C",
    "CoefficientEstimate",
    "Thermal",
    "at_temperature",
    "estimate_coefficients",
    "refer",
]

T_REF_C = 20.0
"""Reference temperature of the referred parameters [C]."""

DEFAULT_TEMPERATURE_STD_K = 1.0
"""Standard uncertainty of a record's temperature [K]: the sensor and its distance from the winding."""

MATERIAL = {"alpha_R": ALPHA_COPPER, "beta_K": BETA_NDFEB}

MIN_TESTS = 3
"""Fewest tests with a temperature for an estimate of the coefficients."""

MIN_SPAN_K = 10.0
"""Smallest temperature span of those tests [K]: over less, the slope is the tests' noise."""

FAR_Z = 4.0
"""An estimate is flagged when it is more than ``FAR_Z`` std from the material's value ..."""

FAR_REL = 0.25
"""... and more than ``FAR_REL`` (25 %) of that value from it (a precise estimate 5 % off is a
different alloy, not a fault)."""


@dataclass(frozen=True)
class Thermal:
    """An actuator's temperature coefficients.

    Parameters
    ----------
    alpha_R : float
        Resistance coefficient [1/K], within ``COEFFICIENT_RANGES["alpha_R"]``.
    beta_K : float
        Torque/back-emf constant coefficient [1/K], within ``COEFFICIENT_RANGES["beta_K"]``.

    Raises
    ------
    ValueError
        Naming the coefficient and its range when one is outside it or not a number.
    """

    alpha_R: float = ALPHA_COPPER
    beta_K: float = BETA_NDFEB

    def __post_init__(self) -> None:
        for name in ("alpha_R", "beta_K"):
            v = getattr(self, name)
            lo, hi = COEFFICIENT_RANGES[name]
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"{name} must be a finite number in [{lo}, {hi}] 1/K, got {v!r}")
            if not lo <= v <= hi:
                raise ValueError(f"{name} must be in [{lo}, {hi}] 1/K, got {v}")

    @classmethod
    def from_json(cls, data: Mapping[str, Any] | None) -> Thermal:
        """The coefficients of a stored or uploaded ``{"alpha_R", "beta_K"}`` (missing: defaults).

        Raises
        ------
        ValueError
            On an unknown key or a value outside its range.
        """
        data = dict(data or {})
        unknown = sorted(set(data) - set(MATERIAL))
        if unknown:
            raise ValueError(f"unknown coefficient(s) {unknown}; known: alpha_R, beta_K")
        return cls(**data)

    def to_json(self) -> dict[str, float]:
        """``{"alpha_R": ..., "beta_K": ...}`` [1/K]."""
        return {"alpha_R": self.alpha_R, "beta_K": self.beta_K}

    def factors(self, temperature_c: float) -> dict[str, float]:
        """Per parameter, the value at ``temperature_c`` divided by the value at 20 C."""
        dt = temperature_c - T_REF_C
        fr, fk = 1.0 + self.alpha_R * dt, 1.0 + self.beta_K * dt
        return {"R": fr, "L": 1.0, "D": 1.0, "J": 1.0, "Kt": fk, "Ke": fk}


def at_temperature(
    parameters: Mapping[str, float], temperature_c: float, thermal: Thermal | None = None
) -> dict[str, float]:
    """Parameters at ``temperature_c`` [C] of a motor whose 20 C parameters are given.

    Parameters
    ----------
    parameters : mapping
        ``{R, L, D, J, Kt, Ke}`` at 20 C [SI].
    temperature_c : float
        Winding temperature [C].
    thermal : Thermal, optional
        Coefficients (default copper and NdFeB).

    Examples
    --------
    >>> p = at_temperature({"R": 1.0, "L": 1e-3, "D": 3e-4, "J": 1e-4, "Kt": 0.05, "Ke": 0.05}, 45.0)
    >>> round(p["R"], 5), round(p["Kt"], 5)
    (1.09825, 0.0485)
    """
    f = (thermal or Thermal()).factors(temperature_c)
    return {k: float(v) * f[k] for k, v in parameters.items()}


def refer(
    parameters: Mapping[str, float],
    std: Mapping[str, float],
    temperature_c: float,
    thermal: Thermal | None = None,
    temperature_std_k: float = DEFAULT_TEMPERATURE_STD_K,
) -> dict[str, Any]:
    """The parameters of a test at ``temperature_c`` referred to 20 C, with their std.

    Parameters
    ----------
    parameters, std : mapping
        Estimates ``{R, L, D, J, Kt, Ke}`` at the test's temperature and their std [SI].
    temperature_c : float
        Winding temperature of the test [C].
    thermal : Thermal, optional
        The actuator's coefficients (default copper and NdFeB).
    temperature_std_k : float
        Standard uncertainty of the temperature [K], propagated to the referred std.

    Returns
    -------
    dict
        ``{"temperature_c", "temperature_std_k", "parameters", "std"}``: ``parameters`` at 20 C
        [SI]; ``std`` first order, ``P20 = P / f`` with ``f = 1 + c (T - 20)``:
        ``var(P20) = (std(P) / f)^2 + (P c std(T) / f^2)^2``.

    Examples
    --------
    >>> r = refer({"R": 1.09825, "Kt": 0.0485}, {"R": 0.0, "Kt": 0.0}, 45.0)
    >>> round(r["parameters"]["R"], 6), round(r["parameters"]["Kt"], 6)
    (1.0, 0.05)
    >>> round(r["std"]["R"], 6)  # 1 K of 0.393 %/K, referred
    0.003578
    """
    th = thermal or Thermal()
    f = th.factors(temperature_c)
    coeff = {"R": th.alpha_R, "Kt": th.beta_K, "Ke": th.beta_K}
    out_p: dict[str, float] = {}
    out_s: dict[str, float] = {}
    for k, v in parameters.items():
        fk = f.get(k, 1.0)
        c = coeff.get(k, 0.0)
        out_p[k] = float(v) / fk
        s = float(std.get(k, 0.0)) / fk
        out_s[k] = math.hypot(s, float(v) * c * temperature_std_k / fk**2)
    return {
        "temperature_c": float(temperature_c),
        "temperature_std_k": float(temperature_std_k),
        "parameters": out_p,
        "std": out_s,
    }


@dataclass(frozen=True)
class CoefficientEstimate:
    """One coefficient estimated from an actuator's tests.

    Attributes
    ----------
    value, std : float
        The estimate and its standard deviation [1/K].
    material : float
        The material's value it is compared with [1/K].
    n_tests : int
        Tests in the fit.
    span_k : float
        Their temperature span [K].
    far : bool
        More than `FAR_Z` std and `FAR_REL` from the material's value.
    """

    value: float
    std: float
    material: float
    n_tests: int
    span_k: float
    far: bool

    def to_json(self) -> dict[str, Any]:
        """A JSON-friendly dict of the fields."""
        return {
            "value": self.value,
            "std": self.std,
            "material": self.material,
            "n_tests": self.n_tests,
            "span_k": self.span_k,
            "far_from_material": self.far,
        }


def _fit_coefficient(t: np.ndarray, y: np.ndarray, material: float) -> CoefficientEstimate | None:
    """Straight line ``y = y20 (1 + c (t - 20))`` by least squares; c = slope / intercept."""
    n = t.size
    x = t - T_REF_C
    design = np.column_stack([np.ones(n), x])
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    y20, slope = float(coef[0]), float(coef[1])
    if y20 <= 0:
        return None
    resid = y - design @ coef
    # The scatter about the line says how well the slope is known (n - 2 degrees of freedom).
    var = float(resid @ resid) / (n - 2) if n > 2 else 0.0
    cov = var * np.linalg.inv(design.T @ design)
    c = slope / y20
    grad = np.array([-slope / y20**2, 1.0 / y20])
    std = float(np.sqrt(max(grad @ cov @ grad, 0.0)))
    far = abs(c - material) > FAR_Z * std and abs(c - material) > FAR_REL * abs(material)
    return CoefficientEstimate(c, std, material, n, float(np.ptp(t)), bool(far))


def estimate_coefficients(
    temperatures_c: Sequence[float | None], parameters: Sequence[Mapping[str, float]]
) -> dict[str, CoefficientEstimate | None]:
    """alpha_R and beta_K of one actuator from its tests at several temperatures.

    Parameters
    ----------
    temperatures_c : sequence of float or None
        Each test's temperature [C]; tests without one are left out.
    parameters : sequence of mapping
        Each test's measured (not referred) ``R`` [ohm] and ``Kt`` [N m/A].

    Returns
    -------
    dict
        ``{"alpha_R": CoefficientEstimate or None, "beta_K": ...}``: None with fewer than
        `MIN_TESTS` tests or a span under `MIN_SPAN_K`.

    Examples
    --------
    >>> ts = [0.0, 20.0, 40.0, 60.0]
    >>> ps = [at_temperature({"R": 1.0, "Kt": 0.05}, t) for t in ts]
    >>> est = estimate_coefficients(ts, ps)
    >>> round(est["alpha_R"].value, 5), round(est["beta_K"].value, 5), est["alpha_R"].far
    (0.00393, -0.0012, False)
    """
    out: dict[str, CoefficientEstimate | None] = {"alpha_R": None, "beta_K": None}
    for name, symbol in (("alpha_R", "R"), ("beta_K", "Kt")):
        # each from the tests that measured it (a current-driven test has no R and no own Kt)
        pairs = [
            (float(t), float(p[symbol]))
            for t, p in zip(temperatures_c, parameters, strict=True)
            if t is not None and symbol in p
        ]
        if len(pairs) < MIN_TESTS:
            continue
        t = np.array([p[0] for p in pairs])
        if float(np.ptp(t)) < MIN_SPAN_K:
            continue
        out[name] = _fit_coefficient(t, np.array([p[1] for p in pairs]), MATERIAL[name])
    return out
