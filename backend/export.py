"""CSV exports: an actuator's trend and the fleet table, with units in the header.

Spreadsheets and maintenance systems read these; numbers are written in full precision with a
dot for the decimal, times in ISO 8601 UTC, and an empty cell for "none".
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from datetime import datetime
from typing import Any

from actuator.model.params import PARAMETER_UNITS
from db.models import PARAMS

__all__ = ["FLEET_COLUMNS", "fleet_csv", "trend_csv"]

# Each test's temperature (empty when its record had none); the values are then referred to 20 C.
TEMPERATURE = "temperature [degC]"

FLEET_COLUMNS = (
    "actuator_id",
    "name",
    "status",
    "fault",
    "blame",
    "worst_parameter",
    "worst_change [%]",
    "last_test_at [UTC]",
    "tests",
    "open_alarms",
    "time_to_alarm [s]",
    "time_to_alarm_low [s]",
    "time_to_alarm_high [s]",
    "time_to_alarm_parameter",
    "forecast",
    "forecast_reason",
)


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return "" if not math.isfinite(v) else repr(v)
    if isinstance(v, datetime):
        return v.isoformat()
    return str(v)


def _write(header: Sequence[str], rows: Iterable[Sequence[Any]]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(header)
    for r in rows:
        w.writerow([_cell(v) for v in r])
    return out.getvalue()


def trend_csv(trend: dict[str, Any]) -> str:
    """One row per test, oldest first: time, uid, accepted, status, baseline, temperature, and per
    parameter its value and std [SI] and its change against its baseline and that change's std [%].

    For a test with a temperature the values are referred to 20 C, as the assessment used them.
    ``trend`` is `backend.services.trend.trend_data`'s dict."""
    header = ["time [UTC]", "test_uid", "accepted", "status", "baseline_id", TEMPERATURE]
    for p in PARAMS:
        u = PARAMETER_UNITS[p]
        header += [f"{p} [{u}]", f"{p} std [{u}]", f"{p} change [%]", f"{p} change std [%]"]
    cols = trend["parameters"]
    rows = []
    for i, t in enumerate(trend["t"]):
        row: list[Any] = [t, trend["test_uid"][i], trend["accepted"][i], trend["status_at_test"][i]]
        row += [trend["baseline_id"][i], (trend.get("temperature_c") or [None] * len(trend["t"]))[i]]
        for p in PARAMS:
            row += [float(cols[p][k][i]) for k in ("value", "std", "change_pct", "std_pct")]
        rows.append(row)
    return _write(header, rows)


def fleet_csv(rows: Iterable[Sequence[Any]], clock: dict[str, Any]) -> str:
    """The fleet table: `FLEET_COLUMNS`, one row per actuator in the order given. On a demo's
    clock the time-to-alarm headers say so (``[s, demo clock: 1 day per minute]``)."""
    header = list(FLEET_COLUMNS)
    if clock.get("demo"):
        header = [h.replace("[s]", f"[s, {clock['label']}]") for h in header]
    return _write(header, rows)
