"""``ema gateway --closed-loop`` from the command line, the Rerun child process, and the real-time runner.

The .rrd files are read back with rerun's reader (as in tests/live_view/test_view.py); the real-time
run asserts what happened (steps, no late demands counted as lost frames), never how fast.
"""

from __future__ import annotations

import os

os.environ["RERUN_ANALYTICS"] = "0"

import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest

from actuator.control.loop import ControlStep, design_loop
from actuator.model.params import REFERENCE
from ema.cli import main
from gateway.app import Gateway, GatewayPlan
from gateway.clock import SystemClock
from gateway.control import LoopConfig
from gateway.service import ServiceConfig
from gateway.settings import GatewaySettings
from gateway.sim import NodeConfig
from live_view.process import RerunProcess
from live_view.view import entity
from tests.gateway.conftest import unique_channel
from tests.live_view.test_view import _series


def _gateway(*extra: str) -> int:
    try:
        return main(["gateway", "--can-channel", unique_channel("cli"), *extra])
    except SystemExit as exc:
        return int(exc.code or 0)


def test_closed_loop_on_simulated_time_records_the_fixed_paths_to_rrd(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rrd = tmp_path / "live.rrd"
    argv = ["--simulate", "2", "--sim-time", "--closed-loop", "EMA-0002", "--test-every", "0",
            "--run-for", "3", "--rerun", f"save:{rrd}", "--spool", str(tmp_path / "spool"),
            "--sensor-fault", "node=EMA-0002,sensor=velocity,kind=loss,start=1.1,end=1.6"]  # fmt: skip
    assert _gateway(*argv) == 0
    err = capsys.readouterr().err
    assert "closed loop on EMA-0002: PIP at 2 Hz, zeta 0.5, steps of 1 mm every 4 s" in err
    assert "EMA-0002: loop engaged at 0.00 mm (nameplate design)" in err
    assert "EMA-0002: velocity sensor fault flagged" in err and "velocity sensor healthy again" in err
    assert "loop of EMA-0002 over the run:" in err and "0 missed deadline(s)" in err
    assert "EMA-0001" not in err.split("closed loop on")[1].split("loop of EMA-0002 over")[0].replace(
        "found EMA-0001", ""
    )  # the other actuator is not driven
    got = _series(rrd)
    t, x = got[entity("EMA-0002", "position/measured")]
    assert 2900 < len(t) <= 3000 and np.all(np.diff(t) > 0)
    _, demand = got[entity("EMA-0002", "position/demand")]
    assert demand.max() == pytest.approx(1.0)  # mm: the first 1 mm step
    assert np.abs(x[(t > t[0] + 1.5) & (t < t[0] + 2.0)] - 1.0).max() < 0.05
    _, flag = got[entity("EMA-0002", "flags/velocity")]
    assert flag.max() == 1.0 and flag[-1] == 0.0
    assert entity("EMA-0002", "timing/lateness_ms") in got
    assert not any(k.startswith("/EMA-0001/") for k in got)


@pytest.mark.parametrize(
    ("argv", "text"),
    [
        (["--simulate", "1", "--sim-time", "--closed-loop", "pu/mp"],  # '/' is in no actuator id
         "ema gateway: --closed-loop item 'pu/mp'"),
        (["--simulate", "1", "--once", "--closed-loop", "all"], "ema gateway: --once tests and exits"),
        (["--simulate", "1", "--sim-time", "--closed-loop", "all", "--rerun", "save:x.txt"],
         "ema gateway: --rerun save:FILE needs a file name ending in .rrd"),
        (["--sim-time", "--simulate", "1", "--sensor-fault", "node=0,sensor=speed,kind=loss,start=1"],
         "ema gateway: --sensor-fault sensor must be one of current, velocity, position"),
        (["--sim-time", "--simulate", "1", "--sensor-fault", "node=3,sensor=velocity,kind=loss,start=1"],
         "ema gateway: --sensor-fault node=3: no simulated node has that id"),
        (["--sim-time", "--simulate", "1",
          "--sensor-fault", "node=0,sensor=velocity,kind=loss,start=2,end=1"],
         "ema gateway: --sensor-fault needs 0 <= start < end"),
        (["--sim-time", "--simulate", "1", "--sensor-fault", "node=0,sensor=velocity,start=1,size=2"],
         "ema gateway: --sensor-fault 'node=0,sensor=velocity,start=1,size=2': 'size=2' is not one of"),
        (["--sim-time", "--simulate", "1",
          "--sensor-fault", "node=0,sensor=velocity,kind=loss,start=1,magnitude=2"],
         "ema gateway: --sensor-fault magnitude: kind 'loss' takes no magnitude"),
        (["--sensor-fault", "node=0,sensor=velocity,kind=loss,start=1", "--discover", "0.1"],
         "ema gateway: --sensor-fault acts on simulated actuators"),
    ],
)  # fmt: skip
def test_closed_loop_option_errors_are_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], text: str
) -> None:
    assert _gateway(*argv, "--spool", str(tmp_path / "spool")) == 2
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.startswith("ema ")]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert lines[0].startswith(text)


