"""The re-analysis engine: select the tests that are behind, analyse them in batches, stage results.

A task is one batch of test ids. It reads the batch's raw signals with one query, analyses each
record with the current method and writes every result with one ``INSERT .. ON CONFLICT DO
NOTHING`` into ``reanalyses`` (state ``staged``): the test rows keep their old results until
``ema reanalyze --confirm``. One row per test and version, so a run killed at any point and
started again computes only what is missing, and a batch done twice (its worker died after the
commit) stores nothing twice.

The same task runs in this process (``workers=0``), in a process pool (the default: nothing to
install), or on a Dask distributed cluster (``scheduler="tcp://host:8786"``), whose workers
connect to the database themselves: only test ids go out, only counts come back.
"""

from __future__ import annotations

import multiprocessing
import os
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import Future, ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from sqlalchemy import Engine, and_, exists, func, insert, select
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.orm import Session

from actuator.identification.analysis import AnalysisResult, analyze
from actuator.identification.version import ANALYSIS_VERSION, analysis_settings
from backend.storage import json_safe, unpack_signals
from db.models import PARAMS, Actuator, Reanalysis, TestRun
from db.session import make_engine

__all__ = [
    "BatchStats",
    "RunStats",
    "Selection",
    "analyze_batch",
    "batches",
    "pending_tests",
    "run",
    "selection_counts",
]

BATCH = 200
"""Tests per task: large enough that a query and an insert per batch cost little, small enough
that a killed run loses little and the progress bar moves."""


@dataclass(frozen=True)
class Selection:
    """Which stored tests to re-analyse: some actuators, tests since a time, or all of them."""

    actuator_ids: tuple[str, ...] = ()
    since: datetime | None = None
    everything: bool = False

    def __post_init__(self) -> None:
        if not (self.actuator_ids or self.since or self.everything):
            raise ValueError("say which tests: --actuator ID, --since TIME or --all")

    def where(self) -> list[Any]:
        """The conditions on ``tests`` (joined with ``actuators``)."""
        out: list[Any] = []
        if self.actuator_ids:
            out.append(Actuator.actuator_id.in_(self.actuator_ids))
        if self.since is not None:
            out.append(TestRun.started_at >= self.since)
        return out


def _has_raw() -> Any:
    # Re-analysis runs the six-parameter method on u, i, w: a current-driven test (no u) keeps
    # its mechanical analysis, and is counted with the tests it cannot re-analyse.
    return and_(TestRun.raw_purged_at.is_(None), TestRun.raw_bytes > 0, TestRun.input == "voltage")


def _staged(version: str) -> Any:
    return exists().where(Reanalysis.test_pk == TestRun.id, Reanalysis.analysis_version == version)


def pending_tests(session: Session, selection: Selection, version: str = ANALYSIS_VERSION) -> list[int]:
    """Ids of the selected tests still to analyse with ``version``, in id order.

    A test is pending when its raw signals are stored, its result is of another version and no
    result of ``version`` is staged for it.
    """
    q = (
        select(TestRun.id)
        .join(Actuator, Actuator.id == TestRun.actuator_pk)
        .where(*selection.where(), _has_raw(), TestRun.analysis_version != version, ~_staged(version))
        .order_by(TestRun.id)
    )
    return list(session.scalars(q))


def selection_counts(
    session: Session, selection: Selection, version: str = ANALYSIS_VERSION
) -> dict[str, int]:
    """For a dry run: the selected tests by what re-analysis would do with them."""
    base = select(func.count()).select_from(TestRun).join(Actuator, Actuator.id == TestRun.actuator_pk)
    base = base.where(*selection.where())
    current = TestRun.analysis_version == version
    return {
        "selected": session.scalar(base) or 0,
        "current": session.scalar(base.where(current)) or 0,
        "staged": session.scalar(base.where(~current, _staged(version))) or 0,
        "no_raw": session.scalar(base.where(~current, ~_has_raw())) or 0,
        "pending": session.scalar(base.where(~current, _has_raw(), ~_staged(version))) or 0,
        "actuators": session.scalar(
            select(func.count(func.distinct(TestRun.actuator_pk)))
            .select_from(TestRun)
            .join(Actuator, Actuator.id == TestRun.actuator_pk)
            .where(*selection.where(), ~current, _has_raw())
        )
        or 0,
    }


