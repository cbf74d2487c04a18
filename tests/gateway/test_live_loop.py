"""The live position loop over CAN (gateway.control.loops with the service, the runner and simulated nodes).

Everything runs on simulated time through `gateway.runtime.run_simulated`, the runner ``ema gateway
--sim-time`` uses: the nodes' feedback and the gateway's demands cross a virtual CAN bus as frames.
Oracles: the design's predicted step response (`actuator.control.pip`), a fault-free twin run with the same
seeds, the node's own count of late demands, and the estimates the backend stored.
"""

from __future__ import annotations

import logging
import math
import os
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

os.environ.setdefault("RERUN_ANALYTICS", "0")

import numpy as np
import pytest

from actuator.control import Setpoint
from actuator.control.loop import LoopOutput, design_from_estimate
from actuator.control.pip import step_metrics
from actuator.model.drive import SensorFault
from actuator.model.params import PARAMETER_NAMES, REFERENCE, REFERENCE_CONSTANTS, REFERENCE_LIMITS
from gateway.app import Gateway, GatewayPlan
from gateway.can import TestPlan
from gateway.can.protocol import Protocol
from gateway.clock import SimClock
from gateway.control import Estimate, LoopConfig, LoopTiming, parse_selection
from gateway.control.timing import LATENESS_BIN_S
from gateway.service import ServiceConfig
from gateway.service.uploader import Backend
from gateway.settings import GatewaySettings
from gateway.sim import NodeConfig, SimulatedNode
from gateway.sim.stories import Healthy
from tests.gateway.conftest import LiveBackend, unique_channel

STEP_M = 1e-3
DESIGN_OVERSHOOT_PCT = 16.3


class Steps:
    """A view that keeps every control step (a `gateway.control.LoopView`)."""

    def __init__(self) -> None:
        self.rows: dict[str, list[tuple[float, ...]]] = {}
        self.events: list[tuple[str, str]] = []

    def add_actuator(self, actuator: str) -> None:
        self.rows.setdefault(actuator, [])

    def record(
        self, actuator: str, t: float, x_demand: float, reading: tuple[float, float, float], out: LoopOutput
    ) -> None:
        f = out.fdia
        self.rows[actuator].append(
            (
                t,
                x_demand,
                *reading,
                f.x_used,
                f.w_used,
                out.i_demand,
                f.fault_current,
                f.fault_velocity,
                f.fault_position,
            )
        )

    def record_timing(
        self, actuator: str, t: float, period_s: float, lateness_s: float, compute_s: float
    ) -> None:
        pass

    def event(self, actuator: str, t: float, text: str, level: str = "INFO") -> None:
        self.events.append((actuator, text))

    def columns(self, actuator: str = "EMA-0001") -> dict[str, np.ndarray]:
        a = np.array(self.rows[actuator])
        names = ("t", "x_d", "i", "w", "x", "x_used", "w_used", "i_d", "f_i", "f_w", "f_x")
        return {n: a[:, k] for k, n in enumerate(names)}


class FixedEstimates:
    """An estimate source whose answer the test sets."""

    def __init__(self) -> None:
        self.estimate: Estimate | None = None
        self.asked = 0

    def latest_estimate(self, actuator_id: str) -> Estimate | None:
        self.asked += 1
        return self.estimate


class LoopRig:
    """Simulated nodes, the service with live loops, on one virtual bus and simulated time."""

    def __init__(
        self,
        tmp: Path,
        nodes: list[NodeConfig],
        *,
        config: LoopConfig | None = None,
        service: ServiceConfig | None = None,
        estimates: Any = None,
        backend: Backend | None = None,
    ) -> None:
        self.clock = SimClock(datetime(2026, 6, 1, tzinfo=UTC))
        self.view = Steps()
        self.gateway = Gateway(
            GatewaySettings(
                can_interface="virtual", can_channel=unique_channel("loop"), spool_dir=tmp / "spool"
            ),
            GatewayPlan(
                service=service or ServiceConfig(test_every_s=None),
                fleet=nodes,
                loops=config or LoopConfig(),
                sim_time=True,
            ),
            clock=self.clock,
            backend=backend,
            view=self.view,
            estimates=estimates,
        )
        gw = self.gateway
        self.proto, self.gw_bus, self.node_bus = gw.proto, gw.bus, gw.node_bus
        assert gw.host is not None and gw.loops is not None
        self.host, self.loops, self.service = gw.host, gw.loops, gw.service
        self.nodes = {n.node_id: n for n in gw.nodes}

    def run(self, seconds: float, until: Callable[[], bool] | None = None) -> None:
        self.gateway.run(until or (lambda: False), max_s=seconds)

    def close(self) -> None:
        self.gateway.close()


