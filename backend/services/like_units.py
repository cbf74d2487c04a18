"""Temperature referral and like units for stored actuators (the statistics are pure, in actuator/).

* `estimate_of`: what the health assessment sees of a stored test: its parameters referred to
  20 C with the actuator's coefficients when the test has a temperature, as measured otherwise.
  The referral is computed from the stored (measured) columns every time, so a change of the
  actuator's coefficients re-refers its whole history.
* `coefficients_json`: alpha_R and beta_K fitted from the actuator's baseline tests.
* `update_fleet_value`: after each assessment, the actuator's value in its model's distribution
  (the median of its last 5 accepted tests, referred) and whether it is an outlier.
* `model_distribution`: per referred parameter, the distribution over the model's units, with
  each unit's robust z-score.
* `fleet_baseline_for`: the model's baseline for a unit whose own is still forming.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray
from sqlalchemy import select
from sqlalchemy.orm import Session

from actuator import health
from actuator.health import like_units
from actuator.model.thermal import (
    DEFAULT_TEMPERATURE_STD_K,
    T_REF_C,
    Thermal,
    estimate_coefficients,
    refer,
)
from db.models import Actuator, Baseline, TestRun

__all__ = [
    "coefficients_json",
    "estimate_of",
    "fleet_baseline_for",
    "model_distribution",
    "referred_of",
    "referred_values",
    "reform_baseline",
    "thermal_of",
    "update_fleet_value",
]

UNIT_TESTS = 5
"""Newest accepted tests whose median is a unit's value in its model's distribution."""


def thermal_of(a: Actuator) -> Thermal:
    """The actuator's coefficients: its own, or copper and NdFeB."""
    return Thermal.from_json(a.thermal)


def referred_of(t: TestRun, thermal: Thermal) -> dict[str, Any] | None:
    """``referred`` of a stored test (None without a temperature or when refused)."""
    if not t.accepted or t.temperature_c is None:
        return None
    return refer(t.parameters(), t.stds(), t.temperature_c, thermal)


def referred_values(data: NDArray[np.float64], temps: NDArray[np.float64], thermal: Thermal) -> None:
    """Refer a trend's columns in place: ``data`` (n, 12) the six values then the six std [SI],
    ``temps`` (n,) [C] (NaN: no temperature, left as measured). The vector form of `refer`."""
    c = np.array([thermal.alpha_R, 0.0, 0.0, 0.0, thermal.beta_K, thermal.beta_K])
    has_t = np.isfinite(temps)
    dt = np.where(has_t, temps - T_REF_C, 0.0)[:, None]
    f = 1.0 + c[None, :] * dt
    p, s = data[:, :6], data[:, 6:]
    st = np.where(has_t, DEFAULT_TEMPERATURE_STD_K, 0.0)[:, None]
    s_ref = np.hypot(s / f, p * c[None, :] * st / f**2)
    data[:, :6] = p / f
    data[:, 6:] = s_ref


def estimate_of(t: TestRun, thermal: Thermal) -> health.TestEstimate:
    """The test as the assessment sees it: referred to 20 C when it has a temperature."""
    ref = referred_of(t, thermal)
    return health.TestEstimate(
        test_id=t.test_uid,
        time_s=t.started_at.timestamp(),
        parameters=ref["parameters"] if ref else t.parameters(),
        std=ref["std"] if ref else t.stds(),
        accepted=t.accepted,
    )


def coefficients_json(
    session: Session, a: Actuator, b: Baseline | None, *, estimate: bool = True
) -> dict[str, Any]:
    """``thermal`` of the actuator resource: the coefficients in use and those fitted from its tests.

    The fit uses the baseline's tests (the first accepted tests while it forms) that carry a
    temperature, so that a later fault does not bend the line. ``estimate=False`` (the fleet
    list: one query less per actuator) leaves ``estimated`` null."""
    th = thermal_of(a)
    if not estimate:
        source = "actuator" if a.thermal else "material"
        return {"alpha_R": th.alpha_R, "beta_K": th.beta_K, "source": source, "estimated": None}
    q = select(TestRun).where(TestRun.actuator_pk == a.id, TestRun.accepted.is_(True))
    if b is not None and b.state == "active" and b.test_uids:
        q = q.where(TestRun.test_uid.in_(list(b.test_uids)))
    else:
        q = q.order_by(TestRun.started_at, TestRun.id).limit(max(b.n_required if b else 5, 3))
    rows = list(session.scalars(q))
    est = estimate_coefficients([t.temperature_c for t in rows], [t.parameters() for t in rows])
    return {
        "alpha_R": th.alpha_R,
        "beta_K": th.beta_K,
        "source": "actuator" if a.thermal else "material",
        "estimated": {k: (v.to_json() if v is not None else None) for k, v in est.items()},
    }


