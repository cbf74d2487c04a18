"""The EMPS benchmark's MATLAB file as an ``ema.loop/1`` record (``ema loop convert``)."""

from __future__ import annotations

from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from actuator.identification.records import loop_record
from contract.loop_record import LoopRecordError

__all__ = ["EMPS_STARTED_AT", "record_from_emps"]


EMPS_STARTED_AT = datetime(2019, 1, 1, tzinfo=UTC)
"""A fixed date for the EMPS record, so that converting it twice gives the same record."""


def record_from_emps(path: Path, *, actuator_id: str = "EMPS") -> dict[str, Any]:
    """The EMPS benchmark's ``DATA_EMPS.mat`` as an ``ema.loop/1`` record.

    ``demand = vir`` [V], ``force_per_unit = gtau`` [N/V], ``x = qm`` [m], ``x_ref = qg`` [m]; the
    rate from the time vector ``t``.

    Raises
    ------
    LoopRecordError
        If the file cannot be read as a MATLAB file with those variables.
    """
    from scipy import io

    try:
        data = io.loadmat(str(path))
    except FileNotFoundError:
        raise LoopRecordError("no such file") from None
    except Exception as exc:  # scipy's readers raise MatReadError, IndexError, ValueError, ...
        raise LoopRecordError(f"not a MATLAB .mat file: {exc}") from None
    missing = [k for k in ("t", "qm", "qg", "vir", "gtau") if k not in data]
    if missing:
        raise LoopRecordError(f"not the EMPS record: missing variable(s) {', '.join(missing)}")
    signals: dict[str, np.ndarray] = {}
    for k in ("t", "qm", "qg", "vir", "gtau"):
        try:
            signals[k] = np.ravel(data[k]).astype(float)
        except (ValueError, TypeError) as exc:
            raise LoopRecordError(f"not the EMPS record: {k} is not numeric ({exc})") from None
    if signals["gtau"].size == 0:
        raise LoopRecordError("not the EMPS record: gtau is empty")
    t = signals["t"]
    if t.size < 2 or not np.all(np.diff(t) > 0):
        raise LoopRecordError("the time vector t must increase")
    # The mean period over the record (the stored times carry single-precision rounding).
    rate = float(round((t.size - 1) / float(t[-1] - t[0]), 6))
    return loop_record(
        signals["vir"],
        signals["qm"],
        rate,
        float(signals["gtau"][0]),
        x_ref=signals["qg"],
        actuator_id=actuator_id,
        started_at=EMPS_STARTED_AT,
        source="emps",
    )