@pytest.fixture
def rigs(tmp_path: Path) -> Any:
    made: list[LoopRig] = []

    def make(nodes: list[NodeConfig], **kw: Any) -> LoopRig:
        r = LoopRig(tmp_path / f"rig{len(made)}", nodes, **kw)
        made.append(r)
        return r

    yield make
    for r in made:
        r.close()


def node(k: int = 0, **kw: Any) -> NodeConfig:
    return NodeConfig(node_id=k, serial_number=k + 1, story=kw.pop("story", Healthy(REFERENCE)), seed=k, **kw)


def first_step(c: dict[str, np.ndarray]) -> tuple[float, float, float]:
    """Overshoot [%], 2 % settling time [s] and final error [m] of the first 1 mm step (t from its start)."""
    t = c["t"] - c["t"][0]
    up = t < 2.0 - 1e-9
    overshoot, settling = step_metrics(t[up], c["x"][up], STEP_M)
    final = float(np.mean(c["x"][(t > 1.7) & up])) - STEP_M
    return overshoot, settling, final


def test_the_step_response_over_can_is_the_designed_one(rigs: Any) -> None:
    rig = rigs([node()])
    rig.run(4.0)
    c = rig.view.columns()
    lp = rig.loops.loops[0]
    assert lp.design is not None and lp.design_from == "nameplate"
    overshoot, settling, final = first_step(c)
    assert overshoot == pytest.approx(DESIGN_OVERSHOOT_PCT, abs=2.0)
    assert settling == pytest.approx(lp.design.pip.settling_s, rel=0.15)
    assert abs(final) < 2e-6  # zero steady-state error, within twice the position noise (1 um)
    assert np.all(np.abs(c["i_d"]) <= REFERENCE_LIMITS.current_limit_a)
    n = rig.nodes[0]
    assert n.controlled_samples > 3900 and n.late_demands == 0  # every demand before its next sample
    s = rig.loops.summaries()["EMA-0001"]
    assert s.missed == 0 and s.steps == len(c["t"])
    assert s.period_mean == pytest.approx(1e-3, rel=1e-6)
    assert not (c["f_i"].any() or c["f_w"].any() or c["f_x"].any())  # no false flags
    assert lp.health is not None and lp.health.episodes == 0  # a loop that keeps its period


def test_a_speed_sensor_loss_is_flagged_and_accommodated_over_can(rigs: Any) -> None:
    """Fig. 6/7 over the bus: speed lost from 2.8 s to 7.4 s of the node's time, 0.25 mm steps."""
    config = LoopConfig(setpoint=Setpoint("steps", 0.25e-3, 4.0))
    loss = SensorFault("velocity", "loss", 2.8, 7.4)
    healthy = rigs([node()], config=config)
    faulty = rigs([node(faults=(loss,))], config=config)
    for r in (healthy, faulty):
        r.run(10.0)
    h, f = healthy.view.columns(), faulty.view.columns()
    boot = faulty.nodes[0].boot_at + faulty.clock.start.timestamp() - faulty.loops._t0
    tn = f["t"] - boot  # node time of each step
    # observable: the first faulty sample whose true speed (the twin's reading) is over 5 sigma
    observable = tn[(tn >= 2.8) & (tn < 7.4) & (np.abs(h["w"]) > 5.0)][0]
    raised = tn[f["f_w"] > 0][0]
    # a loss reads exactly 0: the frozen-reading test may see it before it is observable
    assert 2.8 <= raised and raised - observable <= 0.020
    assert not (f["f_i"].any() or f["f_x"].any())  # the speed sensor, and only it
    cleared = tn[(tn > raised) & (f["f_w"] == 0)][0]
    assert 7.4 <= cleared <= 7.5
    rms = [float(np.sqrt(np.mean((c["x"] - c["x_d"]) ** 2))) for c in (h, f)]
    assert rms[1] <= 1.25 * rms[0]
    assert faulty.nodes[0].late_demands == 0
    h = faulty.loops.loops[0].health
    assert h is not None and h.episodes == 0  # a sensor fault is not a timing fault


