"""The Rerun adapter (live_view.view): entity paths, blueprint, modes, and .rrd files read back.

Recordings are written under tmp_path through an explicit RecordingStream (as rerun's own
rerun_py/tests/unit/test_file_sink.py does) and read back with rerun's reader
(``rerun.chunk.RrdReader``); no viewer is started. Oracle: the values that were logged.
"""

from __future__ import annotations

import os

os.environ["RERUN_ANALYTICS"] = "0"

import urllib.parse
from pathlib import Path

import numpy as np
import pytest
import rerun.blueprint as rrb
from numpy.testing import assert_allclose
from rerun.chunk import RrdReader

from actuator.control import parse_scenario, run_scenario
from actuator.control.loop import ControlStep, design_loop
from actuator.model.params import REFERENCE
from live_view.view import (
    SERIES,
    RerunMode,
    RerunView,
    blueprint,
    entity,
    grpc_url,
    parse_mode,
    serve_command,
    viewer_url,
)

ACTUATOR = "EMA-0001"


def _series(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every scalar series in a recording: entity path -> (time [s], values)."""
    out: dict[str, tuple[list[float], list[float]]] = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.is_static or "time" not in chunk.timeline_names:
            continue
        batch = chunk.to_record_batch()
        if "Scalars:scalars" not in batch.schema.names:
            continue
        t = batch.column("time").cast("int64").to_numpy() * 1e-9
        v = np.array([row[0] for row in batch.column("Scalars:scalars").to_pylist()])
        ts, vs = out.setdefault(chunk.entity_path, ([], []))
        ts.extend(t)
        vs.extend(v)
    result = {}
    for k, (ts, vs) in out.items():
        order = np.argsort(ts, kind="stable")
        result[k] = (np.asarray(ts)[order], np.asarray(vs)[order])
    return result


@pytest.mark.parametrize(
    ("text", "mode"),
    [
        ("off", RerunMode("off")),
        ("serve", RerunMode("serve")),
        ("save:run.rrd", RerunMode("save", Path("run.rrd"))),
    ],
)
def test_modes_parse(text: str, mode: RerunMode) -> None:
    assert parse_mode(text) == mode


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("save:run.txt", "ending in .rrd"),
        ("save:", "ending in .rrd"),
        ("spawn", "must be off, serve or save"),
        ("save:no-such-folder-ab12/run.rrd", "the folder 'no-such-folder-ab12' does not exist"),
    ],
)
def test_bad_modes_are_refused_saying_what_is_allowed(text: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        parse_mode(text)


def test_serve_binds_loopback_and_the_url_points_the_viewer_at_the_stream() -> None:
    cmd = serve_command(9876, 9090)
    assert cmd[cmd.index("--bind") + 1] == "127.0.0.1"
    assert cmd[cmd.index("--port") + 1] == "9876" and cmd[cmd.index("--web-viewer-port") + 1] == "9090"
    url = urllib.parse.urlsplit(viewer_url(9876, 9090))
    assert (url.hostname, url.port) == ("127.0.0.1", 9090)
    assert (
        urllib.parse.parse_qs(url.query)["url"] == [grpc_url(9876)] == ["rerun+http://127.0.0.1:9876/proxy"]
    )


def test_blueprint_stacks_position_speed_current_flags_on_a_shared_time_axis() -> None:
    root = blueprint([ACTUATOR]).root_container
    fig8, side = root.contents
    assert [v.origin for v in fig8.contents] == [
        entity(ACTUATOR, s) for s in ("position", "speed", "current", "flags")
    ]
    assert all(isinstance(v, rrb.TimeSeriesView) for v in fig8.contents)
    assert [v.origin for v in side.contents[:3]] == [
        entity(ACTUATOR, f"residual/{s}") for s in ("current", "velocity", "position")
    ]
    tabs = blueprint(["A", "B"]).root_container
    assert isinstance(tabs, rrb.Tabs) and [t.name for t in tabs.contents] == ["A", "B"]


def test_a_scenario_saved_to_rrd_reads_back_with_the_fixed_paths_and_its_values(tmp_path: Path) -> None:
    fault = {"sensor": "velocity", "kind": "loss", "start_s": 0.5, "end_s": 1.2}
    r = run_scenario(parse_scenario({"duration_s": 1.5, "fault": [fault]}), clock=lambda: 0.0)
    path = tmp_path / "run.rrd"
    with RerunView(f"save:{path}", [ACTUATOR], recording_id="test") as view:
        view.log_columns(ACTUATOR, r.columns, r.step_seconds)
    reader = RrdReader(path)
    assert [s.recording_id for s in reader.recordings()] == ["test"]
    assert reader.blueprints(), "the default blueprint is in the file"
    got = _series(path)
    expected_paths = {
        entity(ACTUATOR, s) for s in SERIES if s not in ("timing/period_ms", "timing/lateness_ms")
    }
    assert set(got) == expected_paths
    c = r.columns
    for series, column, scale in [
        ("position/demand", "x_demand", 1e3),
        ("position/used", "x_used", 1e3),
        ("speed/measured", "w_meas", 1.0),
        ("speed/reconstructed", "w_hat", 1.0),
        ("current/reconstructed", "i_hat", 1.0),
        ("flags/velocity", "fault_velocity", 1.0),
        ("residual/position/value", "residual_position", 1e3),
        ("residual/velocity/upper", "threshold_velocity", 1.0),
    ]:
        t, v = got[entity(ACTUATOR, series)]
        assert_allclose(t, c["t"], rtol=0, atol=1e-9)
        assert_allclose(v, c[column] * scale, rtol=1e-12, atol=0)
    _, flag = got[entity(ACTUATOR, "flags/velocity")]
    assert flag.max() == 1.0  # the fault is in the file


def test_live_samples_are_buffered_and_all_reach_the_file(tmp_path: Path) -> None:
    loop = ControlStep(design_loop(REFERENCE))
    path = tmp_path / "live.rrd"
    n = 250  # not a multiple of the buffer: close() must send the rest
    sent = []
    with RerunView(RerunMode("save", path), [ACTUATOR], flush_rows=100) as view:
        for k in range(n):
            t = k * 1e-3
            reading = (0.0, 0.0, 0.0) if k == 0 else (0.01 * k, 0.1 * k, 1e-6 * k)
            out = loop.step(*reading, 0.001)
            view.record(ACTUATOR, t, 0.001, reading, out)
            view.record_timing(ACTUATOR, t, 1e-3, 2e-5 * (k % 3), 1.5e-5)
            sent.append((out.i_demand, out.fdia.x_used, out.fdia.w_hat))
        view.event(ACTUATOR, 0.1, "re-designed from estimate")
    got = _series(path)
    sent_arr = np.array(sent)
    t, demand = got[entity(ACTUATOR, "current/demand")]
    assert_allclose(t, np.arange(n) * 1e-3, atol=1e-9)
    assert_allclose(demand, sent_arr[:, 0], rtol=1e-12)
    assert_allclose(got[entity(ACTUATOR, "position/used")][1], sent_arr[:, 1] * 1e3, rtol=1e-12)
    assert_allclose(got[entity(ACTUATOR, "speed/reconstructed")][1], sent_arr[:, 2], rtol=1e-12)
    assert_allclose(got[entity(ACTUATOR, "timing/lateness_ms")][1], 2e-2 * (np.arange(n) % 3), rtol=1e-12)
    assert_allclose(got[entity(ACTUATOR, "timing/period_ms")][1], np.ones(n), rtol=1e-12)
    events = [c for c in RrdReader(path).stream().to_chunks() if c.entity_path == entity(ACTUATOR, "events")]
    assert events
    batch = events[0].to_record_batch()
    texts = [n for n in batch.schema.names if n.endswith(":text")]
    assert texts and batch.column(texts[0]).to_pylist() == [["re-designed from estimate"]]


def test_off_writes_nothing_and_ignores_every_call(tmp_path: Path) -> None:
    view = RerunView("off", [ACTUATOR])
    assert not view.enabled
    loop = ControlStep(design_loop(REFERENCE))
    view.record(ACTUATOR, 0.0, 0.0, (0.0, 0.0, 0.0), loop.step(0.0, 0.0, 0.0, 0.0))
    view.record_timing(ACTUATOR, 0.0, 1e-3, 0.0, 1e-5)
    view.event(ACTUATOR, 0.0, "nothing")
    view.close()
    assert list(tmp_path.iterdir()) == []
