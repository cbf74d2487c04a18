"""The trend of an actuator's closed-loop identifications: the four load parameters, their baseline,
health levels, alarms, CSV and PNG.

The statistics are `actuator.health.loop_trend` (pure): the series of accepted loop tests in time
order, recomputed from the stored rows on every read and every upload, so a late upload
(store-and-forward) lands in its place. The levels of the newest test raise, update or clear the
actuator's loop alarms (`backend.services.alarms.sync_alarms` with ``scope="loop"``: causes
``loop_friction`` for viscous and Coulomb friction, ``loop_mass`` for the mass; the offset is
trended, never alarmed), with the condition monitoring's hysteresis (`backend.services.alarm_hysteresis`,
the same ``EMA_ALARM_RECOVERY_MARGIN`` and ``EMA_ALARM_CLEAR_TESTS``): an alarm rises at once and
clears, or softens, only once its parameters have been back past the margin for that many loop
tests. The actuator's ``status`` stays that of its condition-monitoring tests.
"""

from __future__ import annotations

import io
import threading
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from actuator.health import (
    LOOP_FAULT_FAMILIES,
    LOOP_MONITORED,
    LOOP_PARAMETERS,
    LoopPoint,
    LoopThresholds,
    assess_loop_series,
)
from backend.config import Settings
from backend.services.alarm_hysteresis import Hysteresis
from backend.services.alarms import Condition, sync_alarms
from db.models import Actuator, LoopTestRun

__all__ = ["LOOP_CAUSES", "loop_trend_csv", "loop_trend_data", "loop_trend_png", "refresh_loop_alarms"]

UNITS = {"mass_kg": "kg", "viscous_Ns_per_m": "N s/m", "coulomb_N": "N", "offset_N": "N"}
TITLES = {
    "mass_kg": "mass M",
    "viscous_Ns_per_m": "viscous friction Fv",
    "coulomb_N": "Coulomb friction Fc",
    "offset_N": "offset (trended, not alarmed)",
}
LOOP_CAUSES = LOOP_FAULT_FAMILIES
_MESSAGES = {
    "loop_friction": "friction at the load changed (closed-loop identification)",
    "loop_mass": "mass at the load changed: inertia, or the torque constant (closed-loop identification)",
}
_LOCK = threading.Lock()  # matplotlib's shared state (fonts, rcParams) at draw time


def _series(session: Session, a: Actuator, limit: int | None = None) -> list[LoopTestRun]:
    q = (
        select(LoopTestRun)
        .where(LoopTestRun.actuator_pk == a.id, LoopTestRun.accepted.is_(True))
        .order_by(LoopTestRun.started_at, LoopTestRun.id)
    )
    return list(session.scalars(q))[-limit:] if limit else list(session.scalars(q))


def _assess(rows: list[LoopTestRun], thresholds: LoopThresholds) -> tuple[Any, list[LoopPoint]]:
    return assess_loop_series([r.parameters() for r in rows], [r.stds() for r in rows], thresholds)


def loop_trend_data(session: Session, a: Actuator, limit: int = 1000) -> dict[str, Any]:
    """The trend as JSON: the baseline, the thresholds and one point per accepted test, oldest first.

    The whole series is assessed (the baseline is its first tests); ``limit`` keeps the newest
    points only.
    """
    thresholds = LoopThresholds()
    rows = _series(session, a)
    baseline, points = _assess(rows, thresholds)
    pairs = list(zip(rows, points, strict=True))[-limit:]
    last = points[-1] if points else None
    return {
        "actuator_id": a.actuator_id,
        "parameters": list(LOOP_PARAMETERS),
        "monitored": list(LOOP_MONITORED),
        "units": UNITS,
        "thresholds": {
            "watch_pct": thresholds.watch_pct,
            "alarm_pct": thresholds.alarm_pct,
            "n_baseline": thresholds.n_baseline,
            "v_ref_m_s": thresholds.v_ref_m_s,
        },
        "baseline": None if baseline is None else baseline.to_json(),
        "level": "unknown" if baseline is None or last is None else last.level,
        "count": len(rows),
        "points": [
            {
                "test_uid": r.test_uid,
                "started_at": r.started_at.isoformat(),
                "parameters": r.parameters(),
                "std": r.stds(),
                "fit_percent": r.fit_position,
                **p.to_json(),
            }
            for r, p in pairs
        ],
    }