def test_the_loop_hands_the_actuator_over_for_a_test_and_takes_it_back(rigs: Any) -> None:
    plan = TestPlan(duration_s=1.0)
    rig = rigs([node()], service=ServiceConfig(plan=plan, test_every_s=6.0, first_test_after_s=2.0))
    rig.run(12.0)
    texts = [t for _, t in rig.view.events]
    assert sum("released: a perturbation test is due" in t for t in texts) == 2
    assert sum(t.startswith("loop engaged") for t in texts) == 3
    assert len(rig.service.records) == 2  # the tests ran open loop and were captured whole
    for r in rig.service.records:
        u, i = np.asarray(r["signals"]["u"]), np.asarray(r["signals"]["i"])
        assert len(u) == len(i) == 1000 and np.std(u) > 1.0  # a whole record of the excitation
    c = rig.view.columns()
    assert not (c["f_i"].any() or c["f_w"].any() or c["f_x"].any())
    # after the last test the loop brought the actuator home and tracks the profile again
    last = rig.loops.loops[0]
    assert last.state == "running"
    t = c["t"]
    tail = t > t[-1] - 0.3
    assert np.max(np.abs(c["x"][tail] - c["x_d"][tail])) < 0.2e-3
    assert rig.nodes[0].late_demands == 0


def test_the_loop_redesigns_when_the_backend_estimate_changes(rigs: Any, caplog: Any) -> None:
    source = FixedEstimates()
    rig = rigs([node(story=Healthy(REFERENCE.scaled(D=1.3, J=1.3)))], estimates=source)
    rig.run(1.0)
    lp = rig.loops.loops[0]
    assert lp.design_from == "nameplate" and source.asked >= 1
    true = REFERENCE.scaled(D=1.3, J=1.3)
    params = {k: getattr(true, k) for k in PARAMETER_NAMES}
    std = {k: 0.002 * v for k, v in params.items()}
    source.estimate = Estimate("uid-a", params, std)
    with caplog.at_level(logging.INFO, logger="gateway"):
        rig.run(6.0)
    assert lp.design_from == "uid-a"
    assert lp.step is not None and lp.design is not None
    expected = design_from_estimate(params, std, constants=REFERENCE_CONSTANTS, limits=REFERENCE_LIMITS)
    np.testing.assert_allclose(lp.design.pip.gains, expected.pip.gains, rtol=1e-12)
    np.testing.assert_allclose(lp.step.pip.design.gains, expected.pip.gains, rtol=1e-12)
    assert sum("re-designed from test uid-a" in r.getMessage() for r in caplog.records) == 1  # once
    # a non-physical estimate is refused with a warning and the running design stays
    source.estimate = Estimate("uid-b", {**params, "R": -1.0}, std)
    with caplog.at_level(logging.WARNING, logger="gateway"):
        rig.run(6.0)
    assert lp.design_from == "uid-a"
    assert any("cannot design the loop of EMA-0001" in r.getMessage() for r in caplog.records)
    c = rig.view.columns()
    assert not (c["f_i"].any() or c["f_w"].any() or c["f_x"].any())