def test_the_rerun_child_process_writes_every_step_and_event(tmp_path: Path) -> None:
    rrd = tmp_path / "child.rrd"
    loop = ControlStep(design_loop(REFERENCE))
    n = 230
    with RerunProcess(f"save:{rrd}", flush_rows=100) as view:
        view.add_actuator("EMA-0007")
        for k in range(n):
            reading = (0.01 * k, 0.1 * k, 1e-6 * k)
            out = loop.step(*reading, 0.001)
            view.record("EMA-0007", k * 1e-3, 0.001, reading, out)
            view.record_timing("EMA-0007", k * 1e-3, 1e-3, 1e-4, 2e-5)
        view.event("EMA-0007", 0.05, "loop engaged")
    got = _series(rrd)
    t, x = got[entity("EMA-0007", "position/measured")]
    np.testing.assert_allclose(t, np.arange(n) * 1e-3, atol=1e-9)
    np.testing.assert_allclose(x, 1e-3 * np.arange(n), rtol=1e-12)  # mm
    np.testing.assert_allclose(got[entity("EMA-0007", "timing/lateness_ms")][1], 0.1, rtol=1e-12)


def test_a_rerun_file_in_no_folder_is_refused_before_the_child_starts(tmp_path: Path) -> None:
    # the child used to report it, or (a folder that is missing, not blocked) record nothing
    blocker = tmp_path / "file"
    blocker.write_text("")
    with pytest.raises(ValueError, match=f"the folder '{blocker / 'sub'}' does not exist"):
        RerunProcess(f"save:{blocker / 'sub' / 'x.rrd'}")


def test_the_real_time_runner_drives_two_loops_over_the_bus(tmp_path: Path) -> None:
    channel = unique_channel("rt")
    gw_bus = can.Bus(interface="virtual", channel=channel)
    node_bus = can.Bus(interface="virtual", channel=channel)
    plan = GatewayPlan(
        service=ServiceConfig(test_every_s=None),
        fleet=[NodeConfig(k, k + 1, seed=k) for k in range(2)],
        loops=LoopConfig(),
    )
    gw = Gateway(
        GatewaySettings(spool_dir=tmp_path / "spool"), plan, clock=SystemClock(), backend=None,
        buses=(gw_bus, node_bus),
    )  # fmt: skip
    nodes, loops = gw.nodes, gw.loops
    assert loops is not None
    # Run until both loops have controlled 1,000 samples, not for a fixed wall time: a loaded
    # machine slows the run down but must not change what it checks. The time bound only stops a
    # runner that never gets there.
    t_end = time.monotonic() + 120.0
    stall = [0.0, time.monotonic()]  # the runner's longest gap between two turns [s], its last turn

    def done() -> bool:
        now = time.monotonic()
        stall[0] = max(stall[0], now - stall[1]) if any(n.controlled_samples for n in nodes) else 0.0
        stall[1] = now
        return all(n.controlled_samples >= 1000 for n in nodes) or now > t_end

    try:
        gw.run(done)
    finally:
        gw.close()
        gw_bus.shutdown()
        node_bus.shutdown()
    summaries = loops.summaries()
    assert set(summaries) == {"EMA-0001", "EMA-0002"}
    for n in nodes:
        assert n.controlled_samples > 800
        # never a demand time-out, unless the host froze the whole process (nodes included) for
        # longer than the drive's 100 ms watchdog, when cutting out is the drive's right answer
        assert n.fault_bits == 0 or stall[0] > 0.09, f"longest stall {1e3 * stall[0]:.0f} ms"
    assert all(s.steps > 800 for s in summaries.values())
    assert threading.active_count() >= 1


def test_a_sensor_fault_option_means_what_the_same_fault_means_in_a_scenario() -> None:
    from actuator.control import parse_scenario
    from ema.gateway_options import _sensor_fault

    for kind in ("gain", "bias", "loss"):
        _, fault = _sensor_fault(f"node=0,sensor=current,kind={kind},start=1,end=2")
        (same,) = parse_scenario(
            {"fault": [{"sensor": "current", "kind": kind, "start_s": 1.0, "end_s": 2.0}]}
        ).faults
        assert fault == same  # a gain without a magnitude is a factor of 1 in both, not a loss
