"""Start ``ema serve`` in its own process on a free loopback port, for the benchmarks."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from backend.server_thread import wait_until_up

__all__ = ["serve"]


@contextmanager
def serve(db_url: str, workers: int, data_dir: Path, server_workers: int = 1) -> Iterator[str]:
    """``ema serve`` in its own process (as in production), on a free loopback port."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    env = {
        **os.environ,
        "EMA_DATABASE_URL": db_url,
        "EMA_ANALYSIS_WORKERS": str(workers),
        "EMA_DATA_DIR": str(data_dir),
    }
    ema = Path(sys.executable).with_name("ema")
    proc = subprocess.Popen(
        [str(ema), "serve", "--port", str(port), "--log-level", "warning", "--workers", str(server_workers)],
        env=env,
    )
    url = f"http://127.0.0.1:{port}"
    try:
        wait_until_up(url, proc)
        yield url
    finally:
        proc.terminate()
        proc.wait(timeout=30)
