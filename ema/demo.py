"""``ema demo``: the whole product on this machine, on simulated hardware.

It starts the backend (SQLite under ``data/demo``, reads open) and, as soon as it answers, prints
the dashboard's URL; then it seeds a month of daily perturbation tests of twelve simulated
actuators with different health stories through the real upload pipeline (so the trends have a
shape from the first minute; the fleet page shows the progress), simulating on both cores and
uploading one stream per actuator, in order. Then it starts the gateway with the same twelve
actuators on a virtual CAN bus, aged as far as the history, testing every few seconds and ageing
quickly so that one of them trips an alarm during the demo. The gateway also closes the 1 kHz
position loop (PIP with the FDIA observer bank) on three of them, one with a recurring
speed-sensor loss, and serves the live Rerun view of those loops. The demo prints the dashboard's
URL again, carrying the viewer's (for the actuator pages' "live view" link), and the Rerun
viewer's URL, and stops everything on Ctrl-C.
"""

from __future__ import annotations

import argparse
import importlib
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

from ema.demo_history import (
    AGE_RATE_DAYS_PER_HOUR,
    CLOCK_RATE,
    STORIES,
    SeedingError,
    seed_history,
    simulation_pool,
)

__all__ = [
    "HISTORY_DAYS",
    "LOOP_ACTUATORS",
    "SENSOR_FAULT",
    "STOP_WAIT_S",
    "VIEWER_WAIT_S",
    "DemoPaths",
    "dashboard_url",
    "maintainer_key_command",
    "run_demo",
]

HISTORY_DAYS = 30
# The live closed loops: two healthy actuators, one of them with a faulty sensor and the other
# for comparison, and EMA-0012, whose loop re-designs itself from the estimates as its friction
# rises. Each loop hands its actuator over for the perturbation tests and engages again after.
LOOP_ACTUATORS = ("EMA-0001", "EMA-0002", "EMA-0012")
# EMA-0001's speed sensor reads zero for 4 s every 30 s, first 20 s after the gateway starts: the
# observer bank flags it and the loop runs on the reconstructed speed (the paper's Fig. 8), live.
SENSOR_FAULT = "node=EMA-0001,sensor=velocity,kind=loss,start=20,end=24,every=30"
VIEWER_WAIT_S = 60.0  # the Rerun server takes a few seconds to start
STOP_WAIT_S = 6.0  # Ctrl-C: what the components get to stop before they are killed
_VIEWER_LINE = re.compile(r"Rerun viewer: (http\S+)")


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


def _start(args: list[str], env: dict[str, str], log: Path) -> subprocess.Popen[bytes]:
    """A component in a session of its own (a terminal's Ctrl-C reaches the demo only)."""
    with log.open("ab") as out:
        return subprocess.Popen(args, env=env, stdout=out, stderr=subprocess.STDOUT, start_new_session=True)


def _stop(
    procs: list[subprocess.Popen[bytes]], timeout: float = STOP_WAIT_S, head_start: float = 1.0
) -> None:
    """Stop the components, the last started first: SIGTERM (both stop cleanly on it, and they
    ignore SIGINT when the demo was started in the background) to the gateway, then, once it has
    ended or after ``head_start`` seconds (it lets go of the backend first), to the backend, so
    that they wind down in parallel; a kill for one still running after ``timeout``; then end
    whatever they left behind in their process groups (a Rerun server)."""
    deadline = time.monotonic() + timeout
    for p in reversed(procs):
        if p.poll() is None:
            p.terminate()
        try:
            p.wait(timeout=max(0.0, min(head_start, deadline - time.monotonic())))
        except subprocess.TimeoutExpired:
            pass
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
    for p in procs:
        _end_group(p.pid)


