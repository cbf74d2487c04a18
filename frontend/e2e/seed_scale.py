"""Seed a database with a fleet of 10,000 actuators for the dashboard's bench (bulk inserts).

Run: ``.venv/bin/python frontend/e2e/seed_scale.py DB_PATH [--actuators 10000] [--tests 1000]``.
Like ``bench/scale.py`` (rows inserted with SQLAlchemy, not uploaded): every actuator has a
baseline and a latest test, with a spread of statuses, changes, blame and time-to-alarm; the first
one, ``EMA-00000``, has ``--tests`` tests (its trend is what the actuator-page bench draws).
"""

from __future__ import annotations

import argparse
import sys
import time
import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np
from sqlalchemy import insert

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from actuator.model.params import REFERENCE
from db.migrate import upgrade
from db.models import PARAMS, Actuator, Baseline, TestRun
from db.session import make_engine

T0 = datetime(2026, 1, 1, tzinfo=UTC)
FAMILY = {"D": "friction", "R": "winding", "L": "winding", "J": "inertia", "Kt": "magnet", "Ke": "magnet"}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("db", type=Path)
    parser.add_argument("--actuators", type=int, default=10_000)
    parser.add_argument("--tests", type=int, default=1_000, help="tests of the first actuator")
    args = parser.parse_args()
    t_start = time.perf_counter()
    rng = np.random.default_rng(11)
    engine = make_engine(f"sqlite:///{args.db.resolve()}")
    upgrade(engine)
    truth = REFERENCE.as_dict()
    n = args.actuators
    statuses = rng.choice(["ok", "watch", "alarm", "unknown"], size=n, p=[0.9, 0.06, 0.02, 0.02])
    statuses[0] = "watch"
    worst = rng.choice(PARAMS, size=n, p=[0.15, 0.15, 0.4, 0.1, 0.1, 0.1])
    last = T0 + timedelta(days=200)
    actuators = []
    for k in range(n):
        s = str(statuses[k])
        p = str(worst[k])
        change = {
            "ok": abs(rng.normal(1, 1.5)),
            "watch": rng.uniform(5, 12),
            "alarm": rng.uniform(12, 35),
        }.get(s)
        tta = None
        if s == "watch" or (s == "ok" and k % 9 == 0):
            days = float(rng.uniform(5, 120))
            tta = {
                "parameter": p,
                "seconds": days * 86400,
                "low_s": days * 0.7 * 86400,
                "high_s": days * 1.5 * 86400,
                "threshold_pct": 10.0,
                "confidence": 0.99,
                "n_tests": 12,
            }
        actuators.append(
            {
                "actuator_id": f"EMA-{k:05d}",
                "name": f"actuator {k} tail {k // 4}",
                "amplifier_gain": 1.0,
                "gear_ratio": 10.0,
                "screw_lead_m": 0.005,
                "tags": {"site": f"S{k % 40}"},
                "status": s,
                "blame": [p] if s in ("watch", "alarm") else [],
                "fault": FAMILY[p] if s in ("watch", "alarm") else None,
                "worst_change_pct": None if change is None else round(float(change), 4),
                "worst_parameter": None if s == "unknown" else p,
                "time_to_alarm": tta,
                "open_alarms": int(s in ("watch", "alarm")),
                "last_test_at": last - timedelta(hours=float(rng.uniform(0, 72))),
            }
        )
    with engine.begin() as conn:
        conn.execute(insert(Actuator), actuators)
        conn.execute(
            insert(Baseline),
            [
                {
                    "actuator_pk": k + 1,
                    "state": "active",
                    "since": T0,
                    "parameters": truth,
                    "std": {p: 0.003 * v for p, v in truth.items()},
                    "test_uids": [],
                    "n_required": 5,
                }
                for k in range(n)
            ],
        )
    rows: list[dict[str, object]] = []

    def test_row(
        pk: int, when: datetime, scale: dict[str, float], accepted: bool = True
    ) -> dict[str, object]:
        row: dict[str, object] = {
            "test_uid": str(uuid.UUID(int=int(rng.integers(0, 2**63)) << 64 | len(rows))),
            "actuator_pk": pk,
            "started_at": when,
            "uploaded_by": "bench",
            "digest": "0" * 64,
            "sample_rate_hz": 1000.0,
            "n_samples": 4000,
            "raw": None,
            "raw_bytes": 48000,
            "raw_purged_at": T0,
            "accepted": accepted,
            "reasons": [] if accepted else ["no excitation: the input is constant"],
            "fit_current": 99.9 if accepted else None,
            "fit_speed": 99.0 if accepted else None,
            "fit_overall": 99.4 if accepted else None,
            "diagnostics": {},
            "baseline_id": pk,
            "status": "ok" if accepted else None,
            "health": None,
        }
        noise = rng.normal(0, 0.003, 6)
        for p, e in zip(PARAMS, noise, strict=True):
            row[f"p_{p}"] = truth[p] * scale.get(p, 1.0) * (1 + e) if accepted else None
            row[f"s_{p}"] = truth[p] * 0.003 if accepted else None
        return row

    # The first actuator: friction creeping up over its tests, a few refused ones.
    for j in range(args.tests):
        d = 1.0 + 0.12 * max(0.0, (j - args.tests / 2) / (args.tests / 2))
        rows.append(
            test_row(1, last - timedelta(hours=4.8 * (args.tests - 1 - j)), {"D": d}, accepted=j % 97 != 50)
        )
    for pk in range(2, n + 1):
        rows.append(test_row(pk, actuators[pk - 1]["last_test_at"], {}))  # type: ignore[arg-type]
    with engine.begin() as conn:
        for i in range(0, len(rows), 5000):
            conn.execute(insert(TestRun), rows[i : i + 5000])
        conn.exec_driver_sql(
            "UPDATE actuators SET"
            " tests_count = (SELECT count(*) FROM tests t WHERE t.actuator_pk = actuators.id),"
            " latest_test_id = (SELECT max(t.id) FROM tests t"
            " WHERE t.actuator_pk = actuators.id AND t.accepted)"
        )
    engine.dispose()
    print(
        f"seeded {n:,} actuators and {len(rows):,} tests in {time.perf_counter() - t_start:.1f} s",
        file=sys.stderr,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
