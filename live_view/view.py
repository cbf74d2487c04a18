"""Live Rerun view of the position loop and its fault flags, behind a thin adapter.

One fixed entity-path scheme per actuator (``/{actuator_id}/...``), on one timeline ``time``
(seconds: simulated in a scenario, wall-clock in the gateway)::

    position/demand, position/measured, position/used        [mm]
    speed/measured, speed/reconstructed                      [rad/s]
    current/measured, current/reconstructed, current/demand  [A]
    residual/{current,velocity,position}/value               reading minus reconstruction [A, rad/s, mm]
    residual/{current,velocity,position}/upper, .../lower    +/- its threshold
    flags/current, flags/velocity, flags/position            0 or 1
    flags/unisolated                                         1 while the kinematic test alarms unisolated
    timing/period_ms, timing/lateness_ms, timing/compute_us  the loop's timing
    events                                                   text: re-designs, flags raised and cleared

The default blueprint is laid out like the paper's Fig. 8: position, speed, current and flags
stacked on a shared time axis, with the residuals and the timing beside them; one tab per actuator.

Modes: ``off``; ``save:FILE.rrd`` (record to a file); ``serve`` (a gRPC stream and the web viewer
on loopback ports: the bundled ``rerun`` server is started with ``--bind 127.0.0.1``, because
``RecordingStream.serve_grpc`` listens on every interface), its page passed on by
`live_view.offline.OfflineViewer` so that nothing in the browser tries to leave the machine).
Live samples are buffered and sent in columns (``send_columns``) every `flush_rows` samples, so
that logging costs the 1 kHz loop little.
"""

from __future__ import annotations

import ctypes
import importlib.util
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Literal

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from numpy.typing import NDArray

from actuator.control.loop import LoopOutput
from live_view.offline import OfflineViewer

__all__ = [
    "SERIES",
    "RerunMode",
    "RerunView",
    "RowBuffer",
    "blueprint",
    "entity",
    "parse_mode",
    "serve_command",
    "step_row",
    "viewer_url",
]

SENSOR_NAMES = ("current", "velocity", "position")
_MM = 1e3  # position is shown in millimetres

# Series of the view: path under the actuator -> (legend name, colour).
SERIES: dict[str, tuple[str, tuple[int, int, int]]] = {
    "position/demand": ("demand", (120, 120, 120)),
    "position/measured": ("measured", (31, 95, 168)),
    "position/used": ("used", (209, 73, 91)),
    "speed/measured": ("measured", (31, 95, 168)),
    "speed/reconstructed": ("reconstructed", (230, 140, 20)),
    "current/measured": ("measured", (31, 95, 168)),
    "current/reconstructed": ("reconstructed", (230, 140, 20)),
    "current/demand": ("demand", (120, 120, 120)),
    **{f"residual/{s}/value": (f"{s} residual", (31, 95, 168)) for s in SENSOR_NAMES},
    **{f"residual/{s}/upper": ("threshold", (209, 73, 91)) for s in SENSOR_NAMES},
    **{f"residual/{s}/lower": ("-threshold", (209, 73, 91)) for s in SENSOR_NAMES},
    "flags/current": ("current", (46, 139, 87)),
    "flags/velocity": ("velocity", (230, 140, 20)),
    "flags/position": ("position", (148, 0, 211)),
    "flags/unisolated": ("unisolated", (120, 120, 120)),
    "timing/period_ms": ("period [ms]", (31, 95, 168)),
    "timing/lateness_ms": ("lateness [ms]", (209, 73, 91)),
    "timing/compute_us": ("compute [us]", (46, 139, 87)),
}
"""Every scalar series of the view, with its legend name and colour."""

_STEP_SERIES = tuple(k for k in SERIES if not k.startswith("timing/"))


def entity(actuator_id: str, series: str) -> str:
    """The entity path of a series of one actuator, e.g. ``/EMA-0001/position/used``."""
    return f"/{rr.escape_entity_path_part(actuator_id)}/{series}"


@dataclass(frozen=True)
class RerunMode:
    """Where the view goes: ``off``, ``serve`` (loopback), or ``save`` to ``path``."""

    kind: Literal["off", "serve", "save"]
    path: Path | None = None


def parse_mode(text: str) -> RerunMode:
    """Parse ``off``, ``serve`` or ``save:FILE.rrd``.

    Raises
    ------
    ValueError
        Saying what is allowed.
    """
    if text in ("off", "serve"):
        return RerunMode(text)  # type: ignore[arg-type]
    kind, sep, rest = text.partition(":")
    if kind == "save" and sep:
        if not rest.endswith(".rrd") or rest == ".rrd":
            raise ValueError(f"--rerun save:FILE needs a file name ending in .rrd, got {rest!r}")
        folder = Path(rest).parent
        if not folder.is_dir():  # Rerun would record to nothing and say nothing
            raise ValueError(
                f"--rerun save:{rest}: the folder {str(folder)!r} does not exist; create it first"
            )
        return RerunMode("save", Path(rest))
    raise ValueError(f"--rerun must be off, serve or save:FILE.rrd; got {text!r}")


