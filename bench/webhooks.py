"""Webhook delivery under failure, and upload throughput with webhooks registered.

Run: ``.venv/bin/python bench/webhooks.py [--events 1000] [--down-s 60] [--uploads 160]
[--rounds 3]``. SQLite.

1. ``--events`` alarm events to 4 receivers on loopback, one of them answering 503 for the first
   ``--down-s`` seconds; the backend (``ema serve``, its own delivery worker) is SIGKILLed while
   delivering and started again. The events are written into the outbox by the bench itself, with
   the function the alarm code calls (``backend.webhooks.emit``), over 50 actuators: simulated
   alarms rather than 1,000 uploads, so that the figure is the delivery's. Every received body is
   verified with ``standardwebhooks``. Printed: delivered, lost and duplicate deliveries per
   receiver (a duplicate is a second 2xx delivery of one webhook-id), order violations per actuator.
2. Upload throughput (8 clients, 4 s 1 kHz records, one in four refused so that events flow)
   without webhooks, then with 4 webhooks for every event type, one receiver taking 2 s to answer.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
import uuid
from collections import defaultdict
from concurrent.futures import ThreadPoolExecutor
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

import httpx
import psutil

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import itertools

from sqlalchemy import func, select
from standardwebhooks import Webhook as Verifier

from actuator.identification.perturbation import run_test
from actuator.identification.records import record_from_trajectory
from actuator.model.params import REFERENCE
from backend.auth import create_key
from backend.server_thread import wait_until_up
from backend.webhooks import EVENT_TYPES, emit
from db.migrate import upgrade
from db.models import Webhook, WebhookDelivery
from db.session import make_engine, make_sessionmaker

SECRET = "whsec_" + "MfKQ9r8GKYqrTwjUPD8ILPZIo2LaLaSw"


class Receiver:
    """A threaded HTTP receiver; down (503) until ``up_at``, optionally slow."""

    def __init__(self, name: str, up_at: float = 0.0, delay_s: float = 0.0) -> None:
        self.name, self.up_at, self.delay_s = name, up_at, delay_s
        self.ok: list[tuple[str, dict[str, Any]]] = []
        self.refused = 0
        self.bad_signatures = 0
        self.lock = threading.Lock()
        rec = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers.get("content-length") or 0))
                if rec.delay_s:
                    time.sleep(rec.delay_s)
                if time.monotonic() < rec.up_at:
                    with rec.lock:
                        rec.refused += 1
                    self.send_response(503)
                else:
                    headers = {k.lower(): v for k, v in self.headers.items()}
                    try:
                        data = Verifier(SECRET).verify(body, headers)
                    except Exception:
                        with rec.lock:
                            rec.bad_signatures += 1
                        self.send_response(400)
                    else:
                        with rec.lock:
                            rec.ok.append((headers["webhook-id"], data))
                        self.send_response(204)
                self.send_header("content-length", "0")
                self.end_headers()

            def log_message(self, *args: Any) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/{name}"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()


class Backend:
    """``ema serve`` in its own process, which can be killed and started again on its port."""

    def __init__(self, db_url: str, data_dir: Path, **env: str) -> None:
        with socket.socket() as sock:
            sock.bind(("127.0.0.1", 0))
            self.port = sock.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        self.env = {
            **os.environ,
            "EMA_DATABASE_URL": db_url,
            "EMA_DATA_DIR": str(data_dir),
            "EMA_ANALYSIS_WORKERS": "2",
            "EMA_WEBHOOK_ALLOW_PRIVATE": "1",
            **env,
        }
        self.proc: subprocess.Popen[bytes] | None = None

    def start(self) -> None:
        ema = Path(sys.executable).with_name("ema")
        cmd = [str(ema), "serve", "--port", str(self.port), "--log-level", "error"]
        self.proc = subprocess.Popen(cmd, env=self.env)
        wait_until_up(self.url, self.proc)

    def kill(self) -> None:
        assert self.proc is not None
        self.proc.send_signal(signal.SIGKILL)
        self.proc.wait()

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=30)


def delivery_run(n_events: int, down_s: float, tmp: Path) -> None:
    db_url = f"sqlite:///{tmp / 'delivery.db'}"
    engine = make_engine(db_url)
    upgrade(engine)
    sessions = make_sessionmaker(engine)
    receivers = [Receiver(f"r{k}") for k in range(4)]
    with sessions() as session:
        for r in receivers:
            session.add(Webhook(url=r.url, events=["alarm.raised"], secret=SECRET, created_by="bench"))
        session.commit()
    # Analysis in threads: a SIGKILLed server would leave worker processes behind.
    backend = Backend(db_url, tmp, EMA_WEBHOOK_TIMEOUT_S="2", EMA_ANALYSIS_WORKERS="0")
    backend.start()
    t0 = time.monotonic()
    receivers[3].up_at = t0 + down_s  # down from the first event on
    order: dict[str, list[str]] = defaultdict(list)
    for start in range(0, n_events, 50):
        with sessions() as session:
            for k in range(start, min(start + 50, n_events)):
                lane = f"EMA-{k % 50:04d}"
                data = {"alarm_id": k, "actuator_id": lane, "cause": "friction", "severity": "alarm"}
                rows = emit(session, "alarm.raised", data, lane)
                order[lane].append(rows[0].msg_id)
            session.commit()
    emitted = time.monotonic() - t0
    time.sleep(3.0)
    delivered_before_kill = sum(len(r.ok) for r in receivers)
    backend.kill()
    time.sleep(1.0)
    backend.start()
    print(
        f"  {n_events} events queued in {emitted:.1f} s; backend SIGKILLed after {emitted + 3:.1f} s with "
        f"{delivered_before_kill} of {4 * n_events} deliveries made, restarted"
    )
    deadline = time.monotonic() + down_s + 300
    while time.monotonic() < deadline:
        with sessions() as session:
            pending = session.scalar(
                select(func.count()).select_from(WebhookDelivery).where(WebhookDelivery.state == "pending")
            )
        if not pending:
            break
        time.sleep(1.0)
    elapsed = time.monotonic() - t0
    backend.stop()
    with sessions() as session:
        failed = session.scalar(
            select(func.count()).select_from(WebhookDelivery).where(WebhookDelivery.state == "failed")
        )
    engine.dispose()
    print(f"  all settled after {elapsed:.0f} s (pending left: {pending}, marked failed: {failed})")
    for r in receivers:
        ids = [i for i, _ in r.ok]
        distinct = set(ids)
        lost = n_events - len(distinct & {m for lane in order.values() for m in lane})
        first: dict[str, int] = {}
        for pos, i in enumerate(ids):
            first.setdefault(i, pos)
        violations = sum(
            1
            for lane in order.values()
            for a, b in itertools.pairwise(lane)
            if a in first and b in first and first[a] > first[b]
        )
        note = f", down for the first {down_s:g} s ({r.refused} tries answered 503)" if r.refused else ""
        print(
            f"  {r.name}: delivered {len(distinct)}, lost {lost}, duplicates {len(ids) - len(distinct)} "
            f"(same webhook-id), order violations {violations}, bad signatures {r.bad_signatures}{note}"
        )
        r.close()


def bodies(n: int, actuators: int) -> list[bytes]:
    base = [run_test(REFERENCE, seed=s) for s in range(min(n, 24))]
    out = []
    for k in range(n):
        rec = record_from_trajectory(base[k % len(base)], 1000.0, actuator_id=f"EMA-T{k % actuators:03d}")
        rec["test_uid"] = str(uuid.uuid4())
        rec["started_at"] = f"2026-{1 + k // 28 % 12:02d}-{1 + k % 28:02d}T{k % 24:02d}:00:00Z"
        if k % 4 == 3:
            rec["signals"]["w"] = [0.0] * len(rec["signals"]["w"])  # refused: a test.refused event
        out.append(json.dumps(rec).encode())
    return out


def throughput_run(
    payload: list[bytes], with_hooks: bool, tmp: Path, clients: int = 8, run: int = 0
) -> tuple[float, int, float]:
    """(tests/s, deliveries queued, CPU seconds of the server's main process while uploading)."""
    db_url = f"sqlite:///{tmp / (('hooks' if with_hooks else 'plain') + f'{run}.db')}"
    engine = make_engine(db_url)
    upgrade(engine)
    sessions = make_sessionmaker(engine)
    receivers = []
    with sessions() as session:
        key = create_key(session, "gateway")
        if with_hooks:
            receivers = [Receiver(f"t{k}", delay_s=2.0 if k == 0 else 0.0) for k in range(4)]
            for r in receivers:
                session.add(Webhook(url=r.url, events=list(EVENT_TYPES), secret=SECRET, created_by="bench"))
        session.commit()
    backend = Backend(db_url, tmp)
    backend.start()
    headers = {"Authorization": f"Bearer {key}", "Content-Type": "application/json"}
    pool_clients = [httpx.Client(base_url=backend.url, headers=headers, timeout=120) for _ in range(clients)]
    for body in payload[:clients]:  # warm-up
        pool_clients[0].post("/api/v1/tests", content=body)
    codes: list[int] = []
    server = psutil.Process(backend.proc.pid) if backend.proc is not None else None
    cpu0 = sum(server.cpu_times()[:2]) if server else 0.0
    t0 = time.perf_counter()
    with ThreadPoolExecutor(clients) as pool:
        codes = list(
            pool.map(
                lambda kb: pool_clients[kb[0] % clients].post("/api/v1/tests", content=kb[1]).status_code,
                enumerate(payload[clients:]),
            )
        )
    elapsed = time.perf_counter() - t0
    cpu = sum(server.cpu_times()[:2]) - cpu0 if server else float("nan")
    for c in pool_clients:
        c.close()
    with sessions() as session:
        events = session.scalar(select(func.count()).select_from(WebhookDelivery)) or 0
    backend.stop()
    engine.dispose()
    for r in receivers:
        r.close()
    ok = sum(c == 201 for c in codes)
    return ok / elapsed, events, cpu


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--events", type=int, default=1000)
    parser.add_argument("--down-s", type=float, default=60.0, help="how long the 4th receiver is down [s]")
    parser.add_argument("--uploads", type=int, default=160)
    parser.add_argument("--skip-delivery", action="store_true")
    parser.add_argument("--rounds", type=int, default=3, help="throughput runs of each kind (default 3)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        if not args.skip_delivery:
            print(
                f"delivery: {args.events} alarm events x 4 receivers, one down for {args.down_s:g} s, "
                "backend SIGKILLed mid-run (default retry schedule 3 s, 15 s, 60 s, ... with +-20 % jitter)"
            )
            delivery_run(args.events, args.down_s, Path(tmp))
        payload = bodies(args.uploads + 8, actuators=24)
        runs: dict[bool, list[tuple[float, int, float]]] = {False: [], True: []}
        for k in range(args.rounds):  # alternating, so that a change in the machine's load hits both
            for hooks in (False, True):
                runs[hooks].append(throughput_run(payload, hooks, Path(tmp), run=k))
        plain, hooked = (statistics.median(r[0] for r in runs[h]) for h in (False, True))
        cpu_plain, cpu_hooked = (statistics.median(r[2] for r in runs[h]) for h in (False, True))
        events = runs[True][0][1]
        print(
            f"throughput ({args.uploads} uploads, 8 clients, SQLite, median of {args.rounds} alternating"
            " runs):"
            " "
            f"{plain:.1f} tests/s without webhooks, {hooked:.1f} tests/s with 4 webhooks (one answering in "
            f"2 s; {events} deliveries queued): {100 * (hooked / plain - 1):+.1f} %"
        )
        print(
            f"  server process CPU while uploading: {cpu_plain:.2f} s without, {cpu_hooked:.2f} s with"
            " webhooks "
            f"({100 * (cpu_hooked / cpu_plain - 1):+.1f} %); runs without: "
            + ", ".join(f"{r[0]:.1f}" for r in runs[False])
            + "; with: "
            + ", ".join(f"{r[0]:.1f}" for r in runs[True])
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
