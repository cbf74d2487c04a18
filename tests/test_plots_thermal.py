"""The trend plot of tests with a temperature: referred points, the faint as-measured line, the
temperature on the R and Kt panels; without a temperature the plot is as before."""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import pytest

from backend.plots import render_trend
from tests.test_plots import _data


def _texts(svg: bytes) -> list[str]:
    root = ET.fromstring(svg)
    return ["".join(e.itertext()) for e in root.iter() if e.tag.endswith("}text")]


def test_temperature_and_the_as_measured_line_are_drawn() -> None:
    base = _data()
    n = len(base.times)
    temps = [(-10.0 + 6.0 * i) for i in range(n)]
    measured = {
        p: [c + 0.393 * (t - 20.0) if p == "R" else c for c, t in zip(v, temps, strict=True)]
        for p, v in base.change_pct.items()
    }
    hot = dataclasses.replace(base, measured_change_pct=measured, temperature_c=temps)
    texts = _texts(render_trend(hot, "svg"))
    assert texts.count("temperature [C]") == 2  # the R and Kt panels
    assert "as measured" in texts and "test at 20 C, ±1 std" in texts
    plain = _texts(render_trend(base, "svg"))
    assert "temperature [C]" not in plain and "as measured" not in plain and "test, ±1 std" in plain
    assert render_trend(hot, "png")[:4] == b"\x89PNG"


def test_a_temperature_column_of_the_wrong_length_is_refused() -> None:
    with pytest.raises(ValueError, match="temperature_c has 2 values for 12 test times"):
        dataclasses.replace(_data(), temperature_c=[20.0, 21.0])
