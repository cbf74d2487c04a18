"""Trend plots of one actuator: the six parameters as % change against baseline (paper Figs. 10/11).

`render_trend` draws six small multiples (R, L, D, J, Kt, Ke) of the change of each accepted test
against its baseline, with +/-1 std whiskers, the watch and alarm thresholds as bands, and a
dashed vertical line wherever a new baseline starts. It uses matplotlib's object API (a `Figure`
drawn on its own Agg or SVG canvas) and never pyplot, whose global figure manager is not
thread-safe; the remaining shared state (font cache, rcParams read at draw time) is guarded by a
module lock, so a web server may call it from any worker thread.
"""

from __future__ import annotations

import io
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import TYPE_CHECKING, Any

import numpy as np

from actuator.health import FAULT_DESCRIPTIONS, SeriesHealth, Thresholds
from actuator.model.params import PARAMETER_NAMES

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

# matplotlib is imported where a figure is drawn, not here: the server imports this module at
# start, and matplotlib's import (0.7 s of CPU) would delay its first answer for nothing.

__all__ = ["FORMATS", "PANEL_TITLES", "TrendData", "render_trend", "trend_from_series"]

FORMATS: tuple[str, ...] = ("svg", "png")

PANEL_TITLES: dict[str, str] = {
    "R": "resistance R",
    "L": "inductance L",
    "D": "friction D",
    "J": "inertia J",
    "Kt": "torque constant Kt",
    "Ke": "back-emf constant Ke",
}
"""Panel title of each parameter (plain text, so that it can be found in the SVG)."""

_LEVEL_COLOURS = {"ok": "#1f5fa8", "watch": "#d08c00", "alarm": "#c0392b"}
_STATUS_COLOURS = {**_LEVEL_COLOURS, "ok": "#2e7d32", "unknown": "#666666"}
_WATCH_BAND = "#f2c14e"
_ALARM_BAND = "#e4572e"
_BASELINE = "#555555"
_TEXT = "#333333"

# Matplotlib's font cache and the rcParams that canvases read while drawing are process-wide.
_LOCK = threading.Lock()

# Figure fractions of the 11 x 6.8 in figure: title block on top, legend row at the bottom.
_GRID = {"left": 0.065, "right": 0.99, "top": 0.865, "bottom": 0.135, "wspace": 0.2, "hspace": 0.24}

Time = datetime | float


@dataclass(frozen=True)
class TrendData:
    """What a trend plot shows, one entry per test in time order.

    Parameters
    ----------
    actuator_id : str
        Shown in the title.
    status : str
        ``unknown``, ``ok``, ``watch`` or ``alarm``; shown in the title.
    times : sequence of datetime or float
        Test times: datetimes (naive ones are taken as UTC) or epoch seconds [s].
    change_pct : mapping of str to sequence of float or None
        Per parameter symbol, the change against the test's baseline [%]; None or NaN where there
        is none (a refused test, no baseline yet). A missing symbol draws an empty panel.
    std_pct : mapping of str to sequence of float or None
        The standard deviation of each change [%], same shape.
    watch_pct, alarm_pct : mapping of str to float
        |change| thresholds per parameter [%].
    baseline_times : sequence of datetime or float
        When each baseline after the first took over: marked with a vertical line.
    accepted : sequence of bool, optional
        Refused tests (False) are not plotted.
    levels : mapping of str to sequence of str or None, optional
        Per parameter and test, ``ok``, ``watch`` or ``alarm``: colours the points.
    blame : sequence of str
        Parameters to blame; named in the subtitle and their panel titles marked.
    fault : str or None
        The suggested fault for the subtitle: fault codes of `actuator.health.FAULT_FAMILIES`
        (comma-separated; shown in words) or free text.
    measured_change_pct : mapping of str to sequence of float or None, optional
        For tests with a temperature, ``change_pct`` is referred to 20 C and this is the change as
        measured: drawn faint behind it.
    temperature_c : sequence of float or None, optional
        Each test's temperature [C]: drawn on a right-hand axis of the R and Kt panels.
    """

    actuator_id: str
    status: str
    times: Sequence[Time]
    change_pct: Mapping[str, Sequence[float | None]]
    std_pct: Mapping[str, Sequence[float | None]]
    watch_pct: Mapping[str, float]
    alarm_pct: Mapping[str, float]
    baseline_times: Sequence[Time] = ()
    accepted: Sequence[bool] | None = None
    levels: Mapping[str, Sequence[str | None]] | None = None
    blame: Sequence[str] = ()
    fault: str | None = None
    measured_change_pct: Mapping[str, Sequence[float | None]] | None = None
    temperature_c: Sequence[float | None] | None = None

    def __post_init__(self) -> None:
        n = len(self.times)
        columns: dict[str, Mapping[str, Sequence[Any]]] = {
            "change_pct": self.change_pct,
            "std_pct": self.std_pct,
        }
        if self.levels is not None:
            columns["levels"] = self.levels
        if self.measured_change_pct is not None:
            columns["measured_change_pct"] = self.measured_change_pct
        if self.temperature_c is not None and len(self.temperature_c) != n:
            raise ValueError(f"temperature_c has {len(self.temperature_c)} values for {n} test times")
        for name, per in columns.items():
            for p, values in per.items():
                if len(values) != n:
                    raise ValueError(f"{name}[{p!r}] has {len(values)} values for {n} test times")
        if self.accepted is not None and len(self.accepted) != n:
            raise ValueError(f"accepted has {len(self.accepted)} values for {n} test times")
        for name, limits in (("watch_pct", self.watch_pct), ("alarm_pct", self.alarm_pct)):
            missing = [p for p in PARAMETER_NAMES if p not in limits]
            if missing:
                raise ValueError(f"{name} lacks parameter(s) {missing}")