def batches(ids: Sequence[int], size: int = BATCH) -> list[list[int]]:
    """``ids`` cut into lists of at most ``size``."""
    return [list(ids[k : k + size]) for k in range(0, len(ids), size)]


# --- the task ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class BatchStats:
    """What one task did: tests analysed, results written (0 for a repeated batch), seconds."""

    analysed: int
    written: int
    db_s: float
    analysis_s: float


_ENGINES: dict[tuple[int, str], Engine] = {}


def _engine(url: str) -> Engine:
    """One engine per process and database (a worker process runs many tasks)."""
    key = (os.getpid(), url)
    if key not in _ENGINES:
        _ENGINES[key] = make_engine(url)
    return _ENGINES[key]


def analyze_batch(
    url: str, test_ids: Sequence[int], version: str = ANALYSIS_VERSION, *, write: bool = True
) -> BatchStats:
    """Re-analyse the stored tests ``test_ids`` and stage their results (the task of every runner).

    Parameters
    ----------
    url : str
        Database URL; the task connects itself (it runs in a worker process or on a cluster).
    test_ids : sequence of int
        Rows of ``tests``; ones without raw signals are skipped.
    version : str
        The version the results are staged as: the running code's `ANALYSIS_VERSION`.
    write : bool
        False: analyse only (a dry run's timing).
    """
    if version != ANALYSIS_VERSION:
        raise ValueError(f"this worker runs analysis version {ANALYSIS_VERSION}, not {version}: update it")
    engine = _engine(url)
    t0 = time.perf_counter()
    cols = (
        TestRun.id,
        TestRun.raw,
        TestRun.sample_rate_hz,
        TestRun.analysis_settings,
        Actuator.amplifier_gain,
        Actuator.known,
    )
    with engine.connect() as conn:
        rows = conn.execute(
            select(*cols)
            .join(Actuator, Actuator.id == TestRun.actuator_pk)
            .where(TestRun.id.in_(list(test_ids)), _has_raw())
        ).all()
    t1 = time.perf_counter()
    settings = analysis_settings()
    values = [_result_row(r, settings, version) for r in rows]
    t2 = time.perf_counter()
    written = _insert(engine, values) if values and write else 0
    t3 = time.perf_counter()
    return BatchStats(len(values), written, (t1 - t0) + (t3 - t2), t2 - t1)


def _result_row(row: Any, settings: dict[str, Any], version: str) -> dict[str, Any]:
    """The ``reanalyses`` row of one stored test, analysed from its raw signals."""
    test_id, blob, rate, stored_settings, gain, actuator_known = row
    signals = unpack_signals(blob)
    inputs = dict((stored_settings or {}).get("record") or {})
    known = inputs.get("known") or actuator_known
    limits = inputs.get("limits") or {}
    try:
        res = analyze(
            signals["u"],
            signals["i"],
            signals["w"],
            rate,
            amplifier_gain=float(gain),
            known=known,
            supply_v=limits.get("supply_v"),
            current_limit_a=limits.get("current_limit_a"),
        )
    except ValueError as exc:  # numpy's LinAlgError too: one test the method cannot compute
        # is refused with the reason, as an upload is; it must not stop the run over the others
        res = AnalysisResult(
            accepted=False,
            reasons=[f"the record cannot be analysed: {exc}"],
        )
    fits = json_safe(res.fit_percent)
    out: dict[str, Any] = {
        "test_pk": test_id,
        "analysis_version": version,
        "settings": {**settings, "record": inputs or {"known": known}},
        "state": "staged",
        "created_at": datetime.now().astimezone(),
        "accepted": bool(res.accepted),
        "reasons": list(res.reasons),
        "fit_current": fits.get("current"),
        "fit_speed": fits.get("speed"),
        "fit_overall": fits.get("overall"),
        "diagnostics": json_safe(res.diagnostics),
    }
    for k in PARAMS:
        out[f"p_{k}"] = float(res.parameters[k]) if res.accepted else None
        out[f"s_{k}"] = float(res.std[k]) if res.accepted else None
    return out


