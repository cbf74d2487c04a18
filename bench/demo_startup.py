"""A newcomer's first minute: how long ``ema demo`` takes to print its URLs and to seed the dashboard.

Run: ``.venv/bin/python bench/demo_startup.py [--days 30] [--make]``. Starts ``ema demo`` (with
``--make``: ``make demo``, as a newcomer does once the set-up is done) as the demo test
does (its own data folder, a free port, ``RERUN_ANALYTICS=0``), and prints the seconds from the
start to the dashboard's URL on its output, to a fully seeded dashboard (every history test
stored, read back from the API) and to the Rerun viewer's URL, then the CPU seconds each
component used until the seeding was done (on a shared machine the wall-clock figures grow with
the others' load; the CPU seconds much less). Stops the demo with SIGINT. Targets: URLs within
10 s, fully seeded within 30 s on a 2-core machine.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import psutil

EMA = str(Path(sys.executable).with_name("ema"))
ROOT = Path(__file__).resolve().parents[1]
ACTUATORS = 12


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _demo_pid(root: psutil.Process) -> int | None:
    """The ``ema demo`` process: the root itself, or (through make) its descendant."""
    for p in [root, *root.children(recursive=True)]:
        cmd = p.cmdline()
        if "demo" in cmd and any(Path(c).name == "ema" for c in cmd):
            return p.pid
    return None


def _role(p: psutil.Process, demo_pid: int) -> str:
    """Which component a process of the demo's tree is (by its ancestor the demo started)."""
    if p.pid == demo_pid:
        return "demo (simulation feed, uploads)"
    if demo_pid not in {a.pid for a in p.parents()}:
        return "make"
    top, depth = p, 0
    while (parent := top.parent()) is not None and parent.pid != demo_pid:
        top, depth = parent, depth + 1
    cmd = top.cmdline()
    name = "backend" if "serve" in cmd else "gateway" if "gateway" in cmd else "demo simulation workers"
    if name == "backend":
        return "backend (HTTP, store, health)" if depth == 0 else "backend analysis workers"
    return name


class CpuMeter:
    """CPU seconds of every process of the demo's tree, by component (sampled: the largest seen)."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.demo: int | None = None
        self.seen: dict[int, tuple[str, float]] = {}

    def sample(self) -> None:
        try:
            root = psutil.Process(self.pid)
            procs = [root, *root.children(recursive=True)]
            self.demo = self.demo or _demo_pid(root)
        except psutil.Error:
            return
        if self.demo is None:
            return
        for p in procs:
            try:
                role = self.seen[p.pid][0] if p.pid in self.seen else _role(p, self.demo)
                t = p.cpu_times()
                self.seen[p.pid] = (role, max(t.user + t.system, self.seen.get(p.pid, ("", 0.0))[1]))
            except psutil.Error:
                pass

    def by_role(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for role, cpu in self.seen.values():
            out[role] = out.get(role, 0.0) + cpu
        return out


def stored_tests(base: str) -> int:
    page = httpx.get(f"{base}/api/v1/actuators", params={"limit": 100}, timeout=10).json()
    return sum(int(a["tests_count"]) for a in page["data"])


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--days", type=int, default=30, help="days of history (default 30, as make demo)")
    parser.add_argument("--timeout", type=float, default=600.0, help="give up after S seconds")
    parser.add_argument(
        "--make", action="store_true", help="start it as a newcomer does, with make demo (set-up done)"
    )
    args = parser.parse_args()
    total = args.days * ACTUATORS
    load = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        port = _port()
        base = f"http://127.0.0.1:{port}"
        env = {**os.environ, "RERUN_ANALYTICS": "0"}
        data = str(Path(tmp) / "demo")
        options = ["--data-dir", data, "--port", str(port), "--days", str(args.days)]
        cmd = [EMA, "demo", *options]
        if args.make:  # make's own checks (venv, dashboard build up to date) count too
            cmd = ["make", "-s", "-C", str(ROOT), "demo", f"DEMO_ARGS={' '.join(options)}"]
        t0 = time.monotonic()
        # In a process group of its own, stopped as a terminal's Ctrl-C stops it: the whole group.
        proc = subprocess.Popen(
            cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, start_new_session=True
        )
        marks: dict[str, float] = {}
        out: list[str] = []

        def read() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                out.append(line)
                if "dashboard:" in line and "urls" not in marks:
                    marks["urls"] = time.monotonic() - t0
                if re.search(r"Rerun viewer: http", line) and "viewer" not in marks:
                    marks["viewer"] = time.monotonic() - t0

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        meter = CpuMeter(proc.pid)
        seen_progress = False
        cpu: dict[str, float] = {}
        at_urls: dict[str, float] = {}
        try:
            while time.monotonic() - t0 < args.timeout and "viewer" not in marks:
                if proc.poll() is not None:
                    print("ema demo stopped:\n" + "".join(out), file=sys.stderr)
                    return 1
                meter.sample()
                if "urls" in marks and not at_urls:
                    at_urls = meter.by_role()
                if "seeded" not in marks and "urls" in marks:
                    try:
                        summary = httpx.get(f"{base}/api/v1/fleet/summary", timeout=5).json()
                        seen_progress = seen_progress or summary.get("seeding") is not None
                        if summary.get("seeding") is None and stored_tests(base) >= total:
                            marks["seeded"] = time.monotonic() - t0
                            meter.sample()
                            cpu = meter.by_role()
                    except (httpx.TransportError, ValueError):
                        pass
                time.sleep(0.25)
        finally:
            t_stop = time.monotonic()
            os.killpg(proc.pid, signal.SIGINT)
            try:
                code = proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                code = None
            stop_s = time.monotonic() - t_stop
            reader.join(timeout=5)
    if "seeded" not in marks:
        print("the demo did not seed its history in time:\n" + "".join(out), file=sys.stderr)
        return 1
    how = "make demo" if args.make else "ema demo"
    print(
        f"{how}, {total} history tests ({args.days} days x {ACTUATORS}); load average {load:.1f} at the start"
    )
    print(f"  URLs printed           {marks['urls']:6.1f} s   (target 10 s)")
    print(f"  fully seeded dashboard {marks['seeded']:6.1f} s   (target 30 s; {total} tests stored)")
    viewer = marks.get("viewer", float("nan"))
    print(f"  Rerun viewer URL       {viewer:6.1f} s   (the gateway starts after the seeding)")
    print(f"  the fleet summary reported the seeding's progress: {'yes' if seen_progress else 'NO'}")
    print(f"  stopped on SIGINT in {stop_s:.1f} s (exit {code})")
    print("  CPU seconds by component, until the URLs / until seeded:")
    for role, sec in sorted(cpu.items(), key=lambda kv: -kv[1]):
        print(f"    {role:<32} {at_urls.get(role, 0.0):6.1f} s {sec:6.1f} s")
    print(f"    {'all, until the URLs':<32} {sum(at_urls.values()):6.1f} s")
    all_cpu = sum(cpu.values())
    print(f"    {'all':<32} {all_cpu:6.1f} s  (on 2 cores: {all_cpu / 2:.1f} s at the least)")
    return 0 if code == 0 and seen_progress else 1


if __name__ == "__main__":
    sys.exit(main())