def trend_from_series(series: SeriesHealth, actuator_id: str, thresholds: Thresholds) -> TrendData:
    """The trend of one baseline period straight from `actuator.health.assess_series`.

    Parameters
    ----------
    series : SeriesHealth
        The assessed series (its points are the accepted tests).
    actuator_id : str
        For the title.
    thresholds : Thresholds
        The thresholds it was assessed with.
    """
    pts = series.points
    per = {p: [pt.parameters.get(p) for pt in pts] for p in PARAMETER_NAMES}
    return TrendData(
        actuator_id=actuator_id,
        status=series.status,
        times=[pt.time_s for pt in pts],
        change_pct={p: [None if ph is None else ph.change_pct for ph in v] for p, v in per.items()},
        std_pct={p: [None if ph is None else ph.std_pct for ph in v] for p, v in per.items()},
        watch_pct=thresholds.watch_pct,
        alarm_pct=thresholds.alarm_pct,
        levels={p: [None if ph is None else ph.level for ph in v] for p, v in per.items()},
        blame=list(series.blame),
        fault=",".join(series.faults) or None,
    )


def render_trend(data: TrendData, fmt: str = "svg", *, dpi: float = 100.0) -> bytes:
    """Draw the trend plot of one actuator.

    Parameters
    ----------
    data : TrendData
        The series to draw; an empty series gives a figure that says so.
    fmt : {"svg", "png"}
        Output format.
    dpi : float
        Resolution of the PNG [dots per inch]; the figure is 11 x 6.8 inches.

    Returns
    -------
    bytes
        The SVG document (text as ``<text>`` elements) or the PNG file.

    Raises
    ------
    ValueError
        On an unknown format.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown image format {fmt!r}; use one of {', '.join(FORMATS)}")
    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.backends.backend_svg import FigureCanvasSVG

    with _LOCK, matplotlib.rc_context({"svg.fonttype": "none", "svg.hashsalt": "ema-trend"}):
        fig = _figure(data)
        buf = io.BytesIO()
        if fmt == "svg":
            FigureCanvasSVG(fig)
            fig.savefig(buf, format="svg", metadata={"Date": None})
        else:
            FigureCanvasAgg(fig)
            fig.savefig(buf, format="png", dpi=dpi, metadata={"Software": "ema"})
    return buf.getvalue()


def _date_num(t: Time) -> float:
    """Matplotlib's date number of a datetime (naive: UTC) or of epoch seconds."""
    if isinstance(t, datetime):
        t = t if t.tzinfo is not None else t.replace(tzinfo=UTC)
    else:
        t = datetime.fromtimestamp(float(t), UTC)
    import matplotlib.dates as mdates

    return float(mdates.date2num(t))  # type: ignore[no-untyped-call]


def _column(values: Sequence[float | None] | None, n: int) -> np.ndarray:
    if values is None:
        return np.full(n, np.nan)
    return np.array([np.nan if v is None else float(v) for v in values], dtype=float)


@dataclass
class _Series:
    """One parameter's drawable points."""

    x: np.ndarray
    change: np.ndarray
    std: np.ndarray
    level: list[str] = field(default_factory=list)


def _series(data: TrendData, p: str, x: np.ndarray, keep: np.ndarray) -> _Series:
    n = len(data.times)
    change = _column(data.change_pct.get(p), n)
    std = np.nan_to_num(_column(data.std_pct.get(p), n), nan=0.0)
    shown = keep & np.isfinite(change)
    raw_levels = data.levels.get(p) if data.levels is not None else None
    levels = [(lv or "ok") if raw_levels is not None else "ok" for lv in (raw_levels or [None] * n)]
    return _Series(
        x[shown], change[shown], std[shown], [lv for lv, s in zip(levels, shown, strict=True) if s]
    )


