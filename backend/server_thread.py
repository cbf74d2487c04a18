"""Run the backend with uvicorn in a background thread on a loopback port (tests, benches, demo)."""

from __future__ import annotations

import socket
import threading
import time
from types import TracebackType

import uvicorn

from backend.app import create_app
from backend.config import Settings

__all__ = ["ServerThread"]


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
