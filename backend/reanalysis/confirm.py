"""Putting staged re-analyses in force (``ema reanalyze --confirm``), one actuator at a time.

Per actuator, in one transaction: the result each test had is kept as a ``previous`` row of
``reanalyses``, the staged result becomes the test's result (with its version and settings), and
the actuator's health is recomputed from the new results: every baseline re-formed from its own
period's tests, the detectors (CUSUM) run again over the history, status, blame, time to alarm
and alarms brought in line with the last test. Nothing is queued for webhooks meanwhile
(`backend.webhooks.events.history_rewrite`): the history is not news; the alarms' own event
history still records every change.

Killed at any point, a confirmation started again finds the actuators already done at the new
version and does the rest: each actuator commits whole or not at all.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker, undefer

from actuator import health
from actuator.identification.version import ANALYSIS_VERSION
from backend.config import Settings
from backend.reanalysis.engine import Selection
from backend.services.health import _write_points, refresh_health, thresholds_for
from backend.services.like_units import estimate_of, thermal_of
from backend.webhooks.events import history_rewrite
from db.models import PARAMS, Actuator, Baseline, Reanalysis, TestRun, utcnow

__all__ = ["ConfirmStats", "confirm", "staged_actuators"]

_RESULT_FIELDS = (
    "accepted",
    "reasons",
    "fit_current",
    "fit_speed",
    "fit_overall",
    *(f"p_{k}" for k in PARAMS),
    *(f"s_{k}" for k in PARAMS),
    "diagnostics",
)


@dataclass
class ConfirmStats:
    """What a confirmation did."""

    actuators: int = 0
    tests: int = 0


def staged_actuators(session: Session, selection: Selection, version: str = ANALYSIS_VERSION) -> list[int]:
    """Primary keys of the selected actuators with staged results of ``version``, in order."""
    q = (
        select(Actuator.id)
        .join(TestRun, TestRun.actuator_pk == Actuator.id)
        .join(Reanalysis, Reanalysis.test_pk == TestRun.id)
        .where(*selection.where(), Reanalysis.analysis_version == version, Reanalysis.state == "staged")
        .distinct()
        .order_by(Actuator.id)
    )
    return list(session.scalars(q))


def confirm(
    sessions: sessionmaker[Session],
    settings: Settings,
    selection: Selection,
    *,
    version: str = ANALYSIS_VERSION,
    progress: Callable[[int], None] | None = None,
) -> ConfirmStats:
    """Put the staged results of ``version`` in force for the selected actuators.

    The selection is that of the run (`Selection`); only tests with a staged result change.
    ``progress`` is called with the tests of every actuator done.
    """
    stats = ConfirmStats()
    with sessions() as session:
        actuators = staged_actuators(session, selection, version)
    for pk in actuators:
        with sessions() as session, history_rewrite():
            a = session.get(Actuator, pk, with_for_update=True)
            if a is None:
                continue
            n = _promote(session, a, selection, version)
            _rebuild_health(session, a, settings)
            session.commit()
        stats.actuators += 1
        stats.tests += n
        if progress is not None:
            progress(n)
    return stats


def _promote(session: Session, a: Actuator, selection: Selection, version: str) -> int:
    """Swap the staged results into the test rows, keeping each old result as ``previous``."""
    pairs = session.execute(
        select(TestRun, Reanalysis)
        .join(Reanalysis, Reanalysis.test_pk == TestRun.id)
        .join(Actuator, Actuator.id == TestRun.actuator_pk)
        .where(TestRun.actuator_pk == a.id, *selection.where())
        .where(Reanalysis.analysis_version == version, Reanalysis.state == "staged")
        .order_by(TestRun.id)
        # Loaded with the rows: one query for the actuator, not one per test and column.
        .options(
            undefer(TestRun.diagnostics),
            undefer(TestRun.analysis_settings),
            undefer(TestRun.health),
            undefer(Reanalysis.diagnostics),
        )
    ).all()
    kept = {
        (r.test_pk, r.analysis_version)
        for r in session.scalars(
            select(Reanalysis).where(
                Reanalysis.test_pk.in_([t.id for t, _ in pairs]), Reanalysis.state == "previous"
            )
        )
    }
    now = utcnow()
    for t, new in pairs:
        if (t.id, t.analysis_version) not in kept and t.analysis_version != version:
            old = Reanalysis(
                test_pk=t.id,
                analysis_version=t.analysis_version,
                settings=t.analysis_settings,
                state="previous",
                created_at=t.received_at,
                confirmed_at=now,
                **{f: getattr(t, f) for f in _RESULT_FIELDS},
            )
            session.add(old)
        for f in _RESULT_FIELDS:
            setattr(t, f, getattr(new, f))
        t.analysis_version = version
        t.analysis_settings = new.settings
        new.state = "confirmed"
        new.confirmed_at = now
    session.flush()
    return len(pairs)


def _rebuild_health(session: Session, a: Actuator, settings: Settings) -> None:
    """Baselines re-formed from the new results, then the current period assessed afresh."""
    th = thresholds_for(session, a)
    baselines = list(
        session.scalars(
            select(Baseline).where(Baseline.actuator_pk == a.id).order_by(Baseline.since, Baseline.id)
        )
    )
    for k, b in enumerate(baselines):
        if b.state != "superseded":
            continue
        end = next((nb.since for nb in baselines[k + 1 :] if nb.since > b.since), None)
        _reform_superseded(session, a, b, end, th)
    for b in baselines:
        if b.state in ("active", "forming"):
            # Formed again from the first accepted tests of its period, now with the new results.
            b.state, b.parameters, b.std, b.test_uids, b.activated_at = "forming", None, None, [], None
    session.flush()
    refresh_health(session, a, settings, full=True)


def _reform_superseded(
    session: Session, a: Actuator, b: Baseline, end: datetime | None, th: health.Thresholds
) -> None:
    """A past baseline's mean and spread from its own period's new results, and their points."""
    q = select(TestRun).where(TestRun.actuator_pk == a.id, TestRun.started_at >= b.since)
    if end is not None:
        q = q.where(TestRun.started_at < end)
    rows = list(session.scalars(q.order_by(TestRun.started_at, TestRun.id)))
    thermal = thermal_of(a)
    series = health.assess_series([estimate_of(t, thermal) for t in rows], th, None)
    if series.baseline is not None:
        b.parameters = dict(series.baseline.parameters)
        b.std = dict(series.baseline.std)
        b.test_uids = list(series.baseline.test_ids)
    _write_points([t for t in rows if t.baseline_id == b.id], series, b, True)
