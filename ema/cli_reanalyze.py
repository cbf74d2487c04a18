"""``ema reanalyze``: re-run the analysis of stored tests with the current method.

Two steps, so that nothing in force changes until someone has looked: ``ema reanalyze --all``
stages the new results beside the old ones (resumable: run it again after a kill and it does
what is missing), ``ema reanalyze --all --confirm`` puts them in force and recomputes baselines,
detectors, status and alarms (no webhook events for history). ``--dry-run`` says what a run
would do and how long it would take.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import UTC, datetime
from typing import Any

__all__ = ["register"]


def _since(text: str) -> datetime:
    try:
        t = datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"not an ISO 8601 time: {text!r} (e.g. 2026-01-01 or 2026-01-01T00:00Z)"
        ) from None
    return t if t.tzinfo is not None else t.replace(tzinfo=UTC)


def _workers(text: str) -> int:
    n = int(text)
    if n < 0:
        raise argparse.ArgumentTypeError("must be 0 (this process) or more")
    return n


def register(sub: Any) -> None:
    """Add ``reanalyze`` to the ``ema`` parser (``sub`` from ``add_subparsers``)."""
    p = sub.add_parser(
        "reanalyze",
        help="re-analyse stored tests with the current method (staged, then --confirm)",
        description="Re-run the analysis of stored tests' raw signals with the current method. The new "
        "results are staged beside the old ones; --confirm puts them in force and recomputes baselines, "
        "CUSUM state, status and alarms without sending webhook events for history. Resumable: after a "
        "kill, run the same command again. Exit status 1 on an error.",
    )
    p.add_argument("--db", metavar="URL", help="database URL (default: as ema serve, EMA_DATABASE_URL)")
    p.add_argument(
        "--actuator", action="append", default=[], metavar="ID", help="this actuator's tests (repeatable)"
    )
    p.add_argument(
        "--since", type=_since, metavar="TIME", help="tests started at or after this time (ISO 8601)"
    )
    p.add_argument("--all", action="store_true", help="every stored test of the fleet")
    p.add_argument("--dry-run", action="store_true", help="say what would be done, change nothing")
    p.add_argument("--confirm", action="store_true", help="put the staged results in force")
    p.add_argument(
        "--workers",
        type=_workers,
        default=None,
        metavar="N",
        help="worker processes on this machine (default: one per CPU; 0: in this process)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on a Dask distributed cluster, e.g. tcp://host:8786 (its workers need the ema "
        "package and access to the database)",
    )
    p.add_argument("--batch", type=_workers, default=200, metavar="N", help="tests per task (default 200)")
    p.set_defaults(func=cmd_reanalyze)


def cmd_reanalyze(args: argparse.Namespace) -> int:
    """Stage, or confirm, re-analyses of the selected stored tests."""
    from actuator.identification.version import ANALYSIS_VERSION
    from backend.reanalysis.engine import Selection
    from ema.cli_service import _settings, _where, missing_database

    try:
        selection = Selection(tuple(args.actuator), args.since, args.all)
    except ValueError as exc:
        print(f"ema reanalyze: {exc}", file=sys.stderr)
        return 2
    settings = _settings(args)
    if why := missing_database(settings.url):
        print(f"ema reanalyze: {why}", file=sys.stderr)
        return 1
    engine = _open(settings.url)
    if engine is None:
        print(f"ema reanalyze: cannot reach the database {_where(settings.url)}", file=sys.stderr)
        return 1
    try:
        if args.confirm:
            return _confirm(engine, settings, selection, args, ANALYSIS_VERSION)
        return _stage(engine, settings.url, selection, args, ANALYSIS_VERSION)
    except RuntimeError as exc:
        print(f"ema reanalyze: {exc}", file=sys.stderr)
        return 1
    finally:
        engine.dispose()


def _open(url: str) -> Any:
    from db.migrate import upgrade
    from db.session import make_engine

    engine = make_engine(url)
    try:
        upgrade(engine)
    except Exception:
        engine.dispose()
        return None
    return engine


def _stage(engine: Any, url: str, selection: Any, args: argparse.Namespace, version: str) -> int:
    from backend.reanalysis.engine import pending_tests, run, selection_counts
    from db.session import make_sessionmaker

    with make_sessionmaker(engine)() as session:
        counts = selection_counts(session, selection, version)
        ids = pending_tests(session, selection, version)
    print(
        f"analysis version {version}: {counts['selected']} tests selected, {counts['current']} already "
        f"at it, {counts['staged']} staged, {counts['no_raw']} without raw signals or current-driven "
        "(kept as they are), "
        f"{len(ids)} to analyse on {counts['actuators']} actuators",
        file=sys.stderr,
    )
    if args.dry_run:
        if ids:
            print(f"estimate: {_estimate(engine, url, ids)}", file=sys.stderr)
        print("dry run: nothing changed", file=sys.stderr)
        return 0
    if not ids:
        print("nothing to analyse" + _confirm_hint(counts["staged"], args), file=sys.stderr)
        return 0
    bar = _bar(len(ids), "analysing")
    try:
        stats = run(
            url,
            ids,
            workers=args.workers,
            scheduler=args.scheduler,
            batch_size=args.batch or 200,
            progress=bar.update,
        )
    finally:
        bar.close()
    print(
        f"staged {stats.written} results of {stats.tests} tests in {stats.wall_s:.1f} s "
        f"({stats.tests_per_s:.1f} tests/s, {stats.runner}; database {100 * stats.db_share:.0f} % of the "
        f"tasks' time)" + _confirm_hint(stats.written + counts["staged"], args),
        file=sys.stderr,
    )
    return 0


def _confirm_hint(staged: int, args: argparse.Namespace) -> str:
    if not staged:
        return ""
    scope = " ".join([*(f"--actuator {a}" for a in args.actuator), *(["--all"] if args.all else [])])
    if args.since:
        scope += f" --since {args.since.isoformat()}"
    return f"; put them in force with: ema reanalyze {scope.strip()} --confirm"


def _estimate(engine: Any, url: str, ids: list[int]) -> str:
    """Time a few tests in this process and scale to the run (one per CPU)."""
    import os

    from backend.reanalysis.engine import analyze_batch

    sample = ids[:: max(1, len(ids) // 20)][:20]
    t0 = time.perf_counter()
    done = analyze_batch(url, sample, write=False)
    per_test = (time.perf_counter() - t0) / max(done.analysed, 1)
    cpus = os.cpu_count() or 1
    return (
        f"{1e3 * per_test:.1f} ms per test on one core: ~{len(ids) * per_test / cpus / 60:.1f} min with "
        f"{cpus} workers, {len(ids) * per_test / 3600:.2f} core-hours"
    )


def _confirm(engine: Any, settings: Any, selection: Any, args: argparse.Namespace, version: str) -> int:
    from sqlalchemy import func, select

    from backend.reanalysis.confirm import confirm
    from db.models import Actuator, Reanalysis, TestRun
    from db.session import make_sessionmaker

    sessions = make_sessionmaker(engine)
    with sessions() as session:
        staged = session.scalar(
            select(func.count())
            .select_from(Reanalysis)
            .join(TestRun, TestRun.id == Reanalysis.test_pk)
            .join(Actuator, Actuator.id == TestRun.actuator_pk)
            .where(*selection.where(), Reanalysis.analysis_version == version, Reanalysis.state == "staged")
        )
    if args.dry_run:
        print(f"dry run: {staged} staged results of version {version} would be put in force", file=sys.stderr)
        return 0
    bar = _bar(staged or 0, "confirming")
    try:
        stats = confirm(sessions, settings, selection, version=version, progress=bar.update)
    finally:
        bar.close()
    print(
        f"confirmed {stats.tests} results of version {version} on {stats.actuators} actuators; baselines, "
        "detectors, status and alarms recomputed (no webhook events for history)",
        file=sys.stderr,
    )
    return 0


def _bar(total: int, label: str) -> Any:
    from tqdm import tqdm

    # On a terminal: a bar with the rate and the ETA; in a log: nothing until the summary.
    return tqdm(total=total, desc=label, unit="test", file=sys.stderr, disable=None, smoothing=0.1)
