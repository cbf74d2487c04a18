"""Run the backend on a loopback port for tests, benches and the demo: in a background thread
(`ServerThread`), or wait for one started as its own process (`wait_until_up`)."""

from __future__ import annotations

import socket
import subprocess
import threading
import time
from types import TracebackType
from typing import Any

import httpx
import uvicorn

from backend.app import create_app
from backend.config import Settings

__all__ = ["ServerThread", "wait_until_up"]


class ServerThread:
    """``with ServerThread(settings) as url: ...``: a real HTTP server on 127.0.0.1, stopped at exit."""

    def __init__(self, settings: Settings, host: str = "127.0.0.1", port: int = 0) -> None:
        self.settings = settings
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.url = f"http://{host}:{self.sock.getsockname()[1]}"
        config = uvicorn.Config(create_app(settings), log_level="warning", access_log=False, lifespan="on")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]}, daemon=True)

    def __enter__(self) -> str:
        self.thread.start()
        deadline = time.monotonic() + 60.0
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("the backend did not start (see its log above)")
            time.sleep(0.02)
        return self.url

    def __exit__(self, *exc: type[BaseException] | BaseException | TracebackType | None) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30.0)
        self.sock.close()


def wait_until_up(
    base_url: str, proc: subprocess.Popen[Any], timeout_s: float = 60.0, hint: str = ""
) -> None:
    """Wait until ``ema serve`` started as ``proc`` answers ``GET /healthz`` at ``base_url``.

    Raises
    ------
    RuntimeError
        If the process ends first or does not answer within ``timeout_s`` [s]; ``hint`` (e.g.
        where its log is) ends the message.
    """
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"the backend stopped at start (exit {proc.returncode}){hint}")
        try:
            if httpx.get(f"{base_url}/healthz", timeout=1.0).status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.1)
    raise RuntimeError(f"the backend did not answer within {timeout_s:.0f} s{hint}")
