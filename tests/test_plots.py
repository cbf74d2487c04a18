"""Trend plots (backend.plots): valid SVG and PNG, the six panels, refused tests left out.

Oracles: the SVG and PNG formats themselves (XML parse, PNG signature and IHDR header), the text
the figure must carry, and equivalences that hold only if the plot is right (a series with
refused tests draws exactly as the series without them; epoch seconds draw as the datetimes;
four threads draw what one does).
"""

from __future__ import annotations

import struct
import xml.etree.ElementTree as ET
from concurrent.futures import ThreadPoolExecutor
from datetime import UTC, datetime, timedelta

import numpy as np
import pytest

from actuator.health import TestEstimate, Thresholds, assess_series
from actuator.model.params import PARAMETER_NAMES, REFERENCE
from backend.plots import PANEL_TITLES, TrendData, render_trend, trend_from_series

TH = Thresholds()
START = datetime(2027, 3, 1, 8, 0, tzinfo=UTC)


def _data(n: int = 12, *, refused: tuple[int, ...] = (), baseline_times: tuple[int, ...] = ()) -> TrendData:
    rng = np.random.default_rng(4)
    times = [START + timedelta(days=i) for i in range(n)]
    change = {p: (0.5 * rng.standard_normal(n)).tolist() for p in PARAMETER_NAMES}
    change["D"] = [2.0 * i + 0.3 * rng.standard_normal() for i in range(n)]
    std = {p: [0.4] * n for p in PARAMETER_NAMES}
    levels = {p: ["ok"] * n for p in PARAMETER_NAMES}
    levels["D"] = ["alarm" if c > 20 else "watch" if c > 10 else "ok" for c in change["D"]]
    return TrendData(
        actuator_id="EMA-0042",
        status="watch",
        times=times,
        change_pct=change,
        std_pct=std,
        watch_pct=TH.watch_pct,
        alarm_pct=TH.alarm_pct,
        baseline_times=[times[i] for i in baseline_times],
        accepted=[i not in refused for i in range(n)],
        levels=levels,
        blame=["D"],
        fault="friction rising",
    )


def _texts(svg: bytes) -> list[str]:
    root = ET.fromstring(svg)
    return ["".join(e.itertext()) for e in root.iter() if e.tag.endswith("}text")]


def _png_size(png: bytes) -> tuple[int, int]:
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert png[12:16] == b"IHDR"
    width, height = struct.unpack(">II", png[16:24])
    return width, height


def test_svg_is_xml_with_the_six_panels_and_the_title() -> None:
    texts = _texts(render_trend(_data(), "svg"))
    for p in PARAMETER_NAMES:
        title = PANEL_TITLES[p]
        assert any(t.startswith(title) for t in texts), title
    assert any("EMA-0042" in t and "WATCH" in t for t in texts)
    assert any("to blame: D (friction rising)" in t for t in texts)
    assert any(t.startswith("friction D") and "to blame" in t for t in texts)
    assert "watch ±10 %  alarm ±20 %" in texts  # D's thresholds, named on its panel


def test_png_has_the_signature_and_the_size_of_the_figure() -> None:
    png = render_trend(_data(), "png")
    assert _png_size(png) == (1100, 680)  # 11 x 6.8 in at 100 dpi
    assert 20_000 < len(png) < 1_000_000
    assert _png_size(render_trend(_data(), "png", dpi=50)) == (550, 340)


@pytest.mark.parametrize("fmt", ["svg", "png"])
def test_empty_series_draws_a_figure_that_says_so(fmt: str) -> None:
    empty = TrendData("EMA-0001", "unknown", [], {}, {}, TH.watch_pct, TH.alarm_pct)
    out = render_trend(empty, fmt)
    if fmt == "png":
        assert _png_size(out) == (1100, 680)
    else:
        texts = _texts(out)
        assert texts.count("no accepted tests yet") >= 6
        assert all(any(t.startswith(PANEL_TITLES[p]) for t in texts) for p in PARAMETER_NAMES)


def test_only_refused_tests_also_count_as_empty() -> None:
    data = _data(4, refused=(0, 1, 2, 3))
    assert "no accepted tests yet" in _texts(render_trend(data, "svg"))


def test_refused_tests_are_not_plotted() -> None:
    full = _data(12, refused=(3, 7))
    keep = [i for i in range(12) if i not in (3, 7)]
    without = TrendData(
        actuator_id=full.actuator_id,
        status=full.status,
        times=[full.times[i] for i in keep],
        change_pct={p: [v[i] for i in keep] for p, v in full.change_pct.items()},
        std_pct={p: [v[i] for i in keep] for p, v in full.std_pct.items()},
        watch_pct=full.watch_pct,
        alarm_pct=full.alarm_pct,
        levels={p: [v[i] for i in keep] for p, v in (full.levels or {}).items()},
        blame=full.blame,
        fault=full.fault,
    )
    assert render_trend(full, "svg") == render_trend(without, "svg")
    assert render_trend(full, "svg") != render_trend(_data(12), "svg")  # the comparison can fail


def test_epoch_seconds_draw_as_the_datetimes() -> None:
    data = _data(6)
    as_epoch = TrendData(
        **{**data.__dict__, "times": [t.timestamp() for t in data.times]},
    )
    assert render_trend(data, "svg") == render_trend(as_epoch, "svg")


def test_baseline_changes_are_marked() -> None:
    assert "new baseline" in _texts(render_trend(_data(12, baseline_times=(6,)), "svg"))
    assert "new baseline" not in _texts(render_trend(_data(12), "svg"))


def test_concurrent_renders_equal_a_serial_one() -> None:
    data = _data(20, baseline_times=(10,))
    expected = {fmt: render_trend(data, fmt) for fmt in ("svg", "png")}
    with ThreadPoolExecutor(max_workers=4) as pool:
        got = list(pool.map(lambda f: (f, render_trend(data, f)), ["svg", "png"] * 2))
    assert all(out == expected[fmt] for fmt, out in got)


def test_from_an_assessed_series() -> None:
    rng = np.random.default_rng(8)
    nominal = REFERENCE.as_dict()
    tests = []
    for i in range(12):
        factor = 1.3 if i >= 9 else 1.0
        values = {
            p: v * (factor if p == "D" else 1.0) * (1 + 0.003 * rng.standard_normal())
            for p, v in nominal.items()
        }
        tests.append(
            TestEstimate(f"t{i}", 1.8e9 + 86400.0 * i, values, {p: 0.003 * v for p, v in nominal.items()})
        )
    health = assess_series(tests, TH)
    data = trend_from_series(health, "EMA-0007", TH)
    assert data.status == "alarm" and list(data.blame) == ["D"] and data.fault == "friction"
    assert data.levels is not None and data.levels["D"][-1] == "alarm"
    texts = _texts(render_trend(data, "svg"))
    assert any("EMA-0007" in t and "ALARM" in t for t in texts)
    assert any("to blame: D (friction rising)" in t for t in texts)  # the code in words


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError, match="unknown image format 'gif'"):
        render_trend(_data(), "gif")
    with pytest.raises(ValueError, match=r"change_pct\['D'\] has 2 values for 3 test times"):
        TrendData("A", "ok", [0.0, 1.0, 2.0], {"D": [0.0, 1.0]}, {}, TH.watch_pct, TH.alarm_pct)
    with pytest.raises(ValueError, match="watch_pct lacks parameter"):
        TrendData("A", "ok", [], {}, {}, {"D": 10.0}, TH.alarm_pct)