def _fig8_column(a: str) -> rrb.Vertical:
    link = rrb.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal)
    return rrb.Vertical(
        rrb.TimeSeriesView(origin=entity(a, "position"), name=f"{a} position [mm]", axis_x=link),
        rrb.TimeSeriesView(origin=entity(a, "speed"), name="speed [rad/s]", axis_x=link),
        rrb.TimeSeriesView(origin=entity(a, "current"), name="current [A]", axis_x=link),
        rrb.TimeSeriesView(
            origin=entity(a, "flags"),
            name="fault flags",
            axis_x=link,
            axis_y=rrb.ScalarAxis(range=(-0.1, 1.1), zoom_lock=True),
        ),
    )


def _side_column(a: str) -> rrb.Vertical:
    link = rrb.TimeAxis(link=rrb.components.LinkAxis.LinkToGlobal)
    units = {"current": "A", "velocity": "rad/s", "position": "mm"}
    views: list[rrb.TimeSeriesView | rrb.TextLogView] = [
        rrb.TimeSeriesView(origin=entity(a, f"residual/{s}"), name=f"{s} residual [{units[s]}]", axis_x=link)
        for s in SENSOR_NAMES
    ]
    views.append(rrb.TimeSeriesView(origin=entity(a, "timing"), name="loop timing", axis_x=link))
    views.append(rrb.TextLogView(origin=entity(a, "events"), name="events"))
    return rrb.Vertical(*views)


def blueprint(actuators: Sequence[str]) -> rrb.Blueprint:
    """Fig. 8 per actuator (position, speed, current, flags stacked), residuals and timing beside."""
    tabs = [rrb.Horizontal(_fig8_column(a), _side_column(a), column_shares=[3, 2], name=a) for a in actuators]
    return rrb.Blueprint(rrb.Tabs(*tabs) if len(tabs) > 1 else tabs[0], collapse_panels=True)


def free_port() -> int:
    """A TCP port free on the loopback interface now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _rerun_binary() -> list[str]:
    """The bundled viewer binary itself: ``python -m rerun`` would run it as a grandchild, which a
    terminate() of the wrapper leaves running."""
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin is not None:
        binary = Path(spec.origin).with_name("rerun")
        if binary.exists():
            return [str(binary)]
    return [sys.executable, "-m", "rerun"]


def _die_with_parent() -> None:
    """In the server's process before exec: SIGTERM it when the process that started it dies."""
    try:
        ctypes.CDLL(None).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG, Linux
    except (OSError, AttributeError):
        pass


def serve_command(grpc_port: int, web_port: int) -> list[str]:
    """The command that hosts the gRPC stream and the web viewer on loopback only."""
    return [
        *_rerun_binary(),
        "--serve-web",
        "--bind",
        "127.0.0.1",
        "--port",
        str(grpc_port),
        "--web-viewer-port",
        str(web_port),
    ]


def grpc_url(grpc_port: int) -> str:
    """Where the SDK sends data to the loopback server."""
    return f"rerun+http://127.0.0.1:{grpc_port}/proxy"


def viewer_url(grpc_port: int, web_port: int) -> str:
    """The address to open in a browser: the web viewer, told where the stream is (and to skip
    its welcome screen, which fetches examples from the Internet)."""
    stream = urllib.parse.quote(grpc_url(grpc_port), safe="")
    return f"http://127.0.0.1:{web_port}/?url={stream}&hide_welcome_screen"


class RowBuffer:
    """Rows of floats per actuator, handed back as one array every ``rows`` rows.

    Appending a tuple per step is cheap; the array conversion and the sending happen once a block.
    """

    def __init__(self, rows: int) -> None:
        self.rows = max(1, rows)
        self._buf: dict[str, list[tuple[float, ...]]] = {}

    def add(self, actuator: str, row: tuple[float, ...]) -> NDArray[np.float64] | None:
        """Keep a row; the actuator's full block when this row completes one, else None."""
        buf = self._buf.setdefault(actuator, [])
        buf.append(row)
        if len(buf) < self.rows:
            return None
        block = np.asarray(buf, dtype=float)
        buf.clear()
        return block

    def drain(self) -> Iterator[tuple[str, NDArray[np.float64]]]:
        """Every actuator's partial block, emptying the buffer."""
        for actuator, buf in self._buf.items():
            if buf:
                block = np.asarray(buf, dtype=float)
                buf.clear()
                yield actuator, block