def refresh_loop_alarms(session: Session, a: Actuator, settings: Settings) -> None:
    """Bring the actuator's loop alarms in line with its newest accepted loop test.

    An open alarm whose condition is gone or milder is held by the hysteresis of ``settings``
    (``alarm_recovery_margin``, ``alarm_clear_tests``); a worsening is never delayed.
    """
    thresholds = LoopThresholds()
    _, points = _assess(_series(session, a), thresholds)
    last = points[-1] if points else None
    conditions = []
    if last is not None and not last.in_baseline:
        for cause, params in LOOP_CAUSES.items():
            bad = [p for p in params if last.levels.get(p, "ok") != "ok"]
            if not bad:
                continue
            severity = "alarm" if any(last.levels[p] == "alarm" for p in bad) else "watch"
            changes = ", ".join(f"{p} {last.change_pct[p]:+.1f} %" for p in bad)
            conditions.append(Condition(cause, severity, tuple(bad), f"{_MESSAGES[cause]} ({changes})"))
    hysteresis = None  # while the baseline forms there is nothing to recover against
    if last is not None and not last.in_baseline:
        hysteresis = Hysteresis(
            points, thresholds, settings.alarm_recovery_margin, settings.alarm_clear_tests
        )
    sync_alarms(session, a, conditions, hysteresis=hysteresis, scope="loop")


def loop_trend_csv(data: dict[str, Any]) -> str:
    """One row per accepted test, oldest first: time, uid, level, and per parameter its value and
    std [SI] and change against the baseline [%]; units in the header."""
    import csv

    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    header = ["time [UTC]", "test_uid", "fit [%]", "level"]
    for p in LOOP_PARAMETERS:
        header += [f"{p} [{UNITS[p]}]", f"{p} std [{UNITS[p]}]", f"{p} change [%]"]
    w.writerow(header)
    for pt in data["points"]:
        row = [pt["started_at"], pt["test_uid"], _cell(pt["fit_percent"]), pt["level"]]
        for p in LOOP_PARAMETERS:
            row += [_cell(pt["parameters"][p]), _cell(pt["std"][p]), _cell(pt["change_pct"].get(p))]
        w.writerow(row)
    return out.getvalue()


def _cell(v: float | None) -> str:
    return "" if v is None or not np.isfinite(v) else repr(float(v))


def loop_trend_png(data: dict[str, Any]) -> bytes:
    """Four panels, one per parameter: the estimates with +/-2 std, the baseline mean +/- its
    spread as a band; a point at watch or alarm in that colour."""
    from datetime import datetime

    colours = {"ok": "#1f5fa8", "watch": "#d08c00", "alarm": "#c0392b"}
    points = data["points"]
    t = [datetime.fromisoformat(p["started_at"]) for p in points]
    # matplotlib only when a plot is drawn: the server imports this module at start
    import matplotlib
    import matplotlib.dates as mdates
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    with _LOCK, matplotlib.rc_context({"font.size": 8}):
        fig = Figure(figsize=(9, 5.5), layout="constrained")
        FigureCanvasAgg(fig)
        axes = fig.subplots(2, 2, sharex=True).ravel()
        fig.suptitle(f"{data['actuator_id']}: closed-loop identification, load parameters")
        for ax, p in zip(axes, LOOP_PARAMETERS, strict=True):
            ax.set_title(TITLES[p])
            ax.set_ylabel(UNITS[p])
            if data["baseline"] is not None:
                m, s = data["baseline"]["parameters"][p], data["baseline"]["std"][p]
                ax.axhspan(m - s, m + s, color="#cccccc", alpha=0.6, lw=0, label="baseline +/- spread")
                ax.axhline(m, color="#888888", lw=0.8)
            if not points:
                ax.text(0.5, 0.5, "no accepted closed-loop test yet", transform=ax.transAxes, ha="center")
                continue
            y = np.array([pt["parameters"][p] for pt in points])
            e = 2.0 * np.array([pt["std"][p] for pt in points])
            c = [colours[pt["levels"].get(p, "ok")] for pt in points]
            ax.errorbar(t, y, yerr=e, fmt="none", ecolor="#999999", lw=0.8)
            ax.scatter(t, y, c=c, s=12, zorder=3)
            ax.xaxis.set_major_formatter(
                mdates.ConciseDateFormatter(ax.xaxis.get_major_locator())  # type: ignore[no-untyped-call]
            )
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()