def test_the_loop_redesigns_from_the_backends_own_analysis_of_its_test(
    rigs: Any, backend: LiveBackend
) -> None:
    gw = backend.gateway()
    rig = rigs(
        [node(story=Healthy(REFERENCE.scaled(D=1.3, J=1.3)))],
        service=ServiceConfig(plan=TestPlan(duration_s=4.0), test_every_s=3600.0, first_test_after_s=0.0),
        estimates=gw,
        backend=gw,
        config=LoopConfig(estimate_poll_s=1.0),
    )
    lp: Any = None

    def redesigned() -> bool:
        nonlocal lp
        lp = rig.loops.loops.get(0)
        return lp is not None and lp.design_from not in ("nameplate", "") and lp.state == "running"

    rig.run(40.0, until=redesigned)
    gw.close()
    assert redesigned(), "the loop never re-designed from the backend's estimate"
    with backend.client("viewer") as c:
        stored = c.get(f"/tests/{lp.design_from}").json()["analysis"]
    assert stored["accepted"]
    for k in PARAMETER_NAMES:
        assert getattr(lp.design.params, k) == pytest.approx(stored["parameters"][k], rel=1e-12)
    assert lp.design.params.J == pytest.approx(1.3 * REFERENCE.J, rel=0.05)  # the plant's own J


def test_a_silent_node_stops_its_loop_which_engages_again_when_it_is_back(rigs: Any, caplog: Any) -> None:
    rig = rigs([node()])
    rig.run(1.0)
    lp = rig.loops.loops[0]
    assert lp.state == "running"
    n = rig.nodes[0]
    with caplog.at_level(logging.INFO, logger="gateway"):
        n.go_silent(until=n.t + 0.5)
        rig.run(0.2)
        assert lp.state == "off"
        rig.run(3.0)
    assert lp.state == "running"
    messages = [r.getMessage() for r in caplog.records]
    assert any("no feedback from EMA-0001" in m for m in messages)
    assert sum("loop engaged" in m for m in messages) == 1


def test_the_lateness_histogram_gives_quantiles_within_a_bin_and_counts_misses() -> None:
    rng = np.random.default_rng(3)
    lateness = rng.gamma(2.0, 1.5e-4, 20000)
    timing = LoopTiming(1e-3)
    for x in lateness:
        timing.add(1e-3, float(x), 1e-5, bool(x > 1e-3))
    timing.late_again()
    s = timing.summary()
    assert s.steps == 20000
    assert s.missed == int(np.sum(lateness > 1e-3)) + 1
    assert s.lateness_p50 == pytest.approx(np.quantile(lateness, 0.5), abs=LATENESS_BIN_S)
    assert s.lateness_p99 == pytest.approx(np.quantile(lateness, 0.99), abs=LATENESS_BIN_S)
    assert s.lateness_max == pytest.approx(lateness.max())
    assert s.period_std == pytest.approx(0.0, abs=1e-12) and s.compute_mean == pytest.approx(1e-5)
    assert "missed deadline" in s.describe()


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("all", ("all",)),
        ("EMA-0001, EMA-0012", ("EMA-0001", "EMA-0012")),
        ("0,15", ("0", "15")),
        # 32-bit serial numbers and any id the backend registers (the contract's one rule)
        ("EMA-12345,pump-3", ("EMA-12345", "pump-3")),
    ],
)
def test_closed_loop_selections_parse(text: str, expected: tuple[str, ...]) -> None:
    assert parse_selection(text) == expected


@pytest.mark.parametrize("text", ["", "16", "all,EMA-0001", "EMA/1", "a b", "E" * 65])
def test_bad_closed_loop_selections_are_refused_by_name(text: str) -> None:
    with pytest.raises(ValueError, match="--closed-loop"):
        parse_selection(text)


def test_a_node_counts_the_samples_whose_demand_came_late() -> None:
    proto = Protocol.load()
    n = SimulatedNode(node(), proto)
    from gateway.can import protocol as wire

    def demand(counter: int) -> None:
        msg = proto.encode(wire.ControlDemand(mode=2, counter=counter, current_demand=0.1), 0, timestamp=n.t)
        d = proto.decode(msg)
        assert d is not None
        n.receive(d)

    demand(99)  # answers no feedback: the node has sent none yet
    fb = [m for m in n.advance(0.0105) if (d := proto.decode(m)) and isinstance(d.payload, wire.Feedback)]
    # 11 samples went by with the one demand: each after the first answered no new feedback
    assert len(fb) == 11 and n.controlled_samples == 10 and n.late_demands == 10
    last = proto.decode(fb[-1])
    assert last is not None and isinstance(last.payload, wire.Feedback)
    demand(last.payload.counter)
    n.advance(0.0115)
    assert n.controlled_samples == 11 and n.late_demands == 10  # answered in time


