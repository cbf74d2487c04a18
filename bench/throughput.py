"""Upload throughput through real HTTP: uvicorn on loopback, 8 concurrent clients, 4 s 1 kHz records.

Run: ``.venv/bin/python bench/throughput.py [--tests 240] [--db sqlite postgresql]``. Each record
is parsed, analysed (SRIV + ML), compressed and stored, and the actuator's health re-assessed,
before the 201 comes back. Target: 60 tests/s or more on this 2-core machine, on both databases.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import uuid
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import httpx
import numpy as np
import psycopg

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from actuator.identification.perturbation import run_test
from actuator.identification.records import record_from_trajectory
from actuator.model.params import REFERENCE
from backend.auth import create_key
from bench.serve import serve
from db.migrate import upgrade
from db.session import make_engine, make_sessionmaker

PG_ADMIN = "postgresql://postgres@127.0.0.1:5432/test"


def bodies(n: int, actuators: int) -> list[bytes]:
    """``n`` distinct records spread over ``actuators`` actuators (simulated once, reused)."""
    base = [run_test(REFERENCE, seed=s) for s in range(min(n, 24))]
    out = []
    for k in range(n):
        rec = record_from_trajectory(base[k % len(base)], 1000.0, actuator_id=f"EMA-T{k % actuators:03d}")
        rec["test_uid"] = str(uuid.uuid4())
        rec["started_at"] = f"2026-{1 + k // 28 % 12:02d}-{1 + k % 28:02d}T{k % 24:02d}:00:00Z"
        out.append(json.dumps(rec).encode())
    return out


def run(url: str, payload: list[bytes], key: str, clients: int) -> tuple[float, list[float], list[int]]:
    headers = {"Authorization": f"Bearer {key}", "Content-Type": "application/json"}
    latencies: list[float] = []
    codes: list[int] = []

    def send(body: bytes, client: httpx.Client) -> None:
        t0 = time.perf_counter()
        codes.append(client.post("/api/v1/tests", content=body).status_code)
        latencies.append(time.perf_counter() - t0)

    pool_clients = [httpx.Client(base_url=url, headers=headers, timeout=120) for _ in range(clients)]
    # Warm-up: the first uploads load the workers' code paths.
    for body in payload[:clients]:
        send(body, pool_clients[0])
    latencies.clear()
    codes.clear()
    t0 = time.perf_counter()
    with ThreadPoolExecutor(clients) as pool:
        list(pool.map(lambda kb: send(kb[1], pool_clients[kb[0] % clients]), enumerate(payload[clients:])))
    elapsed = time.perf_counter() - t0
    for c in pool_clients:
        c.close()
    return elapsed, latencies, codes


def database(kind: str, tmp: Path) -> tuple[str, str | None]:
    if kind == "sqlite":
        return f"sqlite:///{tmp / 'bench.db'}", None
    name = f"ema_bench_{uuid.uuid4().hex[:8]}"
    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    return f"postgresql://postgres@127.0.0.1:5432/{name}", name


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tests", type=int, default=240, help="uploads per database (default 240)")
    parser.add_argument("--clients", type=int, default=8)
    parser.add_argument("--workers", type=int, default=2, help="analysis worker processes per server process")
    parser.add_argument(
        "--server-workers",
        type=int,
        default=1,
        help="ema serve processes on PostgreSQL (SQLite always has one)",
    )
    parser.add_argument("--db", nargs="+", default=["sqlite", "postgresql"], choices=["sqlite", "postgresql"])
    args = parser.parse_args()
    payload = bodies(args.tests + args.clients, actuators=24)
    size = np.mean([len(b) for b in payload]) / 1e3
    print(
        f"{args.tests} uploads of {size:.0f} kB records, {args.clients} concurrent clients, "
        "2 analysis worker processes in all; PostgreSQL with --server-workers processes of ema serve"
    )
    for kind in args.db:
        with tempfile.TemporaryDirectory() as tmp:
            url, pg_name = database(kind, Path(tmp))
            engine = make_engine(url)
            upgrade(engine)
            with make_sessionmaker(engine)() as session:
                key = create_key(session, "gateway")
                session.commit()
            engine.dispose()
            server_workers = args.server_workers if kind == "postgresql" else 1
            workers = args.workers if args.workers is not None else max(1, 2 // server_workers)
            with serve(url, workers, Path(tmp), server_workers) as base:
                elapsed, lat, codes = run(base, payload, key, args.clients)
            if pg_name:
                with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
                    conn.execute(f'DROP DATABASE IF EXISTS "{pg_name}" WITH (FORCE)')
        ok = sum(c == 201 for c in codes)
        label = kind if kind == "sqlite" else f"{kind} ({server_workers} server processes)"
        print(
            f"{label:<11} {ok / elapsed:6.1f} tests/s ({ok}/{len(codes)} stored in {elapsed:.1f} s); latency "
            f"p50 {1e3 * np.percentile(lat, 50):.0f} ms, p95 {1e3 * np.percentile(lat, 95):.0f} ms "
            "(target >= 60 tests/s)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
