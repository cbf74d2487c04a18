"""The demo's history: a month of simulated tests per actuator, simulated on both cores and
uploaded while the dashboard is already up (`seed_history`).
"""

from __future__ import annotations

import multiprocessing
import signal
import sys
import threading
import uuid
from collections import deque
from concurrent.futures import Future, ProcessPoolExecutor
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import TYPE_CHECKING

__all__ = [
    "AGE_RATE_DAYS_PER_HOUR",
    "CLOCK_RATE",
    "SEED_AHEAD",
    "STORIES",
    "HistoryTest",
    "SeedingError",
    "history_body",
    "history_tests",
    "seed_history",
    "simulation_pool",
]

if TYPE_CHECKING:
    from actuator.model.params import PhysicalParams

# One story per actuator: what the fleet's trends will show. The friction of EMA-0012 grows so
# that it is just below its watch level when the demo starts and passes the alarm level a few
# minutes in, at the demo's ageing rate.
STORIES = (
    "healthy", "healthy", "friction:0.25", "healthy", "winding:0.2:0.3", "healthy",
    "friction:0.1", "healthy", "healthy", "winding:0.1:0.15", "healthy", "friction:0.3",
)  # fmt: skip
AGE_RATE_DAYS_PER_HOUR = 60.0  # live: one day of ageing a minute
# The demo's clock: service time per wall-clock time. The history is laid out on it too (a day of
# age a minute before now), so that the seeded and the live tests make one trend on one time axis
# and the time to alarm is on one clock; the backend says which (EMA_CLOCK_RATE, GET /fleet/clock).
CLOCK_RATE = AGE_RATE_DAYS_PER_HOUR * 24.0
SEED_AHEAD = 2  # tests simulated ahead of its uploads, per actuator's stream


@dataclass(frozen=True)
class HistoryTest:
    """One test of the seeded history: which actuator, its true parameters, when, its seeds."""

    actuator_id: str
    params: PhysicalParams
    started_at: datetime
    seed: int
    test_uid: str


def history_tests(days: int, seed: int, now: datetime) -> list[list[HistoryTest]]:
    """Each actuator's daily tests of the last ``days`` days, oldest first (one list per actuator)."""
    from gateway.sim.fleet import simulated_fleet

    run = uuid.uuid4().hex  # a second run of the demo (--keep) makes tests of its own
    return [
        [
            HistoryTest(
                actuator_id=cfg.actuator_id,
                params=cfg.story.params_at(float(day)),
                started_at=now - timedelta(days=days - day, hours=k * 0.5) / CLOCK_RATE,
                seed=seed * 100_000 + k * 1000 + day,
                test_uid=str(uuid.uuid5(uuid.NAMESPACE_URL, f"ema-demo:{run}:{cfg.actuator_id}:{day}")),
            )
            for day in range(days)
        ]
        for k, cfg in enumerate(simulated_fleet(len(STORIES), seed=seed, stories=STORIES))
    ]


def history_body(test: HistoryTest) -> bytes:
    """The test simulated, as the bytes of its ``ema.test/1`` upload (runs in a worker process)."""
    import orjson

    from actuator.identification.perturbation import run_test
    from actuator.identification.records import record_from_trajectory

    traj = run_test(test.params, seed=test.seed)
    record = record_from_trajectory(
        traj, 1000.0, actuator_id=test.actuator_id, started_at=test.started_at, test_uid=test.test_uid
    )
    return orjson.dumps(record)


def _quiet_worker() -> None:
    """A simulation worker leaves Ctrl-C to the demo (a terminal sends it to the whole group), and
    a kill or a closed terminal just ends it (not the demo's handlers, inherited by the fork)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGHUP, signal.SIG_DFL)


def simulation_pool(workers: int = 2) -> ProcessPoolExecutor:
    """Processes that simulate history tests, started now: forked (they start at once, with the
    demo's imports) while the demo has no threads yet, else spawned."""
    import actuator.identification.perturbation
    import actuator.identification.records  # noqa: F401

    method = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
    pool = ProcessPoolExecutor(workers, multiprocessing.get_context(method), initializer=_quiet_worker)
    pool.submit(int).result()  # start the processes (all of them, with fork) before any thread
    return pool


class SeedingError(RuntimeError):
    """The backend did not start, or refused a history upload."""


def seed_history(
    base_url: str,
    key: str,
    *,
    days: int,
    seed: int,
    pool: ProcessPoolExecutor | None = None,
    progress: bool = True,
) -> int:
    """Upload ``days`` daily tests of every demo actuator through ``POST /api/v1/tests``.

    The tests are simulated in ``pool`` (a new `simulation_pool` without one), a few ahead of
    their uploads; each actuator's tests go up in order on a connection of their own (its health
    series and detectors are order dependent), the actuators in parallel, so the backend's
    analysis workers always have work. Returns the number of tests stored.
    """
    import httpx

    now = datetime.now(UTC).replace(microsecond=0)
    streams = history_tests(days, seed, now)
    total = sum(len(s) for s in streams)
    own = pool is None
    pool = simulation_pool() if pool is None else pool
    headers = {"Authorization": f"Bearer {key}", "Content-Type": "application/json"}
    stop = threading.Event()
    failures: list[BaseException] = []
    lock = threading.Lock()
    done = 0

    def upload(tests: list[HistoryTest]) -> None:
        nonlocal done
        ahead: deque[Future[bytes]] = deque(pool.submit(history_body, t) for t in tests[:SEED_AHEAD])
        try:
            with httpx.Client(base_url=base_url, headers=headers, timeout=120) as client:
                for n in range(len(tests)):
                    body = ahead.popleft().result()
                    if n + SEED_AHEAD < len(tests):
                        ahead.append(pool.submit(history_body, tests[n + SEED_AHEAD]))
                    if stop.is_set():
                        return
                    r = client.post("/api/v1/tests", content=body)
                    if r.status_code not in (200, 201):
                        raise SeedingError(
                            f"the backend refused a history upload of {tests[n].actuator_id} "
                            f"(HTTP {r.status_code}: {r.text[:300]})"
                        )
                    with lock:
                        done += 1
                        if progress and (done % 12 == 0 or done == total):
                            _progress(done, total, days)
        except BaseException as exc:  # handed to the main thread
            if not stop.is_set():
                failures.append(exc)
            stop.set()
        finally:
            for f in ahead:
                f.cancel()

    threads = [threading.Thread(target=upload, args=(s,), daemon=True) for s in streams]
    try:
        for t in threads:
            t.start()
        for t in threads:
            while t.is_alive():  # joined with a timeout: Ctrl-C is handled meanwhile
                t.join(0.2)
    finally:
        stop.set()
        if own:
            pool.shutdown(wait=False, cancel_futures=True)
    if failures:
        exc = failures[0]
        if isinstance(exc, httpx.TransportError):
            raise SeedingError(f"the backend stopped answering during the seeding ({exc})") from exc
        raise exc
    if progress:
        print(file=sys.stderr)
    return done


def _progress(done: int, total: int, days: int) -> None:
    bar = "#" * (30 * done // total)
    print(f"\r  seeding {days} days of history: [{bar:<30}] {done}/{total} tests",
          end="", file=sys.stderr, flush=True)  # fmt: skip
