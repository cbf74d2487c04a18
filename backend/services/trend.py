"""An actuator's trend: its tests as columns, each compared with its own baseline.

The JSON of ``GET /actuators/{id}/trend`` (`trend_data`, `trend_json`) and the input of the trend
image (`trend_plot_input`, drawn by `backend.plots`). The assessment itself is
`backend.services.health`'s; this only reads what it stored.
"""

from __future__ import annotations

from collections import Counter
from datetime import datetime
from typing import Any

import numpy as np
import orjson
from numpy.typing import NDArray
from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.plots import TrendData
from backend.services.baselines import baseline_since
from backend.services.health import thresholds_for
from backend.services.like_units import fleet_baseline_for, referred_values, thermal_of
from backend.services.public import forecast_public
from db.models import PARAMS, Actuator, Baseline, TestRun

__all__ = ["trend_data", "trend_json", "trend_plot_input"]


def trend_data(
    session: Session, a: Actuator, limit: int = 1000, *, analysis_version: str | None = None
) -> dict[str, Any]:
    """The actuator's last ``limit`` tests as columns, each compared with its own baseline.

    The per-parameter columns are numpy arrays (NaN for none): serialise with `trend_json`.
    ``value``, ``std``, ``change_pct`` and ``std_pct`` are what the assessment used: referred to
    20 C for a test with a temperature (``referred``), as measured otherwise; ``measured`` and
    ``measured_change_pct`` are always as measured; ``temperature_c`` is each test's temperature.
    ``analysis_version`` keeps only the tests analysed by that version of the method; every
    point carries its version and ``analysis_versions`` counts them (a trend that mixes two
    methods says so).
    """
    cols = [TestRun.test_uid, TestRun.started_at, TestRun.accepted, TestRun.baseline_id, TestRun.status]
    cols += [getattr(TestRun, f"p_{k}") for k in PARAMS] + [getattr(TestRun, f"s_{k}") for k in PARAMS]
    cols.append(TestRun.analysis_version)
    cols.append(TestRun.temperature_c)
    where = [TestRun.actuator_pk == a.id]
    if analysis_version is not None:
        where.append(TestRun.analysis_version == analysis_version)
    rows: list[Any] = list(
        session.execute(
            select(*cols).where(*where).order_by(TestRun.started_at.desc(), TestRun.id.desc()).limit(limit)
        ).all()
    )[::-1]
    versions = [r[17] or "1" for r in rows]
    baselines = {b.id: b for b in session.scalars(select(Baseline).where(Baseline.actuator_pk == a.id))}
    # While its own baseline forms, a unit of a known model is judged against the model's fleet
    # baseline (`refresh_health`): its tests' changes are given against that one.
    forming = next((b for b in baselines.values() if b.state == "forming"), None)
    model_baseline = fleet_baseline_for(session, a) if forming is not None and a.status != "unknown" else None
    sources = [
        "own"
        if r[3] in baselines and baselines[r[3]].state != "forming"
        else "model"
        if model_baseline is not None and forming is not None and r[3] == forming.id
        else None
        for r in rows
    ]
    th = thresholds_for(session, a)
    temps = [r[18] for r in rows]
    out: dict[str, Any] = {
        "actuator_id": a.actuator_id,
        "status": a.status,
        "t": [r[1].isoformat() for r in rows],
        "test_uid": [r[0] for r in rows],
        "accepted": [bool(r[2]) for r in rows],
        "baseline_id": [r[3] for r in rows],
        "status_at_test": [r[4] for r in rows],
        "analysis_version": versions,
        "analysis_versions": dict(sorted(Counter(versions).items())),
        "temperature_c": temps,
        "referred": [bool(r[2]) and t is not None for r, t in zip(rows, temps, strict=True)],
        "baseline_source": sources,
        "model_baseline": dict(model_baseline.parameters) if model_baseline is not None else None,
        "thresholds": {"watch_pct": th.watch_pct, "alarm_pct": th.alarm_pct, "cusum_h": th.cusum_h},
        **{k: v for k, v in forecast_public(a.time_to_alarm, a.status).items() if k != "time_to_alarm"},
        "baselines": [
            {
                "baseline_id": b.id,
                "state": b.state,
                "since": baseline_since(session, b).isoformat(),
                "reason": b.reason,
                "activated_at": b.activated_at.isoformat() if b.activated_at else None,
                "parameters": b.parameters,
            }
            for b in sorted(baselines.values(), key=lambda b: b.id)
        ],
        "parameters": {},
    }
    # Columns with numpy: the reference value of every row is its own baseline's. NaN stands for
    # "none" (a refused test, no baseline yet) and is written as null by orjson.
    n = len(rows)
    data = np.array([[np.nan if v is None else v for v in r[5:17]] for r in rows], dtype=float).reshape(n, 12)
    measured = data[:, :6].copy()
    referred_values(data, np.array([np.nan if t is None else t for t in temps], dtype=float), thermal_of(a))
    refs = {
        bid: [float((b.parameters or {}).get(k) or np.nan) for k in PARAMS] for bid, b in baselines.items()
    }
    if model_baseline is not None and forming is not None:
        refs[forming.id] = [float(model_baseline.parameters.get(k) or np.nan) for k in PARAMS]
    nan6 = [np.nan] * 6
    ref = np.array([refs.get(r[3], nan6) if r[3] is not None else nan6 for r in rows], dtype=float).reshape(
        n, 6
    )
    with np.errstate(invalid="ignore", divide="ignore"):
        change = np.round(100.0 * (data[:, :6] - ref) / ref, 6)
        std_pct = np.round(100.0 * data[:, 6:] / ref, 6)
        change_measured = np.round(100.0 * (measured - ref) / ref, 6)
    # Rows of the transposes are contiguous, as orjson needs.
    data_t, change_t, std_t = data.T.copy(), change.T.copy(), std_pct.T.copy()
    meas_t, change_meas_t = measured.T.copy(), change_measured.T.copy()
    for j, k in enumerate(PARAMS):
        out["parameters"][k] = {
            "value": data_t[j],
            "std": data_t[6 + j],
            "change_pct": change_t[j],
            "std_pct": std_t[j],
            "measured": meas_t[j],
            "measured_change_pct": change_meas_t[j],
        }
    return out