def reform_baseline(session: Session, a: Actuator, b: Baseline | None) -> None:
    """Re-form an active baseline from its own tests with the actuator's (new) coefficients."""
    if b is None or b.state != "active" or not b.test_uids:
        return
    thermal = thermal_of(a)
    rows = list(
        session.scalars(
            select(TestRun).where(TestRun.actuator_pk == a.id, TestRun.test_uid.in_(list(b.test_uids)))
        )
    )
    members = sorted((estimate_of(t, thermal) for t in rows if t.accepted), key=lambda m: m.time_s)
    if not members:
        return
    # Each parameter from its own members: the first n_required of them that have it.
    parameters, std = {}, {}
    for p in b.parameters or {}:
        having = [m for m in members if p in m.parameters][: b.n_required or len(members)]
        if having:
            formed = health.form_baseline(
                [{p: m.parameters[p]} for m in having], [{p: m.std[p]} for m in having]
            )
            parameters[p], std[p] = formed.parameters[p], formed.std[p]
    b.parameters, b.std = parameters, std


def _unit_value(session: Session, a: Actuator, thermal: Thermal) -> dict[str, float]:
    rows = list(
        session.scalars(
            select(TestRun)
            .where(TestRun.actuator_pk == a.id, TestRun.accepted.is_(True))
            .order_by(TestRun.started_at.desc(), TestRun.id.desc())
            .limit(UNIT_TESTS)
        )
    )[::-1]
    return like_units.unit_value([estimate_of(t, thermal).parameters for t in rows], last=UNIT_TESTS)


def _siblings(session: Session, a: Actuator) -> list[dict[str, float]]:
    """The values of the other units of the actuator's model."""
    if not a.model:
        return []
    rows = session.scalars(
        select(Actuator.fleet_value).where(
            Actuator.model == a.model, Actuator.id != a.id, Actuator.fleet_value.is_not(None)
        )
    )
    return [dict(v) for v in rows if v]


def update_fleet_value(session: Session, a: Actuator) -> None:
    """Store the actuator's value in its model's distribution and its outlier flag."""
    value = _unit_value(session, a, thermal_of(a))
    a.fleet_value = value or None
    if not a.model or not value:
        a.outlier = None
        return
    dist = like_units.distribution([*_siblings(session, a), value])
    flagged = like_units.outliers(value, dist)
    z = like_units.robust_z(value, dist)
    a.outlier = {
        "outlier": bool(flagged),
        "parameters": flagged,
        "z": {p: round(v, 3) for p, v in z.items()},
        "n_units": min((d.n for d in dist.values()), default=0),
        "threshold": like_units.OUTLIER_Z,
    }


def fleet_baseline_for(session: Session, a: Actuator) -> health.Baseline | None:
    """The model's baseline for a unit whose own baseline is forming (None: no model, too few units)."""
    siblings = _siblings(session, a)
    if len(siblings) < like_units.MIN_UNITS:
        return None
    return like_units.fleet_baseline(like_units.distribution(siblings))


def model_distribution(session: Session, model: str) -> dict[str, Any] | None:
    """The model's per-parameter distribution and its units' z-scores (None: no such model)."""
    rows = list(
        session.execute(
            select(Actuator.actuator_id, Actuator.fleet_value, Actuator.status).where(Actuator.model == model)
        ).all()
    )
    if not rows:
        return None
    values = [dict(v) for _, v, _ in rows if v]
    dist = like_units.distribution(values)
    units = []
    for actuator_id, v, status in sorted(rows, key=lambda r: r[0]):
        z = like_units.robust_z(v, dist) if v else {}
        flagged = like_units.outliers(v, dist) if v else []
        units.append(
            {
                "actuator_id": actuator_id,
                "status": status,
                "value": v or None,
                "z": {p: round(x, 3) for p, x in z.items()},
                "outlier": bool(flagged),
                "outlier_parameters": flagged,
            }
        )
    return {
        "model": model,
        "n_units": len(rows),
        "n_with_values": len(values),
        "outlier_threshold": like_units.OUTLIER_Z,
        "min_units": like_units.MIN_UNITS,
        "parameters": {p: d.to_json() for p, d in dist.items()},
        "units": units,
    }