def _figure(data: TrendData) -> Figure:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(11.0, 6.8))
    fig.set_facecolor("white")
    # Fixed margins rather than constrained layout: the labels are all of known, short form, and
    # the layout solver would double the drawing time of every request.
    axes = fig.subplots(2, 3, sharex=True, gridspec_kw=_GRID)
    n = len(data.times)
    x = np.array([_date_num(t) for t in data.times], dtype=float)
    keep = np.ones(n, dtype=bool) if data.accepted is None else np.array(data.accepted, dtype=bool)
    series = {p: _series(data, p, x, keep) for p in PARAMETER_NAMES}
    empty = all(s.x.size == 0 for s in series.values())
    cuts = np.array(sorted(_date_num(t) for t in data.baseline_times), dtype=float)
    for ax, p in zip(axes.ravel(), PARAMETER_NAMES, strict=True):
        _panel(ax, p, series[p], data, cuts)
        _thermal(ax, p, data, x, keep)
    for ax in axes[:, 0]:
        ax.set_ylabel("change vs baseline [%]", fontsize=9.5, color=_TEXT)
    if empty:
        _empty(fig, axes)
    else:
        _time_axis(axes, series, cuts)
    _draw_titles(fig, data, series)
    _legend(fig, bool(cuts.size), data.levels is not None, _has_temperature(data))
    return fig


_MEASURED = "#8a8a8a"
_TEMPERATURE = "#c2571a"


def _has_temperature(data: TrendData) -> bool:
    return data.temperature_c is not None and any(t is not None for t in data.temperature_c)


def _thermal(ax: Axes, p: str, data: TrendData, x: np.ndarray, keep: np.ndarray) -> None:
    """As measured (faint, behind the referred points) and the temperature (R and Kt panels)."""
    if not _has_temperature(data):
        return
    n = len(data.times)
    if data.measured_change_pct is not None:
        m = _column(data.measured_change_pct.get(p), n)
        sel = keep & np.isfinite(m)
        if sel.any():
            ax.plot(x[sel], m[sel], color=_MEASURED, lw=0.7, alpha=0.5, marker=".", ms=2.5, zorder=1.5)
    if p in ("R", "Kt"):
        t = _column(data.temperature_c, n)
        sel = np.isfinite(t)
        twin = ax.twinx()
        twin.plot(x[sel], t[sel], color=_TEMPERATURE, lw=0.7, alpha=0.6, zorder=1)
        twin.tick_params(labelsize=7.5, colors=_TEMPERATURE)
        twin.spines[["top"]].set_visible(False)
        twin.set_ylabel("temperature [C]", fontsize=8, color=_TEMPERATURE)


def _panel(ax: Axes, p: str, s: _Series, data: TrendData, cuts: np.ndarray) -> None:
    watch, alarm = float(data.watch_pct[p]), float(data.alarm_pct[p])
    extent = float(np.max(np.abs(s.change) + s.std)) if s.x.size else 0.0
    half = max(1.3 * alarm, 1.12 * extent)
    _style_axes(ax)
    for sign in (1.0, -1.0):
        ax.axhspan(sign * watch, sign * alarm, color=_WATCH_BAND, alpha=0.22, lw=0, zorder=0)
        ax.axhspan(sign * alarm, sign * 10.0 * half, color=_ALARM_BAND, alpha=0.16, lw=0, zorder=0)
    ax.axhline(0.0, color="black", lw=0.7, alpha=0.5, zorder=1)
    for c in cuts:
        ax.axvline(c, color=_BASELINE, lw=1.1, ls=(0, (4, 3)), zorder=1)
    if s.x.size:
        _points(ax, s, cuts)
    ax.set_ylim(-half, half)
    blamed = p in data.blame
    ax.set_title(
        PANEL_TITLES[p] + ("  (to blame)" if blamed else ""),
        fontsize=11,
        color=_LEVEL_COLOURS["alarm"] if blamed else "black",
        fontweight="bold" if blamed else "normal",
    )
    ax.text(
        0.985,
        0.03,
        f"watch ±{watch:g} %  alarm ±{alarm:g} %",
        transform=ax.transAxes,
        ha="right",
        va="bottom",
        fontsize=8,
        color=_TEXT,
        bbox={"boxstyle": "round,pad=0.2", "fc": "white", "ec": "none", "alpha": 0.75},
    )


def _style_axes(ax: Axes) -> None:
    ax.grid(True, alpha=0.3, lw=0.6)
    ax.spines[["top", "right"]].set_visible(False)
    ax.tick_params(labelsize=8.5, colors=_TEXT)