def _insert(engine: Engine, values: list[dict[str, Any]]) -> int:
    """One statement for the batch; a result already staged (a repeated batch) is left alone."""
    if engine.dialect.name == "postgresql":
        stmt: Any = postgresql.insert(Reanalysis).on_conflict_do_nothing(
            constraint="uq_reanalyses_test_version"
        )
    elif engine.dialect.name == "sqlite":
        stmt = sqlite.insert(Reanalysis).on_conflict_do_nothing(
            index_elements=["test_pk", "analysis_version"]
        )
    else:  # pragma: no cover - the product runs on these two
        stmt = insert(Reanalysis)
    # RETURNING counts the rows really written (an executemany's rowcount is not reliable).
    with engine.begin() as conn:
        return len(conn.execute(stmt.returning(Reanalysis.id), values).all())


# --- the runners ------------------------------------------------------------------------------


@dataclass
class RunStats:
    """A run's totals: tests, results written, wall time, and the database's share of task time."""

    tests: int = 0
    written: int = 0
    batches: int = 0
    wall_s: float = 0.0
    db_s: float = 0.0
    analysis_s: float = 0.0
    runner: str = ""
    workers: int = 0
    errors: list[str] = field(default_factory=list)

    @property
    def tests_per_s(self) -> float:
        return self.tests / self.wall_s if self.wall_s > 0 else 0.0

    @property
    def db_share(self) -> float:
        """Fraction of the tasks' time spent reading and writing the database."""
        busy = self.db_s + self.analysis_s
        return self.db_s / busy if busy > 0 else 0.0


Progress = Callable[[int], None]


def run(
    url: str,
    ids: Sequence[int],
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    batch_size: int = BATCH,
    progress: Progress | None = None,
) -> RunStats:
    """Re-analyse the tests ``ids`` and stage their results; returns the totals.

    Parameters
    ----------
    url : str
        Database URL (every worker connects to it).
    ids : sequence of int
        Test rows (`pending_tests`).
    workers : int, optional
        Processes of the local pool (default: the CPU count); 0 runs in this process.
    scheduler : str, optional
        Address of a Dask distributed scheduler (``tcp://host:8786``): the tasks run on its
        workers instead, each connecting to ``url``.
    batch_size : int
        Tests per task.
    progress : callable, optional
        Called with the number of tests of every finished task.
    """
    parts = batches(ids, batch_size)
    stats = RunStats(batches=len(parts))
    t0 = time.perf_counter()
    if scheduler:
        stats.runner = f"dask {scheduler}"
        outcomes = _on_dask(scheduler, url, parts, stats)
    elif workers == 0:
        stats.runner, stats.workers = "this process", 1
        outcomes = (analyze_batch(url, p) for p in parts)
    else:
        n = workers or os.cpu_count() or 1
        stats.runner, stats.workers = f"process pool of {n}", n
        outcomes = _on_pool(n, url, parts)
    for done in outcomes:
        stats.tests += done.analysed
        stats.written += done.written
        stats.db_s += done.db_s
        stats.analysis_s += done.analysis_s
        if progress is not None:
            progress(done.analysed)
    stats.wall_s = time.perf_counter() - t0
    return stats


def _on_pool(n: int, url: str, parts: list[list[int]]) -> Iterator[BatchStats]:
    # spawn: a fresh interpreter per worker, nothing inherited from the caller's connections.
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(n, mp_context=ctx) as pool:
        futures: list[Future[BatchStats]] = [pool.submit(analyze_batch, url, p) for p in parts]
        try:
            for f in as_completed(futures):
                yield f.result()
        finally:
            for f in futures:
                f.cancel()


def _on_dask(address: str, url: str, parts: list[list[int]], stats: RunStats) -> Iterable[BatchStats]:
    from distributed import Client
    from distributed import as_completed as dask_completed

    try:
        client = Client(address, timeout="10s")  # type: ignore[no-untyped-call]
    except OSError as exc:
        raise RuntimeError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
    with client:
        stats.workers = sum(w.get("nthreads", 1) for w in client.scheduler_info()["workers"].values())
        futures = client.map(analyze_batch, [url] * len(parts), parts, pure=False)
        for f in dask_completed(futures):  # type: ignore[no-untyped-call]
            yield f.result()
