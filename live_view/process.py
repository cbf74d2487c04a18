"""The live Rerun view in a process of its own, so that logging never stalls the 1 kHz loop.

Sending a hundred samples of the view's 21 series to Rerun costs about 2 ms of Python per
actuator; in the loop's thread that is two missed deadlines every tenth of a second. A
`RerunProcess` keeps only the cheap part in the loop: it buffers each step as a row of floats
and hands a block of rows every `flush_rows` steps to a child process, which owns the
`live_view.view.RerunView` (and, in ``serve`` mode, the Rerun server it starts). The child
ignores Ctrl-C (the gateway closes it) and exits by itself if the gateway dies.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import queue
import signal
from multiprocessing.connection import Connection
from types import TracebackType
from typing import Any

from actuator.control.loop import LoopOutput
from live_view.view import RerunMode, RerunView, RowBuffer, free_port, parse_mode, step_row, viewer_url

__all__ = ["RerunProcess"]

log = logging.getLogger("gateway")

_START_TIMEOUT_S = 60.0


def _child(
    mode: RerunMode, ports: tuple[int, int] | None, inbox: Any, reply: Connection, parent: int
) -> None:
    """The child's main: make the view, then apply what the gateway sends until it says close."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    os.environ.setdefault("RERUN_ANALYTICS", "0")
    os.nice(10)  # when the two compete for a core, the loop goes first (the server inherits this)
    try:
        grpc, web = ports if ports else (None, None)
        view = RerunView(mode, (), grpc_port=grpc, web_port=web)
    except Exception as exc:  # report it to the gateway, which says it in one line
        reply.send(("error", str(exc)))
        return
    reply.send(("ready", view.url))
    try:
        while True:
            try:
                msg = inbox.get(timeout=1.0)
            except queue.Empty:
                if os.getppid() != parent:
                    break  # the gateway is gone
                continue
            if msg[0] == "close":
                break
            _apply(view, msg)
    finally:
        view.close()


def _apply(view: RerunView, msg: tuple[Any, ...]) -> None:
    kind = msg[0]
    if kind == "rows":
        view.send_rows(msg[1], msg[2])
    elif kind == "timing":
        view.send_timing(msg[1], msg[2])
    elif kind == "event":
        view.event(*msg[1:])
    elif kind == "actuator":
        view.add_actuator(msg[1])


class RerunProcess:
    """The view of `live_view.view.RerunView`, run in a child process (same live methods).

    Parameters
    ----------
    mode : str or RerunMode
        ``serve`` or ``save:FILE.rrd`` (``off`` needs no process: pass no view at all).
    flush_rows : int
        Steps buffered per actuator before a block goes to the child: 250 at 1 kHz, a quarter
        of a second behind live, and a quarter of the cost of sending every 100 (each block
        costs the child one call per series, whatever its length).

    Attributes
    ----------
    url : str or None
        The web viewer's address in ``serve`` mode.

    Raises
    ------
    RuntimeError
        If the child cannot make the view (the message says why).
    """

    def __init__(self, mode: str | RerunMode, *, flush_rows: int = 250) -> None:
        self.mode = parse_mode(mode) if isinstance(mode, str) else mode
        if self.mode.kind == "off":
            raise ValueError("RerunProcess is for 'serve' and 'save:FILE.rrd'; for 'off' use no view")
        self.flush_rows = max(1, flush_rows)
        ports = (free_port(), free_port()) if self.mode.kind == "serve" else None
        ctx = mp.get_context("spawn")  # never fork a process with a bus and threads
        self._inbox: Any = ctx.Queue()
        ours, theirs = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(
            target=_child,
            args=(self.mode, ports, self._inbox, theirs, os.getpid()),
            name="ema-rerun-view",
            daemon=True,
        )
        self._proc.start()
        theirs.close()
        if not ours.poll(_START_TIMEOUT_S):
            self._proc.kill()
            raise RuntimeError(f"the Rerun view did not start within {_START_TIMEOUT_S:g} s")
        try:
            status, detail = ours.recv()
        except EOFError:
            raise RuntimeError("the Rerun view process ended before it started") from None
        if status != "ready":
            self._proc.join(5)
            raise RuntimeError(str(detail))
        self.url: str | None = detail
        if ports is not None:
            self.url = viewer_url(*ports)
        self._steps = RowBuffer(self.flush_rows)
        self._timings = RowBuffer(self.flush_rows)
        self._closed = False

    def _put(self, msg: tuple[Any, ...]) -> None:
        if self._closed:
            return
        if not self._proc.is_alive():
            self._closed = True
            log.warning(
                "the Rerun view process ended (exit status %s); no more live view", self._proc.exitcode
            )
            return
        self._inbox.put(msg)

    def add_actuator(self, actuator: str) -> None:
        """Give the actuator its tab in the view."""
        self._put(("actuator", actuator))

    def record(
        self, actuator: str, t: float, x_demand: float, reading: tuple[float, float, float], out: LoopOutput
    ) -> None:
        """Buffer one control step (time [s], demand [m], readings, the loop's output)."""
        block = self._steps.add(actuator, (t, *step_row(x_demand, reading, out)))
        if block is not None:
            self._put(("rows", actuator, block))

    def record_timing(
        self, actuator: str, t: float, period_s: float, lateness_s: float, compute_s: float
    ) -> None:
        """Buffer the timing of one step [s]."""
        block = self._timings.add(actuator, (t, period_s, lateness_s, compute_s))
        if block is not None:
            self._put(("timing", actuator, block))

    def event(self, actuator: str, t: float, text: str, level: str = "INFO") -> None:
        """A text event on the actuator's log."""
        self._put(("event", actuator, t, text, level))

    def flush(self) -> None:
        """Hand over everything buffered."""
        for a, block in self._steps.drain():
            self._put(("rows", a, block))
        for a, block in self._timings.drain():
            self._put(("timing", a, block))

    def close(self) -> None:
        """Flush, let the child finish the file or stream and stop its server; wait for it."""
        if self._closed:
            return
        self.flush()
        self._put(("close",))
        self._closed = True
        self._inbox.close()
        self._inbox.join_thread()
        self._proc.join(15)
        if self._proc.is_alive():
            self._proc.kill()

    def __enter__(self) -> RerunProcess:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()