def _points(ax: Axes, s: _Series, cuts: np.ndarray) -> None:
    """A thin line per baseline period (changes of different baselines are not joined) and the
    points with their whiskers, coloured by level."""
    segment = np.searchsorted(cuts, s.x, side="right")
    for seg in np.unique(segment):
        sel = segment == seg
        ax.plot(s.x[sel], s.change[sel], color=_LEVEL_COLOURS["ok"], lw=0.8, alpha=0.45, zorder=2)
    many = s.x.size > 60
    levels = np.array(s.level)
    for level, colour in _LEVEL_COLOURS.items():
        sel = levels == level
        if not np.any(sel):
            continue
        ax.errorbar(
            s.x[sel],
            s.change[sel],
            yerr=s.std[sel],
            fmt="o",
            ms=2.6 if many else 4.2,
            color=colour,
            ecolor=colour,
            elinewidth=0.9 if many else 1.1,
            capsize=0 if many else 3,
            zorder=3,
        )


def _time_axis(axes: np.ndarray, series: Mapping[str, _Series], cuts: np.ndarray) -> None:
    xs = np.concatenate([s.x for s in series.values()] + [cuts])
    lo, hi = float(np.min(xs)), float(np.max(xs))
    pad = max(0.03 * (hi - lo), 0.5)  # at least half a day either side of a single test
    import matplotlib.dates as mdates

    locator = mdates.AutoDateLocator(minticks=3, maxticks=6)  # type: ignore[no-untyped-call]
    for ax in axes.ravel():
        ax.set_xlim(lo - pad, hi + pad)
        ax.xaxis.set_major_locator(locator)
        formatter = mdates.ConciseDateFormatter(locator)  # type: ignore[no-untyped-call]
        ax.xaxis.set_major_formatter(formatter)
    for ax in axes[-1]:
        ax.set_xlabel("test time (UTC)", fontsize=9.5, color=_TEXT)


def _empty(fig: Figure, axes: np.ndarray) -> None:
    """Every panel says why it is empty; the thresholds stay, so the figure still informs."""
    del fig
    for ax in axes.ravel():
        ax.set_xticks([])
        ax.text(
            0.5,
            0.62,
            "no accepted tests yet",
            transform=ax.transAxes,
            ha="center",
            va="center",
            fontsize=11,
            color="#555555",
            style="italic",
            bbox={"boxstyle": "round,pad=0.4", "fc": "white", "ec": "#cccccc"},
        )


def _legend(fig: Figure, baselines: bool, levels: bool, thermal: bool = False) -> None:
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    handles: list[Any] = [
        Line2D(
            [],
            [],
            color=_LEVEL_COLOURS["ok"],
            marker="o",
            ls="",
            ms=5,
            label="test at 20 C, ±1 std" if thermal else "test, ±1 std",
        ),
    ]
    if thermal:
        handles += [
            Line2D([], [], color=_MEASURED, marker=".", lw=0.7, label="as measured"),
            Line2D([], [], color=_TEMPERATURE, lw=0.7, label="temperature"),
        ]
    if levels:
        handles += [
            Line2D([], [], color=_LEVEL_COLOURS[lv], marker="o", ls="", ms=5, label=f"test at {lv}")
            for lv in ("watch", "alarm")
        ]
    handles += [
        Patch(color=_WATCH_BAND, alpha=0.45, label="watch band"),
        Patch(color=_ALARM_BAND, alpha=0.35, label="alarm band"),
    ]
    if baselines:
        handles.append(Line2D([], [], color=_BASELINE, ls=(0, (4, 3)), lw=1.1, label="new baseline"))
    fig.legend(
        handles=handles,
        loc="lower center",
        bbox_to_anchor=(0.5, 0.0),
        ncols=len(handles),
        frameon=False,
        fontsize=9,
    )


def _n_shown(series: Mapping[str, _Series]) -> int:
    return max((int(s.x.size) for s in series.values()), default=0)


def _title_text(data: TrendData, series: Mapping[str, _Series]) -> tuple[str, str]:
    n = _n_shown(series)
    sub = f"{n} accepted test{'s' if n != 1 else ''}" if n else "no accepted tests yet"
    if data.blame:
        sub += "  ·  to blame: " + ", ".join(data.blame)
        if data.fault:
            sub += f" ({_fault_text(data.fault)})"
    return f"{data.actuator_id}  —  status: {data.status.upper()}", sub


def _fault_text(fault: str) -> str:
    """Fault codes ("winding,friction") in words; any other text as given."""
    words = [FAULT_DESCRIPTIONS.get(c.strip(), c.strip()).split(":")[0] for c in fault.split(",")]
    return ", ".join(w for w in words if w)


def _draw_titles(fig: Figure, data: TrendData, series: Mapping[str, _Series]) -> None:
    head, sub = _title_text(data, series)
    colour = _STATUS_COLOURS.get(data.status, _TEXT)
    fig.text(0.5, 0.975, head, ha="center", va="top", fontsize=13.5, fontweight="bold", color=colour)
    fig.text(0.5, 0.93, sub, ha="center", va="top", fontsize=10, color=_TEXT)
