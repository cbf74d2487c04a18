"""``ema demo``: the whole product on this machine, on simulated hardware.

It starts the backend (SQLite under ``data/demo``, reads open), makes a gateway key, seeds months
of daily perturbation tests of twelve simulated actuators with different health stories through
the real upload pipeline (so the trends have a shape from the first minute), then starts the
gateway with the same twelve actuators on a virtual CAN bus, aged as far as the history, testing
every few seconds and ageing quickly so that one of them trips an alarm during the demo. It
prints the dashboard's URL and stops everything on Ctrl-C.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

__all__ = ["STORIES", "run_demo"]

# One story per actuator: what the fleet's trends will show. The friction of EMA-0012 grows so
# that it is just below its watch level when the demo starts and passes the alarm level a few
# minutes in, at the demo's ageing rate.
STORIES = (
    "healthy", "healthy", "friction:0.25", "healthy", "winding:0.2:0.3", "healthy",
    "friction:0.1", "healthy", "healthy", "winding:0.1:0.15", "healthy", "friction:0.3",
)  # fmt: skip
HISTORY_DAYS = 30
AGE_RATE_DAYS_PER_HOUR = 60.0  # live: one day of ageing a minute


@dataclass(frozen=True)
class DemoPaths:
    root: Path

    @property
    def db_url(self) -> str:
        return f"sqlite:///{(self.root / 'ema.db').resolve()}"

    @property
    def spool(self) -> Path:
        return self.root / "spool"


def _free_port(preferred: int) -> int:
    with socket.socket() as s:
        try:
            s.bind(("127.0.0.1", preferred))
            return preferred
        except OSError:
            s.bind(("127.0.0.1", 0))
            return int(s.getsockname()[1])


def _ema() -> str:
    return str(Path(sys.executable).with_name("ema"))


@contextmanager
def _process(args: list[str], env: dict[str, str], log: Path) -> Iterator[subprocess.Popen[bytes]]:
    with log.open("ab") as out:
        proc = subprocess.Popen(args, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=8)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _make_key(db_url: str) -> str:
    from backend.auth import create_key
    from db.migrate import upgrade
    from db.session import make_engine, make_sessionmaker

    engine = make_engine(db_url)
    upgrade(engine)
    with make_sessionmaker(engine)() as session:
        key = create_key(session, "gateway", "demo gateway")
        session.commit()
    engine.dispose()
    return key


def _history_record(k: int, day: int, days: int, seed: int, now: datetime) -> bytes:
    """Actuator k's test on ``day`` of the history (its story at that age), as uploaded bytes."""
    from actuator.perturbation import run_test
    from ema.record import record_from_trajectory
    from gateway.fleet import simulated_fleet

    cfg = simulated_fleet(len(STORIES), seed=seed, stories=STORIES)[k]
    params = cfg.story.params_at(float(day))
    when = now - timedelta(days=days - day, hours=k * 0.5)
    traj = run_test(params, seed=seed * 100_000 + k * 1000 + day)
    record = record_from_trajectory(traj, 1000.0, actuator_id=f"EMA-{cfg.serial_number:04d}", started_at=when)
    return json.dumps(record).encode()


