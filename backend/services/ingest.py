"""Storing an analysed upload: idempotency on test_uid, the actuator, the test row, health, audit."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session

from actuator.identification.version import ANALYSIS_VERSION, analysis_settings
from backend.audit import audit
from backend.auth import Principal
from backend.config import Settings
from backend.retention import purge_actuator
from backend.services.analysis import Processed
from backend.services.health import refresh_health
from backend.services.notify import upload_refused
from contract.errors import Conflict, NotFound
from db.models import PARAMS, Actuator, TestRun

__all__ = ["Stored", "register_actuator", "store_upload"]


def register_actuator(
    session: Session,
    who: Principal,
    actuator_id: str,
    constants: dict[str, float],
    *,
    name: str = "",
    known: dict[str, float] | None = None,
    tags: dict[str, str] | None = None,
    thresholds: dict[str, object] | None = None,
    model: str | None = None,
    thermal: dict[str, float] | None = None,
) -> Actuator:
    """Add an actuator to the registry (the caller checked that it is new and allowed)."""
    a = Actuator(
        actuator_id=actuator_id,
        name=name,
        amplifier_gain=constants["amplifier_gain"],
        gear_ratio=constants["gear_ratio"],
        screw_lead_m=constants["screw_lead_m"],
        known=known,
        tags=tags or {},
        thresholds=thresholds,
        model=model,
        thermal=thermal,
        status="unknown",
        blame=[],
    )
    session.add(a)
    session.flush()
    audit(
        session,
        who,
        "actuator.register",
        actuator_id,
        constants=constants,
        known=known,
        tags=tags or {},
        **({"model": model} if model else {}),
        **({"thermal": thermal} if thermal else {}),
    )
    return a


def _constants_mismatch(a: Actuator, constants: dict[str, float]) -> str | None:
    for key in ("amplifier_gain", "gear_ratio", "screw_lead_m"):
        registered = float(getattr(a, key))
        if abs(constants[key] - registered) > 1e-9 * max(abs(registered), 1.0):
            return f"{key} is {constants[key]:g} in the record but {registered:g} in the registry"
    return None


@dataclass(frozen=True)
class Stored:
    """A stored upload: its test row, its actuator, and whether it is new (not a repeat)."""

    test: TestRun
    actuator: Actuator
    new: bool


def store_upload(session: Session, done: Processed, who: Principal, settings: Settings) -> Stored:
    """Store a processed upload; a repeat of a stored record (same test_uid and content) changes
    nothing and is `Stored` with ``new`` False.

    Raises
    ------
    Conflict
        For a used test_uid with different content, or constants that contradict the registry.
    NotFound
        For an unknown actuator that this key may not register.
    """
    assert done.meta is not None and done.analysis is not None
    meta = done.meta
    existing = session.scalar(select(TestRun).where(TestRun.test_uid == meta["test_uid"]))
    if existing is not None:
        return _repeat(session, existing, done)
    a = session.scalar(select(Actuator).where(Actuator.actuator_id == meta["actuator_id"]).with_for_update())
    if a is None:
        if who.role == "gateway" and settings.gateway_may_register:
            a = register_actuator(session, who, meta["actuator_id"], meta["constants"], known=meta["known"])
        else:
            raise NotFound(
                f"actuator {meta['actuator_id']!r} is not registered; register it first with "
                "POST /api/v1/actuators",
                actuator_id=meta["actuator_id"],
            )
    mismatch = _constants_mismatch(a, meta["constants"])
    if mismatch:
        raise Conflict(
            f"the record does not match actuator {a.actuator_id}: {mismatch}; fix the gateway's "
            "configuration or register the actuator under a new id",
        )
    t = _test_row(a, done, who)
    session.add(t)
    session.flush()
    a.tests_count += 1
    refresh_health(session, a, settings, new=t)
    upload_refused(session, t, a)
    purge_actuator(session, a, settings)
    audit(session, who, "test.upload", t.test_uid, actuator_id=a.actuator_id, accepted=t.accepted)
    return Stored(t, a, new=True)


def _repeat(session: Session, existing: TestRun, done: Processed) -> Stored:
    if existing.digest != done.digest:
        raise Conflict(
            f"test_uid {existing.test_uid} was already used for a different record; every test "
            "needs its own UUID",
        )
    a = session.get(Actuator, existing.actuator_pk)
    assert a is not None
    return Stored(existing, a, new=False)


HEALTH_OF_CURRENT_DRIVEN = ("D", "J")
"""What the health assessment compares of a current-driven test: the mechanical estimates. Its
Kt is the drive's rated value (the record's ``known.Kt``), not a measurement: kept in ``extra``
with the Coulomb friction and the constant torque, never compared with a voltage test's Kt."""


def _test_row(a: Actuator, done: Processed, who: Principal) -> TestRun:
    assert done.meta is not None and done.analysis is not None
    res, meta = done.analysis, done.meta
    params, std, fits = res["parameters"], res["std"], res["fit_percent"]
    current = meta.get("input") == "current"
    t = TestRun(
        test_uid=meta["test_uid"],
        actuator_pk=a.id,
        started_at=datetime.fromisoformat(meta["started_at"]),
        uploaded_by=who.name,
        digest=done.digest,
        sample_rate_hz=meta["sample_rate_hz"],
        n_samples=meta["n_samples"],
        temperature_c=meta.get("temperature_c"),
        raw=done.raw or None,
        raw_bytes=len(done.raw),
        accepted=bool(res["accepted"]),
        reasons=list(res["reasons"]),
        input="current" if current else "voltage",
        fit_current=fits.get("current"),
        fit_speed=fits.get("speed"),
        fit_overall=fits.get("overall"),
        diagnostics=res.get("diagnostics", {}),
        analysis_version=ANALYSIS_VERSION,
        # The record's own inputs too, so that a re-analysis runs on exactly what this one did.
        analysis_settings={
            **analysis_settings(),
            "record": {
                **{k: meta.get(k) for k in ("known", "limits", "temperature_c")},
                **({"input": "current"} if current else {}),
            },
        },
    )
    if t.accepted:
        kept = HEALTH_OF_CURRENT_DRIVEN if current else PARAMS
        for k in kept:
            setattr(t, f"p_{k}", float(params[k]))
            setattr(t, f"s_{k}", float(std[k]))
        if current:
            others = [k for k in params if k not in kept]
            t.extra = {
                "parameters": {k: float(params[k]) for k in others},
                "std": {k: float(std[k]) for k in others},
            }
    return t
