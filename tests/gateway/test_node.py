"""Simulated nodes back to back with a plain bus: every field of every frame checked.

Oracles: `actuator.model.simulate.simulate` (the same common model, stepped at once by scipy), the
closed-form steady state of the current loop, the node's configuration (identity, constants),
`PerturbationDesign.input` (the excitation), and the health stories' formulas.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import can
import numpy as np
import pytest

from actuator.identification.perturbation import PerturbationDesign, split_seed
from actuator.model.drive import SensorFault
from actuator.model.params import REFERENCE, Constants, DriveLimits
from actuator.model.simulate import simulate
from gateway.can import protocol as wire
from gateway.can.protocol import Protocol
from gateway.sim import NodeConfig, NodeHost, SimulatedNode
from gateway.sim.plant import CurrentDemand, ModelPlant, VoltageDemand
from gateway.sim.stories import FrictionGrowth, Healthy, WindingDegradation, parse_story
from tests.gateway.conftest import quiet_node, unique_channel

PROTO = Protocol.load()


class BackToBack:
    """A NodeHost on one virtual bus and a bare 'gateway' bus on the same channel."""

    def __init__(self, nodes: list[NodeConfig]) -> None:
        ch = unique_channel("b2b")
        self.node_bus = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
        self.gw = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
        self.nodes = [SimulatedNode(c, PROTO) for c in nodes]
        self.host = NodeHost(self.node_bus, self.nodes, PROTO)
        self.t = 0.0

    def send(self, payload: wire.Payload, node: int | None) -> None:
        self.gw.send(PROTO.encode(payload, node, timestamp=self.t))

    def run(self, seconds: float, dt: float = 0.005) -> list[wire.Decoded]:
        out = []
        end = self.t + seconds
        while self.t < end - 1e-12:
            self.t += dt
            self.host.poll(self.t)
            while (m := self.gw.recv(timeout=0.0)) is not None:
                d = PROTO.decode(m)
                assert d is not None
                out.append(d)
        return out

    def close(self) -> None:
        self.node_bus.shutdown()
        self.gw.shutdown()


@pytest.fixture
def b2b() -> Iterator[list[BackToBack]]:
    made: list[BackToBack] = []
    yield made
    for b in made:
        b.close()


def _of(frames: list[wire.Decoded], cls: type) -> list[wire.Decoded]:
    return [f for f in frames if isinstance(f.payload, cls)]


def test_model_plant_reproduces_the_simulator_exactly() -> None:
    rng = np.random.default_rng(4)
    u = 2.0 + rng.standard_normal(3000)
    for coulomb in (0.0, 0.004):
        plant = ModelPlant(REFERENCE, coulomb_nm=coulomb)
        states = []
        for v in u:
            s = plant.state
            states.append((s.i, s.w, s.x))
            plant.step(VoltageDemand(float(v)), 1e-3)
        ref = simulate(REFERENCE, u, 1000.0, coulomb_nm=coulomb)
        got = np.asarray(states).T
        for row, want in zip(got, (ref.i_true, ref.w_true, ref.x_true), strict=True):
            np.testing.assert_allclose(row, want, rtol=1e-9, atol=1e-12)


def test_current_demand_settles_on_the_demand_and_the_steady_speed() -> None:
    plant = ModelPlant(REFERENCE)
    for _ in range(3000):  # 3 s: nine mechanical time constants J/D
        plant.step(CurrentDemand(2.0), 1e-3)
    s = plant.state
    assert abs(s.i - 2.0) < 1e-3
    w_ss = REFERENCE.Kt * 2.0 / REFERENCE.D  # torque balance Kt i = D w
    assert s.w == pytest.approx(w_ss, rel=2e-3)
    for _ in range(100):  # above the limit the drive clamps
        plant.step(CurrentDemand(50.0), 1e-3)
    assert plant.state.i <= 10.0 + 1e-12


def test_identity_constants_and_heartbeat_carry_the_configuration(b2b: list[BackToBack]) -> None:
    cfg = NodeConfig(
        node_id=9,
        serial_number=4711,
        constants=Constants(amplifier_gain=2.5, gear_ratio=12.0, screw_lead_m=0.004),
        limits=DriveLimits(supply_v=48.0, current_limit_a=20.0),
        known_ke=0.0512,
        known_j=1.1e-4,
        control_rate_hz=500.0,
    )
    b = BackToBack([cfg])
    b2b.append(b)
    frames = b.run(0.5)
    (ident,) = _of(frames, wire.Identity)
    (const,) = _of(frames, wire.Constants)
    (known,) = _of(frames, wire.KnownParameters)
    assert ident.node == const.node == known.node == 9
    assert ident.payload == wire.Identity(4711, 2, 48.0, 20.0, 500.0)
    assert known.payload == wire.KnownParameters(known_kt=0.0, known_j=pytest.approx(1.1e-4, abs=5e-11))
    c = const.payload
    assert isinstance(c, wire.Constants)
    assert (c.amplifier_gain, c.gear_ratio) == (2.5, 12.0)
    assert c.screw_lead == pytest.approx(0.004, abs=5e-7) and c.known_ke == pytest.approx(0.0512, abs=5e-6)
    beats = _of(frames, wire.Heartbeat)
    assert [f.payload.counter for f in beats] == list(range(len(beats)))  # type: ignore[union-attr]
    assert 5 <= len(beats) <= 6  # 10 Hz over 0.5 s
    hb = beats[-1].payload
    assert hb == wire.Heartbeat(int(wire.NodeMode.OFF), 1, 0, len(beats) - 1, 0, 0)
    # the gateway asks again: the node answers its identity once more
    b.send(wire.GatewayHeartbeat(0, identify_request=1), None)
    assert len(_of(b.run(0.05), wire.Identity)) == 1


def test_a_test_streams_every_sample_in_order_on_the_model(b2b: list[BackToBack]) -> None:
    b = BackToBack([quiet_node(3)])
    b2b.append(b)
    b.run(0.2)
    cmd = wire.TestCommand(int(wire.Command.START), 0, 321, 1.0, 1000.0, 2.0, 100.0, 2.0)
    b.send(cmd, 3)
    frames = b.run(1.2)
    data = [f.payload for f in _of(frames, wire.TestData)]
    (end,) = [f.payload for f in _of(frames, wire.TestEnd)]
    assert isinstance(end, wire.TestEnd)
    assert end == wire.TestEnd(int(wire.TestResult.COMPLETE), 0, 1000, 321, 0.0)
    assert [d.sequence for d in data] == [k % 256 for k in range(1000)]  # type: ignore[union-attr]
    u = np.array([d.voltage for d in data])  # type: ignore[union-attr]
    design = PerturbationDesign("noise", 2.0, 100.0, 2.0)
    want_u = 0.0125 * np.round(design.input(1000, 1000.0, split_seed(321)[0]) / 0.0125)
    np.testing.assert_allclose(u, want_u, atol=1e-9)
    ref = simulate(REFERENCE, u, 1000.0)  # exact sensors: the stream is the truth, rounded
    for name, truth, step in (("current", ref.i_true, 0.005), ("speed", ref.w_true, 0.25)):
        got = np.array([getattr(d, name) for d in data])
        assert np.max(np.abs(got - truth)) <= step / 2 + 1e-9, name
    x = np.array([d.position for d in data])  # type: ignore[union-attr]
    assert np.max(np.abs(x - ref.x_true)) <= 0.5e-6 / 2 + 1e-12
    hb = [f.payload for f in _of(frames, wire.Heartbeat)]
    assert wire.NodeMode.TESTING in {h.mode for h in hb}  # type: ignore[union-attr]
    assert b.nodes[0].tests_run == 1 and b.nodes[0].last_test is not None


def test_busy_bad_parameters_and_abort(b2b: list[BackToBack]) -> None:
    b = BackToBack([quiet_node(0), quiet_node(1)])
    b2b.append(b)
    b.run(0.2)
    b.send(wire.TestCommand(int(wire.Command.START), 0, 1, 1.0, 1000.0, 2.0, 500.0, 2.0), 0)  # at Nyquist
    b.send(wire.ControlDemand(int(wire.DemandMode.VOLTAGE), 0, voltage_demand=1.0), 1)
    frames = b.run(0.01)
    b.send(wire.TestCommand(int(wire.Command.START), 0, 2, 1.0, 1000.0, 2.0, 100.0, 2.0), 1)  # busy
    ends = {f.node: f.payload for f in _of(frames + b.run(0.02), wire.TestEnd)}
    assert ends[0].result == wire.TestResult.BAD_PARAMETERS  # type: ignore[union-attr]
    assert ends[1].result == wire.TestResult.BUSY and ends[1].samples == 0  # type: ignore[union-attr]
    b.run(1.0)  # node 1's demands stopped: it turned itself off, then came to rest
    b.send(wire.TestCommand(int(wire.Command.START), 0, 3, 1.0, 1000.0, 2.0, 100.0, 2.0), 1)
    b.run(0.3)
    b.send(wire.TestCommand(int(wire.Command.ABORT)), 1)
    ends2 = [f.payload for f in _of(b.run(0.05), wire.TestEnd)]
    assert len(ends2) == 1 and ends2[0].result == wire.TestResult.ABORTED  # type: ignore[union-attr]
    assert 290 <= ends2[0].samples <= 310  # type: ignore[union-attr]


def test_voltage_mode_feedback_at_the_control_rate_and_the_demand_watchdog(b2b: list[BackToBack]) -> None:
    b = BackToBack([quiet_node(2)])
    b2b.append(b)
    b.run(0.1)
    frames: list[wire.Decoded] = []
    for k in range(100):  # 0.5 s of demands at 200 Hz
        b.send(wire.ControlDemand(int(wire.DemandMode.VOLTAGE), k % 256, voltage_demand=3.0), 2)
        frames += b.run(0.005, dt=0.005)
    fb = [f.payload for f in _of(frames, wire.Feedback)]
    assert 495 <= len(fb) <= 501  # 1 kHz
    first = fb[0].counter  # type: ignore[union-attr]
    # the control clock's sample index: +1 per sample, from where the clock stood at the first
    assert [f.counter for f in fb] == [(first + k) % 256 for k in range(len(fb))]  # type: ignore[union-attr]
    w_ss = REFERENCE.Kt * 3.0 / (REFERENCE.R * REFERENCE.D + REFERENCE.Kt * REFERENCE.Ke)
    assert fb[-1].speed == pytest.approx(w_ss * (1 - math.exp(-0.5 / 0.0357)), rel=0.05)  # type: ignore[union-attr]
    later = b.run(0.5)
    hb = [f.payload for f in _of(later, wire.Heartbeat)]
    assert hb[-1].mode == wire.NodeMode.OFF  # type: ignore[union-attr]
    assert hb[-1].fault_bits & wire.FAULT_DEMAND_TIMEOUT  # type: ignore[union-attr]
    assert len(_of(later, wire.Feedback)) <= 101  # at most the 100 ms of grace


def test_health_stories_age_the_true_parameters() -> None:
    assert Healthy().params_at(100.0) == REFERENCE
    f = FrictionGrowth(REFERENCE, percent_per_day=2.0, onset_days=5.0)
    assert f.params_at(4.0).D == REFERENCE.D
    assert f.params_at(15.0).D == pytest.approx(REFERENCE.D * 1.2)
    w = WindingDegradation(REFERENCE)
    p10 = w.params_at(10.0)
    assert p10.R == pytest.approx(1.13 * REFERENCE.R) and p10.L == pytest.approx(1.2 * REFERENCE.L)
    assert p10.D == REFERENCE.D
    assert parse_story("friction:3").params_at(1.0).D == pytest.approx(1.03 * REFERENCE.D)
    with pytest.raises(ValueError, match="use healthy, friction"):
        parse_story("rust")


def test_a_node_tests_with_its_parameters_of_the_day(b2b: list[BackToBack]) -> None:
    story = FrictionGrowth(REFERENCE, percent_per_day=10.0)
    b = BackToBack([quiet_node(0, story=story, ageing_rate=86400.0)])  # a day per second
    b2b.append(b)
    b.run(2.0)
    b.send(wire.TestCommand(int(wire.Command.START), 0, 5, 0.5, 1000.0, 2.0, 100.0, 2.0), 0)
    b.run(0.6)
    trace = b.nodes[0].last_test
    assert trace is not None
    assert trace.params.D == pytest.approx(REFERENCE.D * (1 + 0.10 * 2.0), rel=0.02)


def test_a_sensor_fault_shows_in_the_stream(b2b: list[BackToBack]) -> None:
    fault = SensorFault("velocity", "loss", start_s=0.5, end_s=0.7)
    b = BackToBack([quiet_node(0, faults=(fault,))])
    b2b.append(b)
    b.run(0.2)  # the test starts at node time 0.2 s
    b.send(wire.TestCommand(int(wire.Command.START), 0, 5, 1.0, 1000.0, 2.0, 100.0, 2.0), 0)
    data = [f.payload for f in _of(b.run(1.1), wire.TestData)]
    trace = b.nodes[0].last_test
    assert trace is not None
    w = np.array([d.speed for d in data])  # type: ignore[union-attr]
    t = 0.2 + np.arange(w.size) / 1000.0
    lost = (t >= 0.5 - 1e-9) & (t < 0.7 - 1e-9)
    assert np.all(w[lost] == 0.0) and lost.sum() in (199, 200, 201)
    assert np.all(np.abs(w[~lost] - trace.w_true[~lost]) <= 0.125 + 1e-9)
    assert np.min(trace.w_true[lost]) > 10.0  # the shaft kept turning: only the reading was lost


def test_go_silent_stops_every_frame_and_the_node_comes_back_with_its_identity(
    b2b: list[BackToBack],
) -> None:
    b = BackToBack([quiet_node(4)])
    b2b.append(b)
    b.run(0.5)
    b.nodes[0].go_silent(until=b.t + 1.0)
    assert b.run(0.9) == []
    back = b.run(0.3)
    assert _of(back, wire.Identity) and _of(back, wire.Heartbeat)


def test_a_fleet_can_start_old() -> None:
    from gateway.sim.fleet import simulated_fleet, unit_params

    (cfg,) = simulated_fleet(1, seed=5, stories=["friction:2"], age_days=10.0)
    node = SimulatedNode(cfg, PROTO)
    assert node.age_days == 10.0
    assert node.params.D == pytest.approx(unit_params(0, 5).D * 1.2)
    with pytest.raises(ValueError, match="the start age cannot be negative"):
        simulated_fleet(1, age_days=-1.0)


@pytest.mark.parametrize(
    ("signal", "duration", "rate", "amplitude", "bandwidth", "problem"),
    [
        (0, 1.0, 1000.0, 2.0, 100.0, None),
        (1, 1.0, 1000.0, 2.0, 100.0, None),
        (2, 1.0, 1000.0, 2.0, 100.0, "signal 2 is reserved (0 noise, 1 PRBS)"),
        (0, 1.0, 49.0, 2.0, 10.0, "sample rate 49 Hz outside 50-4095 Hz"),
        (0, 0.01, 50.0, 2.0, 10.0, "0 samples (duration x rate) outside 10-65535"),
        (0, 10.0, 4095.0, 2.0, 100.0, None),  # 40950 samples: within 65535
        (0, 1.0, 1000.0, 2.0, 500.0, "bandwidth 500 Hz must lie between 0 and 500 Hz"),
        (0, 1.0, 1000.0, 2.0, 0.0, "bandwidth 0 Hz must lie between 0 and 500 Hz"),
        (0, 1.0, 1000.0, 0.0, 100.0, "amplitude must be positive"),
    ],
)
def test_the_bad_parameters_rules_of_docs_gateway(
    signal: int, duration: float, rate: float, amplitude: float, bandwidth: float, problem: str | None
) -> None:
    """The rules docs/gateway.md gives for TestEnd BadParameters, as the simulated node applies them."""
    from gateway.sim.node import _bad_parameters

    cmd = wire.TestCommand(int(wire.Command.START), signal, 1, duration, rate, amplitude, bandwidth, 0.0)
    assert _bad_parameters(cmd) == problem