def seed_history(base_url: str, key: str, *, days: int, seed: int, progress: bool = True) -> int:
    """Upload ``days`` daily tests of every demo actuator through ``POST /api/v1/tests``."""
    import httpx

    now = datetime.now(UTC).replace(microsecond=0)
    jobs = [(k, d) for d in range(days) for k in range(len(STORIES))]
    headers = {"Authorization": f"Bearer {key}", "Content-Type": "application/json"}
    done = 0
    with (
        httpx.Client(base_url=base_url, headers=headers, timeout=60) as client,
        ThreadPoolExecutor(3) as pool,
    ):

        def one(job: tuple[int, int]) -> int:
            body = _history_record(job[0], job[1], days, seed, now)
            return client.post("/api/v1/tests", content=body).status_code

        for code in pool.map(one, jobs):
            if code not in (200, 201):
                raise RuntimeError(f"the backend refused a history upload (HTTP {code})")
            done += 1
            if progress and (done % 12 == 0 or done == len(jobs)):
                bar = "#" * (30 * done // len(jobs))
                print(f"\r  seeding {days} days of history: [{bar:<30}] {done}/{len(jobs)} tests",
                      end="", file=sys.stderr, flush=True)  # fmt: skip
    if progress:
        print(file=sys.stderr)
    return done


def _build_frontend(root: Path) -> bool:
    """Build the dashboard if it is missing (npm from the registry); False if it cannot be built."""
    frontend = root / "frontend"
    if (frontend / "dist" / "index.html").exists():
        return True
    if not (frontend / "package.json").exists() or shutil.which("npm") is None:
        return False
    print("  building the dashboard (npm ci && npm run build) ...", file=sys.stderr)
    for cmd in (["npm", "ci", "--no-audit", "--no-fund"], ["npm", "run", "build"]):
        if subprocess.run(cmd, cwd=frontend, stdout=subprocess.DEVNULL).returncode != 0:
            return False
    return True


def run_demo(args: argparse.Namespace) -> int:
    """Run the demo until Ctrl-C (or ``--run-for`` seconds)."""
    root = Path(__file__).resolve().parents[1]
    paths = DemoPaths(Path(args.data_dir))
    if paths.root.exists() and not args.keep:
        shutil.rmtree(paths.root)
    paths.root.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("RERUN_ANALYTICS", "0")
    dashboard = _build_frontend(root)
    port = _free_port(args.port)
    base = f"http://127.0.0.1:{port}"
    env = {**os.environ, "EMA_DATABASE_URL": paths.db_url, "EMA_PUBLIC_READ": "1", "RERUN_ANALYTICS": "0",
           "EMA_ANALYSIS_WORKERS": "2"}  # fmt: skip
    key = _make_key(paths.db_url)
    print(f"EMA fleet health demo (data in {paths.root}, logs in {paths.root}/*.log)", file=sys.stderr)
    with _process([_ema(), "serve", "--port", str(port)], env, paths.root / "backend.log") as backend:
        from backend.server_thread import wait_until_up

        wait_until_up(base, backend, hint=f"; see {paths.root / 'backend.log'}")
        if not args.keep or not any(paths.spool.glob("*")):
            seed_history(base, key, days=args.days, seed=args.seed)
        gateway_args = [
            _ema(), "gateway", "--simulate", str(len(STORIES)), "--story", ",".join(STORIES),
            "--start-age", str(args.days), "--age-rate", str(AGE_RATE_DAYS_PER_HOUR),
            "--test-every", str(args.test_every), "--backend", base, "--spool", str(paths.spool),
            "--seed", str(args.seed),
        ]  # fmt: skip
        genv = {**env, "EMA_API_KEY": key}
        with _process(gateway_args, genv, paths.root / "gateway.log") as gateway:
            print(_banner(base, dashboard), file=sys.stderr)
            return _wait(args.run_for, backend, gateway)


def _banner(base: str, dashboard: bool) -> str:
    lines = ["", f"  dashboard:  {base}/" if dashboard else "  dashboard:  not built (npm missing)",
             f"  REST API:   {base}/docs", "  12 simulated actuators; live tests every few seconds.",
             "  EMA-0012's friction is rising fast: watch it reach an alarm in the next minutes.",
             "  Ctrl-C stops everything.", ""]  # fmt: skip
    return "\n".join(lines)


def _wait(run_for: float | None, *procs: subprocess.Popen[Any]) -> int:
    deadline = None if run_for is None else time.monotonic() + run_for
    try:
        while deadline is None or time.monotonic() < deadline:
            for p in procs:
                if p.poll() is not None:
                    print(
                        f"ema demo: a component stopped (exit {p.returncode}); see the logs", file=sys.stderr
                    )
                    return 1
            time.sleep(0.2)
    except KeyboardInterrupt:
        print("\nstopping ...", file=sys.stderr)
    return 0
