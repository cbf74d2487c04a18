"""Read latency at fleet scale: 10,000 actuators, 1,000,000 stored analyses, over real HTTP.

Run: ``.venv/bin/python bench/scale.py [--db sqlite postgresql] [--tests 1000000]``. The bench seeds
the database itself (bulk inserts of realistic rows, raw signals already expired), starts
``ema serve`` in its own process, and times fleet-list pages (sorted by health, filtered by
status, searched) and one actuator's trend of 1,000 tests. Targets: fleet page p95 <= 100 ms,
trend p95 <= 50 ms.
"""

from __future__ import annotations

import argparse
import random
import sys
import tempfile
import time
import uuid
from datetime import UTC, datetime, timedelta
from pathlib import Path

import httpx
import numpy as np
import psycopg
from sqlalchemy import insert

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actuator.model.params import REFERENCE
from backend.auth import create_key
from bench.serve import serve
from db.migrate import upgrade
from db.models import PARAMS, Actuator, Baseline, TestRun
from db.session import make_engine, make_sessionmaker

PG_ADMIN = "postgresql://postgres@127.0.0.1:5432/test"
T0 = datetime(2024, 1, 1, tzinfo=UTC)


def seed(url: str, n_actuators: int, n_tests: int, rng: np.random.Generator) -> str:
    """Fill an empty, migrated database; returns the id of the actuator with 1,000 tests."""
    engine = make_engine(url)
    upgrade(engine)
    truth = REFERENCE.as_dict()
    statuses = rng.choice(["ok", "watch", "alarm", "unknown"], size=n_actuators, p=[0.9, 0.06, 0.02, 0.02])
    per = max(1, -(-(n_tests - 1000) // max(n_actuators - 1, 1)))  # ceil: at least n_tests in all
    with engine.begin() as conn:
        conn.execute(
            insert(Actuator),
            [
                {
                    "actuator_id": f"EMA-{k:05d}",
                    "name": f"actuator {k} tail {k // 4}",
                    "amplifier_gain": 1.0,
                    "gear_ratio": 10.0,
                    "screw_lead_m": 0.005,
                    "tags": {"site": f"S{k % 40}"},
                    "status": str(statuses[k]),
                    "blame": ["D"] if statuses[k] in ("watch", "alarm") else [],
                    "worst_change_pct": float(abs(rng.normal(2, 3))),
                    "worst_parameter": "D",
                    "open_alarms": int(statuses[k] in ("watch", "alarm")),
                }
                for k in range(n_actuators)
            ],
        )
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
                for k in range(n_actuators)
            ],
        )
    big = 1  # actuator pk 1 gets 1,000 tests
    done = 0
    batch: list[dict[str, object]] = []
    with engine.begin() as conn:
        for pk in range(1, n_actuators + 1):
            count = 1000 if pk == big else per
            for j in range(count):
                row: dict[str, object] = {
                    "test_uid": str(uuid.UUID(int=random.getrandbits(128))),
                    "actuator_pk": pk,
                    "started_at": T0 + timedelta(hours=6 * j),
                    "uploaded_by": "bench",
                    "digest": "0" * 64,
                    "sample_rate_hz": 1000.0,
                    "n_samples": 4000,
                    "raw": None,
                    "raw_bytes": 48000,
                    "raw_purged_at": T0,
                    "accepted": True,
                    "reasons": [],
                    "fit_current": 99.9,
                    "fit_speed": 99.0,
                    "fit_overall": 99.4,
                    "diagnostics": {},
                    "baseline_id": pk,
                    "status": "ok",
                    "health": None,
                }
                noise = rng.normal(0, 0.003, 6)
                for p, e in zip(PARAMS, noise, strict=True):
                    row[f"p_{p}"] = truth[p] * (1 + e)
                    row[f"s_{p}"] = truth[p] * 0.003
                batch.append(row)
                if len(batch) >= 20000:
                    conn.execute(insert(TestRun), batch)
                    done += len(batch)
                    batch.clear()
                    print(f"\r  seeding: {done:,} tests", end="", file=sys.stderr, flush=True)
        if batch:
            conn.execute(insert(TestRun), batch)
            done += len(batch)
        conn.exec_driver_sql(f"UPDATE actuators SET tests_count = {per}")
        # One grouped pass (a correlated subquery per actuator is a million-row scan each on a
        # PostgreSQL table that has no statistics yet).
        conn.exec_driver_sql(
            "UPDATE actuators SET latest_test_id = m.mx, last_test_at = m.mt FROM "
            "(SELECT actuator_pk, max(id) AS mx, max(started_at) AS mt FROM tests GROUP BY actuator_pk) AS m "
            "WHERE m.actuator_pk = actuators.id"
        )
    print(f"\r  seeded {n_actuators:,} actuators and {done:,} tests", file=sys.stderr)
    with make_sessionmaker(engine)() as session:
        key = create_key(session, "viewer")
        session.commit()
    engine.dispose()
    return key