class RerunView:
    """The adapter: one recording, with the fixed entity paths, for a set of actuators.

    Parameters
    ----------
    mode : RerunMode or str
        ``off``, ``serve`` or ``save:FILE.rrd``.
    actuators : sequence of str
        Actuator ids, for the blueprint's tabs.
    application_id : str
        Rerun application id.
    recording_id : str, optional
        Rerun recording id (default: a new one).
    flush_rows : int
        Live samples buffered per actuator before they are sent.
    grpc_port, web_port : int, optional
        Loopback ports of ``serve`` (default: free ones).

    Attributes
    ----------
    url : str or None
        The web viewer's address in ``serve`` mode.
    """

    def __init__(
        self,
        mode: RerunMode | str,
        actuators: Sequence[str],
        *,
        application_id: str = "ema_fleet_health",
        recording_id: str | None = None,
        flush_rows: int = 100,
        grpc_port: int | None = None,
        web_port: int | None = None,
    ) -> None:
        self.mode = parse_mode(mode) if isinstance(mode, str) else mode
        self.actuators = tuple(actuators)
        self.flush_rows = max(1, flush_rows)
        self.url: str | None = None
        self._server: subprocess.Popen[bytes] | None = None
        self._viewer: OfflineViewer | None = None
        self._steps = RowBuffer(self.flush_rows)  # rows: time, then the step series
        self._timings = RowBuffer(self.flush_rows)  # rows: time, period, lateness, compute
        self.rec: rr.RecordingStream | None = None
        if self.mode.kind == "off":
            return
        self.rec = rr.RecordingStream(application_id, recording_id=recording_id)
        bp = blueprint(self.actuators) if self.actuators else None
        if self.mode.kind == "save":
            assert self.mode.path is not None
            self.mode.path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(self.mode.path, default_blueprint=bp)
        else:
            self._serve(grpc_port or free_port(), web_port or free_port(), bp)
        for a in self.actuators:
            self._style(a)

    @property
    def enabled(self) -> bool:
        """False in ``off`` mode: every call is then a no-op."""
        return self.rec is not None

    def add_actuator(self, actuator: str) -> None:
        """Give a newly found actuator its series styles and its tab (the blueprint is sent again)."""
        if self.rec is None or actuator in self.actuators:
            return
        self.actuators = (*self.actuators, actuator)
        self._style(actuator)
        self.rec.send_blueprint(blueprint(self.actuators), make_active=True, make_default=True)

    def _serve(self, grpc_port: int, web_port: int, bp: rrb.Blueprint | None) -> None:
        # Rerun's own web server on a port of its own, behind the one that keeps the page offline.
        rerun_web_port = free_port()
        self._server = subprocess.Popen(
            serve_command(grpc_port, rerun_web_port),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None,
        )
        deadline = time.monotonic() + 20.0
        while True:
            if self._server.poll() is not None:
                err = self._server.stderr.read().decode(errors="replace") if self._server.stderr else ""
                raise RuntimeError(f"the Rerun server did not start: {err.strip()[-300:]}")
            try:
                with socket.create_connection(("127.0.0.1", grpc_port), timeout=0.2):
                    break
            except OSError:
                if time.monotonic() > deadline:
                    self._server.terminate()
                    raise RuntimeError(
                        f"the Rerun server did not open port {grpc_port} within 20 s"
                    ) from None
                time.sleep(0.1)
        assert self.rec is not None
        self._viewer = OfflineViewer(rerun_web_port, web_port)
        self.rec.connect_grpc(grpc_url(grpc_port), default_blueprint=bp)
        self.url = viewer_url(grpc_port, web_port)

    def _style(self, a: str) -> None:
        assert self.rec is not None
        for series, (name, colour) in SERIES.items():
            self.rec.log(entity(a, series), rr.SeriesLines(names=name, colors=[colour]), static=True)

    # --- a whole run at once (scenarios) ---------------------------------------------------------

    def log_columns(
        self,
        actuator: str,
        columns: Mapping[str, NDArray[np.float64]],
        step_seconds: NDArray[np.float64] | None = None,
    ) -> None:
        """Send a scenario's columns (`actuator.control.ScenarioResult.columns`) in one batch."""
        if self.rec is None:
            return
        c = columns
        values = {
            "position/demand": c["x_demand"] * _MM,
            "position/measured": c["x_meas"] * _MM,
            "position/used": c["x_used"] * _MM,
            "speed/measured": c["w_meas"],
            "speed/reconstructed": c["w_hat"],
            "current/measured": c["i_meas"],
            "current/reconstructed": c["i_hat"],
            "current/demand": c["i_demand"],
            "flags/current": c["fault_current"],
            "flags/velocity": c["fault_velocity"],
            "flags/position": c["fault_position"],
            "flags/unisolated": c["unisolated"],
        }
        for s in SENSOR_NAMES:
            scale = _MM if s == "position" else 1.0
            values[f"residual/{s}/value"] = c[f"residual_{s}"] * scale
            values[f"residual/{s}/upper"] = c[f"threshold_{s}"] * scale
            values[f"residual/{s}/lower"] = -c[f"threshold_{s}"] * scale
        if step_seconds is not None:
            values["timing/compute_us"] = step_seconds * 1e6
        self._send(actuator, np.asarray(c["t"], dtype=float), values)

    def _send(self, actuator: str, t: NDArray[np.float64], values: Mapping[str, NDArray[np.float64]]) -> None:
        assert self.rec is not None
        index = [rr.TimeColumn("time", duration=t)]
        for series, v in values.items():
            self.rec.send_columns(
                entity(actuator, series), indexes=index, columns=rr.Scalars.columns(scalars=v)
            )

    # --- live, one sample at a time (the gateway) -------------------------------------------------

    def record(
        self,
        actuator: str,
        t: float,
        x_demand: float,
        reading: tuple[float, float, float],
        out: LoopOutput,
    ) -> None:
        """Buffer one control step: time [s], demand [m], readings (i, w, x), the loop's output."""
        if self.rec is None:
            return
        block = self._steps.add(actuator, (t, *step_row(x_demand, reading, out)))
        if block is not None:
            self.send_rows(actuator, block)

    def send_rows(self, actuator: str, rows: NDArray[np.float64]) -> None:
        """Send a block of steps at once: column 0 the time [s], then `step_row`'s values."""
        if self.rec is None or not len(rows):
            return
        self._send(actuator, rows[:, 0], {k: rows[:, n + 1] for n, k in enumerate(_STEP_SERIES)})

    def send_timing(self, actuator: str, rows: NDArray[np.float64]) -> None:
        """Send a block of timing rows: time [s], period [s], lateness [s], compute [s]."""
        if self.rec is None or not len(rows):
            return
        values = {
            "timing/period_ms": rows[:, 1] * 1e3,
            "timing/lateness_ms": rows[:, 2] * 1e3,
            "timing/compute_us": rows[:, 3] * 1e6,
        }
        self._send(actuator, rows[:, 0], values)

    def record_timing(
        self, actuator: str, t: float, period_s: float, lateness_s: float, compute_s: float
    ) -> None:
        """Buffer the loop timing of one step: period, lateness behind its deadline, compute time [s]."""
        if self.rec is None:
            return
        block = self._timings.add(actuator, (t, period_s, lateness_s, compute_s))
        if block is not None:
            self.send_timing(actuator, block)

    def event(self, actuator: str, t: float, text: str, level: str = "INFO") -> None:
        """A text event on the actuator's log (a re-design, a flag raised or cleared)."""
        if self.rec is None:
            return
        self.rec.set_time("time", duration=t)
        self.rec.log(entity(actuator, "events"), rr.TextLog(text, level=level))

    def flush(self) -> None:
        """Send everything buffered."""
        if self.rec is None:
            return
        for a, block in self._steps.drain():
            self.send_rows(a, block)
        for a, block in self._timings.drain():
            self.send_timing(a, block)
        self.rec.flush()

    def close(self) -> None:
        """Flush, finish the file or stream, and stop a server this view started."""
        if self.rec is None:
            return
        self.flush()
        self.rec.disconnect()
        self.rec = None
        if self._viewer is not None:
            self._viewer.close()
            self._viewer = None
        if self._server is not None:
            self._server.terminate()
            try:
                self._server.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self._server.kill()
            self._server = None

    def __enter__(self) -> RerunView:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def step_row(x_demand: float, reading: tuple[float, float, float], out: LoopOutput) -> tuple[float, ...]:
    """The view's values of one control step, in the order of the step series (mm for positions)."""
    f = out.fdia
    i_m, w_m, x_m = reading
    return (
        x_demand * _MM,
        x_m * _MM,
        f.x_used * _MM,
        w_m,
        f.w_hat,
        i_m,
        f.i_hat,
        out.i_demand,
        f.residual_current,
        f.residual_velocity,
        f.residual_position * _MM,
        f.threshold_current,
        f.threshold_velocity,
        f.threshold_position * _MM,
        -f.threshold_current,
        -f.threshold_velocity,
        -f.threshold_position * _MM,
        float(f.fault_current),
        float(f.fault_velocity),
        float(f.fault_position),
        float(f.unisolated),
    )