def _end_group(pgid: int) -> None:
    """End the processes left in a component's process group (its pid: it led a new session)."""
    for sig in (signal.SIGTERM, signal.SIGKILL):
        try:
            os.killpg(pgid, sig)
        except (ProcessLookupError, PermissionError):
            return
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            try:
                os.killpg(pgid, 0)
            except (ProcessLookupError, PermissionError):
                return
            time.sleep(0.05)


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
    t0 = time.monotonic()
    root = Path(__file__).resolve().parents[1]
    paths = DemoPaths(Path(args.data_dir))
    if paths.root.exists() and not args.keep:
        shutil.rmtree(paths.root)
    # --keep continues a history already there; a new data folder gets one
    seeding = not (paths.root / "ema.db").exists()
    paths.root.mkdir(parents=True, exist_ok=True)
    os.environ.setdefault("RERUN_ANALYTICS", "0")
    dashboard = _build_frontend(root)
    port = _free_port(args.port)
    base = f"http://127.0.0.1:{port}"
    total = args.days * len(STORIES)
    env = {**os.environ, "EMA_DATABASE_URL": paths.db_url, "EMA_PUBLIC_READ": "1", "RERUN_ANALYTICS": "0",
           "EMA_ANALYSIS_WORKERS": "2", "EMA_CLOCK_RATE": f"{CLOCK_RATE:g}"}  # fmt: skip
    backend_env = {**env, "EMA_SEEDING_TOTAL": str(total)} if seeding else env
    print(f"EMA fleet health demo (data in {paths.root}, logs in {paths.root}/*.log)", file=sys.stderr)
    procs: list[subprocess.Popen[bytes]] = []
    pool: ProcessPoolExecutor | None = None
    # the components run in sessions of their own: a kill or a closed terminal must stop them too
    previous = _handle({signal.SIGTERM: _interrupt, signal.SIGHUP: _interrupt})
    try:
        # The backend first (it creates and migrates the database); while it starts, the
        # simulation workers start (forked before any thread) and the demo's imports load.
        backend = _start([_ema(), "serve", "--port", str(port)], backend_env, paths.root / "backend.log")
        procs.append(backend)
        if seeding:
            pool = simulation_pool()
        for module in ("backend.auth", "db.migrate"):  # for the key, loaded while the backend starts
            importlib.import_module(module)
        _wait_until_up(base, backend)
        print(_first_banner(base, dashboard, paths, args.days if seeding else 0, time.monotonic() - t0),
              file=sys.stderr)  # fmt: skip
        key = _make_key(paths.db_url)
        if seeding:
            assert pool is not None
            t_seed = time.monotonic()
            n = seed_history(base, key, days=args.days, seed=args.seed, pool=pool)
            pool.shutdown()
            pool = None
            print(f"  history seeded: {n} tests in {time.monotonic() - t_seed:.0f} s", file=sys.stderr)
        gateway_args = [
            _ema(), "gateway", "--simulate", str(len(STORIES)), "--story", ",".join(STORIES),
            "--start-age", str(args.days), "--age-rate", str(AGE_RATE_DAYS_PER_HOUR),
            "--test-every", str(args.test_every), "--backend", base, "--spool", str(paths.spool),
            "--seed", str(args.seed), "--closed-loop", ",".join(LOOP_ACTUATORS),
            "--sensor-fault", SENSOR_FAULT,
        ]  # fmt: skip
        genv = {**env, "EMA_API_KEY": key}
        log = paths.root / "gateway.log"
        gateway, viewer = _start_gateway(gateway_args, genv, log, procs)
        print(_banner(base, dashboard, viewer, log, args.test_every), file=sys.stderr)
        return _wait(args.run_for, backend, gateway)
    except KeyboardInterrupt:
        print("\nstopping ...", file=sys.stderr)
        return 0
    except SeedingError as exc:
        print(f"\nema demo: {exc}; see {paths.root / 'backend.log'}", file=sys.stderr)
        return 1
    finally:
        # a second Ctrl-C must not cut the stop short (it takes STOP_WAIT_S at most)
        ignored = _handle({sig: signal.SIG_IGN for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)})
        previous = ignored | previous  # the handlers from before the demo win
        try:
            if pool is not None:
                pool.shutdown(wait=False, cancel_futures=True)
            _stop(procs)
        finally:
            _handle(previous)


def _wait_until_up(base: str, backend: subprocess.Popen[bytes], timeout: float = 180.0) -> None:
    """Wait until the backend answers ``GET /healthz`` (not `backend.server_thread.wait_until_up`:
    importing it would load the whole web application here too, while the backend starts)."""
    import httpx

    deadline = time.monotonic() + timeout
    # one client for all the tries: a new one each time (httpx.get) costs ~40 ms of CPU (its TLS
    # context), which at 10 tries a second takes the core the starting backend needs
    with httpx.Client(base_url=base, timeout=1.0) as client:
        while True:
            if backend.poll() is not None:
                raise SeedingError(f"the backend stopped at start (exit {backend.returncode})")
            try:
                if client.get("/healthz").status_code == 200:
                    return
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                raise SeedingError(f"the backend did not answer within {timeout:.0f} s")
            time.sleep(0.1)


def maintainer_key_command(db_url: str) -> str:
    """The command that makes a maintainer key on the demo's database (acknowledging needs one)."""
    ema = _ema()
    try:
        shown = os.path.relpath(ema)
    except ValueError:  # another drive
        shown = ema
    shown = shown if not shown.startswith("..") else ema
    return shlex.join([shown, "keys", "create", "--role", "maintainer", "--db", db_url])