def timed(client: httpx.Client, path: str, params: dict[str, object], n: int) -> np.ndarray:
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        r = client.get(path, params=params)
        out.append(time.perf_counter() - t0)
        r.raise_for_status()
    return 1e3 * np.array(out)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--db", nargs="+", default=["sqlite", "postgresql"], choices=["sqlite", "postgresql"])
    parser.add_argument("--actuators", type=int, default=10_000)
    parser.add_argument("--tests", type=int, default=1_000_000)
    parser.add_argument("--requests", type=int, default=200, help="timed requests per query")
    args = parser.parse_args()
    rng = np.random.default_rng(7)
    random.seed(7)
    for kind in args.db:
        with tempfile.TemporaryDirectory() as tmp:
            pg_name = None
            if kind == "sqlite":
                url = f"sqlite:///{Path(tmp) / 'scale.db'}"
            else:
                pg_name = f"ema_scale_{uuid.uuid4().hex[:8]}"
                with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
                    conn.execute(f'CREATE DATABASE "{pg_name}"')
                url = f"postgresql://postgres@127.0.0.1:5432/{pg_name}"
            t0 = time.perf_counter()
            key = seed(url, args.actuators, args.tests, rng)
            if kind == "postgresql":
                with psycopg.connect(url) as conn:
                    conn.execute("ANALYZE")
            print(f"{kind}: seeded in {time.perf_counter() - t0:.0f} s", file=sys.stderr)
            with (
                serve(url, 1, Path(tmp)) as base,
                httpx.Client(base_url=base, timeout=30, headers={"Authorization": f"Bearer {key}"}) as c,
            ):
                queries = {
                    "fleet page, health order": ("/api/v1/actuators", {"limit": 50, "offset": 0}),
                    "fleet page 100, health order": ("/api/v1/actuators", {"limit": 50, "offset": 5000}),
                    "fleet page, status=alarm": ("/api/v1/actuators", {"limit": 50, "status": "alarm"}),
                    "fleet page, search": ("/api/v1/actuators", {"limit": 50, "q": "tail 12"}),
                    "fleet page, sort -worst": (
                        "/api/v1/actuators",
                        {"limit": 50, "sort": "-worst_change_pct"},
                    ),
                    "trend of 1,000 tests": ("/api/v1/actuators/EMA-00000/trend", {}),
                }
                for label, (path, params) in queries.items():
                    timed(c, path, params, 5)  # warm the caches
                    ms = timed(c, path, params, args.requests)
                    target = 50 if "trend" in label else 100
                    print(
                        f"{kind:<11} {label:<30} p50 {np.percentile(ms, 50):6.1f} ms   p95 "
                        f"{np.percentile(ms, 95):6.1f} ms   (target p95 <= {target} ms)"
                    )
            if pg_name:
                with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
                    conn.execute(f'DROP DATABASE IF EXISTS "{pg_name}" WITH (FORCE)')
    return 0


if __name__ == "__main__":
    sys.exit(main())