def trend_plot_input(session: Session, a: Actuator, limit: int = 1000) -> TrendData:
    """The trend of `trend_data` in the shape `backend.plots.render_trend` draws."""
    d = trend_data(session, a, limit)
    times = [datetime.fromisoformat(t) for t in d["t"]]
    first = d["baseline_id"][0] if d["baseline_id"] else None
    switches = [
        times[k] for k in range(1, len(times)) if d["baseline_id"][k] not in (d["baseline_id"][k - 1], first)
    ]
    # Colour the points by their level: read from each test's stored assessment.
    stored: dict[str, Any] = dict(
        session.execute(select(TestRun.test_uid, TestRun.health).where(TestRun.actuator_pk == a.id)).all()
    )
    levels = {
        k: [
            ((stored.get(uid) or {}).get("parameters", {}).get(k) or {}).get("level") for uid in d["test_uid"]
        ]
        for k in PARAMS
    }
    return TrendData(
        actuator_id=a.actuator_id,
        levels=levels,
        status=a.status,
        times=times,
        change_pct={k: _nullable(v["change_pct"]) for k, v in d["parameters"].items()},
        std_pct={k: _nullable(v["std_pct"]) for k, v in d["parameters"].items()},
        watch_pct=d["thresholds"]["watch_pct"],
        alarm_pct=d["thresholds"]["alarm_pct"],
        baseline_times=switches,
        accepted=d["accepted"],
        blame=list(a.blame or []),
        fault=a.fault,
        measured_change_pct={k: _nullable(v["measured_change_pct"]) for k, v in d["parameters"].items()},
        temperature_c=d["temperature_c"],
    )


def _nullable(x: NDArray[np.float64]) -> list[float | None]:
    """A list with NaN as None."""
    return [None if v != v else v for v in x.tolist()]


def trend_json(data: dict[str, Any]) -> bytes:
    """`trend_data` as JSON, NaN as null (orjson: the 1,000-test trend is 400 kB of numbers)."""
    return orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY)