def test_sample_times_follow_the_nodes_control_clock(rigs: Any) -> None:
    rig = rigs([node()])
    rig.run(2.0)
    c = rig.view.columns()
    boot = rig.nodes[0].boot_at + rig.clock.start.timestamp() - rig.loops._t0
    k = (c["t"] - boot) * 1e3
    # on the 1 kHz grid from power-up, no drift (timestamps are UNIX times: 0.2 us resolution)
    assert np.allclose(k, np.round(k), atol=1e-3)
    assert math.isclose(float(np.diff(c["t"]).max()), 1e-3, abs_tol=1e-6)


def test_lost_feedback_frames_restart_the_loop_from_the_readings_without_a_flag(
    rigs: Any, caplog: Any
) -> None:
    rig = rigs([node()])
    tick = rig.service.tick
    lost = 0

    def lossy(frames: Any = ()) -> None:
        nonlocal lost
        kept = []
        for m in frames:
            in_window = 1.0 <= rig.clock.monotonic() < 1.012
            if in_window and m.arbitration_id == rig.proto.message("Feedback", 0).frame_id:
                lost += 1
                continue
            kept.append(m)
        tick(kept)

    rig.service.tick = lossy  # type: ignore[method-assign]
    with caplog.at_level(logging.INFO, logger="gateway"):
        rig.run(4.0)
    assert lost >= 10
    messages = [r.getMessage() for r in caplog.records]
    assert any(f"{lost} feedback sample(s) missing: observers and law start again" in m for m in messages)
    assert sum("loop engaged" in m for m in messages) == 1  # the profile went on
    c = rig.view.columns()
    assert not (c["f_i"].any() or c["f_w"].any() or c["f_x"].any())
    assert rig.loops.loops[0].state == "running" and rig.nodes[0].fault_bits == 0
    tail = c["t"] > c["t"][-1] - 0.3
    assert np.max(np.abs(c["x"][tail] - c["x_d"][tail])) < 0.2e-3


def test_loops_are_handed_over_no_faster_than_test_slots_free_up(rigs: Any) -> None:
    plan = TestPlan(duration_s=0.5)
    rig = rigs(
        [node(k) for k in range(6)],
        service=ServiceConfig(plan=plan, test_every_s=30.0, first_test_after_s=1.0, max_parallel=2),
    )
    tick = rig.service.tick
    widest = 0

    def counted(frames: Any = ()) -> None:
        nonlocal widest
        tick(frames)
        # handed over for a test, or testing (not counting those coming to rest after one)
        waiting = sum(1 for st in rig.service.nodes.values() if st.handed_over or st.capture is not None)
        widest = max(widest, waiting)

    rig.service.tick = counted  # type: ignore[method-assign]
    rig.run(0.9)  # every loop engaged; no test due yet
    assert all(rig.loops.holds(n) for n in rig.nodes)
    widest = 0
    rig.run(10.0)
    assert len(rig.service.records) == 6  # each tested once
    assert widest == 2  # never more actuators handed over than test slots
    assert all(rig.loops.holds(n) for n in rig.nodes)  # and all back in closed loop


def test_an_actuator_named_for_closed_loop_but_not_on_the_bus_is_reported_once(
    rigs: Any, caplog: Any
) -> None:
    rig = rigs([node(0), node(1)], config=LoopConfig(select=("EMA-0002", "EMA-0009", "7")))
    with caplog.at_level(logging.WARNING, logger="gateway"):
        rig.run(8.0)
    said = [r.getMessage() for r in caplog.records if "--closed-loop names" in r.getMessage()]
    assert said == [
        "--closed-loop names EMA-0009, 7, not found on the bus after 5 s (found: EMA-0001, EMA-0002)"
    ]
    assert rig.loops.holds(1) and not rig.loops.holds(0)
