"""Re-analysis of stored history at fleet scale (``ema reanalyze``) on PostgreSQL.

Run: ``.venv/bin/python bench/reanalysis.py [--tests 100000] [--actuators 100]``. Seeds a scratch
PostgreSQL database (127.0.0.1:5432) with ``--tests`` stored tests whose results are marked as
made by an older method (version "1"): a fast direct bulk insert of raw signals (a few distinct
simulated 4 s, 1 kHz records, packed as the backend stores them, reused), not the upload path.
Then, each on the same tests (the staged results deleted in between):

1. the process pool with 1 worker, then 2 workers (``ema reanalyze`` in this process's API);
2. a Dask ``LocalCluster`` of 2 worker processes (``--scheduler`` on its address);
3. ``ema reanalyze --all --workers 2`` as a command, SIGKILLed when 30 % of the results are
   staged and started again: the results must be identical to the uninterrupted 2-worker run,
   with no test done twice in the end state;
4. ``ema reanalyze --all --confirm`` with a webhook subscribed to every event: no event queued.

Prints tests/s per runner (the scaling curve), the cost per 1,000,000 tests in core-hours, and the
database's share of the tasks' time. ``--keep`` leaves the database for a look.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import logging  # noqa: E402
import signal  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import uuid  # noqa: E402
from datetime import UTC, datetime, timedelta  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import psycopg  # noqa: E402
from sqlalchemy import delete, func, insert, select, text  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from actuator.identification.perturbation import run_test  # noqa: E402
from actuator.model.params import REFERENCE  # noqa: E402
from backend.reanalysis.engine import RunStats, Selection, pending_tests, run  # noqa: E402
from backend.storage import pack_signals  # noqa: E402
from db.migrate import upgrade  # noqa: E402
from db.models import PARAMS, Actuator, Reanalysis, TestRun, Webhook, WebhookDelivery  # noqa: E402
from db.session import make_engine, make_sessionmaker  # noqa: E402

PG_ADMIN = "postgresql://postgres@127.0.0.1:5432/test"
CONSTANTS = {"amplifier_gain": 1.0, "gear_ratio": 10.0, "screw_lead_m": 0.005}


def _create_db() -> str:
    name = f"ema_bench_reanalysis_{uuid.uuid4().hex[:8]}"
    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f'CREATE DATABASE "{name}"')
    return f"postgresql://postgres@127.0.0.1:5432/{name}"


def _drop_db(url: str) -> None:
    name = url.rsplit("/", 1)[1]
    with psycopg.connect(PG_ADMIN, autocommit=True) as conn:
        conn.execute(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def seed(url: str, n_tests: int, n_actuators: int, distinct: int = 32) -> float:
    """Store ``n_tests`` tests with raw signals, as analysed by version "1"; returns seconds."""
    t0 = time.perf_counter()
    blobs = []
    for k in range(distinct):
        tr = run_test(REFERENCE, seed=k)
        blobs.append(pack_signals({"u": tr.u, "i": tr.i, "w": tr.w, "x": tr.x}))
    engine = make_engine(url)
    upgrade(engine)
    with engine.begin() as conn:
        # The blobs are zlib-compressed already: PostgreSQL need not try again.
        conn.execute(text("ALTER TABLE tests ALTER COLUMN raw SET STORAGE EXTERNAL"))
        pks = conn.execute(
            insert(Actuator).returning(Actuator.id),
            [
                {"actuator_id": f"EMA-{a:05d}", "status": "unknown", "blame": [], "tags": {}, **CONSTANTS}
                for a in range(n_actuators)
            ],
        ).scalars()
        actuators = list(pks)
    start = datetime(2024, 1, 1, tzinfo=UTC)
    old = {f"p_{k}": getattr(REFERENCE, k) for k in PARAMS} | {
        f"s_{k}": 0.01 * getattr(REFERENCE, k) for k in PARAMS
    }
    chunk = 1000
    for first in range(0, n_tests, chunk):
        rows = []
        for j in range(first, min(first + chunk, n_tests)):
            blob = blobs[j % distinct]
            rows.append(
                {
                    "test_uid": str(uuid.uuid4()),
                    "actuator_pk": actuators[j % n_actuators],
                    "started_at": start + timedelta(hours=6 * (j // n_actuators)),
                    "received_at": start,
                    "uploaded_by": "bench",
                    "digest": "bench",
                    "sample_rate_hz": 1000.0,
                    "n_samples": 4000,
                    "raw": blob,
                    "raw_bytes": len(blob),
                    "accepted": True,
                    "reasons": [],
                    "fit_current": 99.0,
                    "fit_speed": 99.0,
                    "fit_overall": 99.0,
                    "diagnostics": {},
                    "analysis_version": "1",
                    **old,
                }
            )
        with engine.begin() as conn:
            conn.execute(insert(TestRun), rows)
        _progress("seeding", min(first + chunk, n_tests), n_tests)
    with engine.begin() as conn:
        conn.execute(text("ANALYZE"))
    engine.dispose()
    return time.perf_counter() - t0


def _results(url: str) -> dict[int, tuple[Any, ...]]:
    cols = [
        Reanalysis.test_pk,
        Reanalysis.accepted,
        *(getattr(Reanalysis, f"{c}_{k}") for c in "ps" for k in PARAMS),
    ]
    engine = make_engine(url)
    with engine.connect() as conn:
        out = {r[0]: tuple(r[1:]) for r in conn.execute(select(*cols))}
    engine.dispose()
    return out


def _reset(url: str) -> None:
    engine = make_engine(url)
    with engine.begin() as conn:
        conn.execute(delete(Reanalysis))
    engine.dispose()


def _ids(url: str) -> list[int]:
    engine = make_engine(url)
    with make_sessionmaker(engine)() as s:
        ids = pending_tests(s, Selection(everything=True))
    engine.dispose()
    return ids


def _report(label: str, stats: RunStats, cores: int) -> dict[str, float]:
    core_hours = cores * stats.wall_s / max(stats.tests, 1) * 1e6 / 3600.0
    print(
        f"  {label:<34}{stats.tests:>8}{stats.wall_s:>9.1f}{stats.tests_per_s:>10.1f}"
        f"{100 * stats.db_share:>9.1f} %{core_hours:>12.1f}"
    )
    return {
        "tests_per_s": stats.tests_per_s,
        "core_hours_per_million": core_hours,
        "db_share": stats.db_share,
    }


def _staged_count(url: str) -> int:
    with psycopg.connect(url, autocommit=True) as conn:
        row = conn.execute("SELECT count(*) FROM reanalyses").fetchone()
    return int(row[0]) if row else 0


def kill_and_restart(url: str, n: int, at: float = 0.3) -> tuple[int, float]:
    """``ema reanalyze --all --workers 2`` SIGKILLed (with its workers) at ``at`` of the results,
    then run again to the end. Returns (results staged when killed, seconds of the second run)."""
    cmd = [str(ROOT / ".venv/bin/ema"), "reanalyze", "--db", url, "--all", "--workers", "2"]
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    proc = subprocess.Popen(cmd, start_new_session=True, env=env, stderr=subprocess.DEVNULL)
    while _staged_count(url) < at * n:
        if proc.poll() is not None:
            raise RuntimeError("the run ended before it could be killed")
        time.sleep(0.2)
    os.killpg(proc.pid, signal.SIGKILL)  # the command and its pool: its own process group
    proc.wait()
    killed_at = _staged_count(url)
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stderr=subprocess.DEVNULL)
    return killed_at, time.perf_counter() - t0


def confirm_without_events(url: str) -> tuple[int, float]:
    """Confirm everything with a webhook on every event; returns (events queued, seconds)."""
    engine = make_engine(url)
    with make_sessionmaker(engine)() as s:
        s.add(
            Webhook(
                url="https://example.com/hook",
                events=["alarm.raised", "alarm.updated", "alarm.cleared", "actuator.status_changed"],
                secret="whsec_bench",
            )
        )
        s.commit()
    t0 = time.perf_counter()
    cmd = [str(ROOT / ".venv/bin/ema"), "reanalyze", "--db", url, "--all", "--confirm"]
    subprocess.run(cmd, check=True, env={**os.environ, "RERUN_ANALYTICS": "0"}, stderr=subprocess.DEVNULL)
    seconds = time.perf_counter() - t0
    with make_sessionmaker(engine)() as s:
        events = int(s.scalar(select(func.count()).select_from(WebhookDelivery)) or 0)
    engine.dispose()
    return events, seconds


def _progress(label: str, done: int, total: int) -> None:
    if sys.stderr.isatty():
        sys.stderr.write(f"\r{label}: {done}/{total}" + ("\n" if done >= total else ""))
        sys.stderr.flush()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tests", type=int, default=100_000, help="stored tests (default 100,000)")
    parser.add_argument("--actuators", type=int, default=100, help="actuators they belong to (default 100)")
    parser.add_argument("--keep", action="store_true", help="keep the scratch database")
    args = parser.parse_args()
    url = _create_db()
    try:
        seconds = seed(url, args.tests, args.actuators)
        where = url.rsplit("/", 1)[1]
        print(f"seeded {args.tests} tests of {args.actuators} actuators in {seconds:.0f} s ({where})")
        ids = _ids(url)
        assert len(ids) == args.tests
        print(f"\n{'runner':<36}{'tests':>8}{'wall s':>9}{'tests/s':>10}{'db share':>11}{'core-h/1M':>12}")
        figures = {}
        for workers in (1, 2):
            _reset(url)
            stats = run(url, ids, workers=workers)
            figures[f"pool {workers}"] = _report(f"process pool, {workers} worker(s)", stats, workers)
        reference = _results(url)
        _reset(url)
        from distributed import LocalCluster

        with LocalCluster(
            n_workers=2,
            threads_per_worker=1,
            processes=True,
            dashboard_address=None,
            silence_logs=logging.ERROR,
        ) as cluster:
            stats = run(url, ids, scheduler=cluster.scheduler_address)
        figures["dask 2"] = _report("Dask LocalCluster, 2 workers", stats, 2)
        same_dask = _results(url) == reference
        _reset(url)
        killed_at, rest_s = kill_and_restart(url, args.tests)
        end = _results(url)
        with psycopg.connect(url, autocommit=True) as conn:
            row = conn.execute("SELECT count(*), count(DISTINCT test_pk) FROM reanalyses").fetchone()
        assert row is not None
        print(
            f"\nSIGKILL at {100 * killed_at / args.tests:.0f} % ({killed_at} staged), restarted: finished in "
            f"{rest_s:.0f} s; {row[0]} results for {row[1]} tests (done twice: {row[0] - row[1]}); identical "
            f"to the uninterrupted run: {end == reference}; Dask's identical too: {same_dask}"
        )
        events, confirm_s = confirm_without_events(url)
        print(
            f"confirm of {args.tests} results on {args.actuators} actuators (baselines, CUSUM, alarms "
            f"recomputed): {confirm_s:.0f} s; webhook events queued: {events} (target 0)"
        )
        one, two = figures["pool 1"]["tests_per_s"], figures["pool 2"]["tests_per_s"]
        dask = figures["dask 2"]["tests_per_s"]
        print(f"scaling 1 -> 2 workers: {two / one:.2f}x; Dask 2 workers / pool 2: {dask / two:.2f}")
    finally:
        if not args.keep:
            _drop_db(url)
    return 0


if __name__ == "__main__":
    sys.exit(main())