def _first_banner(base: str, dashboard: bool, paths: DemoPaths, days: int, elapsed: float) -> str:
    n = days * len(STORIES)
    lines = ["", f"  dashboard:    {base}/" if dashboard else "  dashboard:    not built (npm missing)",
             f"  REST API:     {base}/docs",
             "  acknowledging alarms and re-baselining need a maintainer key; make one with",
             f"    {maintainer_key_command(paths.db_url)}",
             f"  (the backend answered in {elapsed:.0f} s)"]  # fmt: skip
    if n:
        lines += [f"  Seeding {days} days of history ({n} tests; the fleet page shows the progress);",
                  "  then the gateway starts the live tests and the Rerun view.", ""]  # fmt: skip
    return "\n".join(lines)


def _interrupt(signum: int, frame: Any) -> None:
    raise KeyboardInterrupt


def _handle(handlers: dict[signal.Signals, Any]) -> dict[signal.Signals, Any]:
    """Install signal handlers; returns those they replace (none off the main thread)."""
    previous: dict[signal.Signals, Any] = {}
    for sig, handler in handlers.items():
        try:
            old = signal.signal(sig, handler)
        except ValueError:  # not the main thread: the caller handles its signals
            return previous
        if old is not None:
            previous.setdefault(sig, old)
    return previous


def _start_gateway(
    args: list[str], env: dict[str, str], log: Path, procs: list[subprocess.Popen[bytes]]
) -> tuple[subprocess.Popen[bytes], str | None]:
    """The gateway with its live Rerun view (added to ``procs``), and the viewer's URL from its log
    (None if it gives none within `VIEWER_WAIT_S`). A gateway that stops before (no Rerun view
    could be made) is started again without one: the demo goes on without the live view."""
    offset = log.stat().st_size if log.exists() else 0  # --keep appends to an earlier run's log
    gateway = _start([*args, "--rerun", "serve"], env, log)
    procs.append(gateway)
    viewer = _viewer_url(log, offset, gateway, VIEWER_WAIT_S)
    if viewer is None:
        if gateway.poll() is not None:
            why = "the gateway could not start it and runs on without"
            _end_group(gateway.pid)
            procs.remove(gateway)
            gateway = _start(args, env, log)
            procs.append(gateway)
        else:
            why = f"the gateway gave no viewer URL within {VIEWER_WAIT_S:g} s"
        print(f"ema demo: the live Rerun view is unavailable ({why}); see {log}", file=sys.stderr)
    return gateway, viewer


def _viewer_url(log: Path, offset: int, gateway: subprocess.Popen[bytes], timeout: float) -> str | None:
    """The ``Rerun viewer: URL`` the gateway logs after ``offset``; None if it stops or ``timeout``
    passes first."""
    deadline = time.monotonic() + timeout
    text = ""
    while True:
        ended = gateway.poll() is not None  # before the last read: its last words are in the file
        with log.open("rb") as f:
            f.seek(offset)
            chunk = f.read()
        offset += len(chunk)
        text = text[text.rfind("\n") + 1 :] + chunk.decode(errors="replace")
        if m := _VIEWER_LINE.search(text):
            return m.group(1)
        if ended or time.monotonic() >= deadline:
            return None
        time.sleep(0.2)


def dashboard_url(base: str, viewer: str | None) -> str:
    """The dashboard's address, carrying the Rerun viewer's (``?rerun=``) for the "live view" link."""
    return f"{base}/" if viewer is None else f"{base}/?rerun={quote(viewer, safe='')}"


def _banner(base: str, dashboard: bool, viewer: str | None, log: Path, test_every: float) -> str:
    loops = ", ".join(LOOP_ACTUATORS)
    lines = ["", f"  dashboard:    {dashboard_url(base, viewer)}" if dashboard
             else "  dashboard:    not built (npm missing)",
             f"  Rerun viewer: {viewer}" if viewer else f"  Rerun viewer: unavailable (see {log})",
             f"  REST API:     {base}/docs",
             f"  12 simulated actuators, each tested every {test_every:g} s (four at a time).",
             "  EMA-0012's friction is rising fast: watch it reach an alarm in the next minutes.",
             f"  Live 1 kHz position loops on {loops} (handed over for their tests);",
             "  EMA-0001's speed sensor fails for 4 s every 30 s: watch FDIA flag it and the loop ride",
             "  it out on the reconstructed speed.",
             "  Ctrl-C stops everything.", ""]  # fmt: skip
    return "\n".join(lines)


def _wait(run_for: float | None, *procs: subprocess.Popen[Any]) -> int:
    deadline = None if run_for is None else time.monotonic() + run_for
    while deadline is None or time.monotonic() < deadline:
        for p in procs:
            if p.poll() is not None:
                print(f"ema demo: a component stopped (exit {p.returncode}); see the logs", file=sys.stderr)
                return 1
        time.sleep(0.2)
    return 0
