"""Simulated actuator nodes: the common model behind the EMA CAN protocol, on their own clock.

A `SimulatedNode` is what a real actuator's drive electronics would be on the bus: it sends a
heartbeat (10 Hz) and, when asked, its identity and constants; follows voltage or current demands
(with a demand watchdog) and reports feedback at its control rate; runs perturbation tests and
streams them sample by sample. Its true parameters follow a health story (`gateway.sim.stories`) as it
ages, its sensors have noise, ADC rounding and faults (`gateway.sim.plant.Sensors`).

A node is pure: frames in (`receive`), frames out (`advance`), time given by the caller.
`gateway.sim.host.NodeHost` puts several nodes on one python-can bus.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import can
import numpy as np
from numpy.typing import NDArray

from actuator.model.params import (
    PhysicalParams,
)
from gateway.can import TestPlan
from gateway.can import protocol as wire
from gateway.can.protocol import Decoded, Protocol
from gateway.observer import RunObserver
from gateway.sim.config import NodeConfig
from gateway.sim.plant import CurrentDemand, Demand, ModelPlant, Plant, Sensors, VoltageDemand

__all__ = ["SimulatedNode", "TestTrace"]

log = logging.getLogger(__name__)

Array = NDArray[np.float64]

DEMAND_TIMEOUT_S = 0.1  # a node in Voltage/Current mode turns off after this long without a demand
REST_SPEED = 1e-6  # [rad/s] and [A]: below both the shaft is at rest (then it is settled exactly)
MIN_RATE_HZ, MAX_RATE_HZ = 50.0, 4095.0


@dataclass
class TestTrace:
    """What the node did in its last test, before any CAN rounding (an oracle for tests and benches).

    Attributes
    ----------
    params : PhysicalParams
        The true parameters during the test.
    rate_hz : float
        Sample rate [Hz].
    u : ndarray
        Applied amplifier input [V] (already rounded to the protocol's step).
    i_true, w_true, x_true : ndarray
        True states at the samples.
    i, w, x : ndarray
        Sensor readings at the samples.
    """

    __test__ = False
    params: PhysicalParams
    rate_hz: float
    u: Array
    i_true: Array
    w_true: Array
    x_true: Array
    i: Array
    w: Array
    x: Array


@dataclass
class _Test:
    command: wire.TestCommand
    n: int
    u: Array
    t0: float
    x0: float
    clipped: int = 0
    k: int = 0
    trace: list[list[float]] = field(default_factory=lambda: [[] for _ in range(6)])


class SimulatedNode:
    """One simulated actuator speaking the EMA protocol.

    Parameters
    ----------
    config : NodeConfig
        The actuator.
    protocol : Protocol
        The protocol (from ``gateway/ema.dbc``).
    boot_at : float
        Time at power-up [s, the caller's clock].
    plant : Plant, optional
        Its physics (default: a `ModelPlant` of the story's parameters at power-up).
    """

    def __init__(
        self,
        config: NodeConfig,
        protocol: Protocol,
        boot_at: float = 0.0,
        plant: Plant | None = None,
        observer: RunObserver | None = None,
    ) -> None:
        self.config = config
        self.observer = observer  # told of every sample (measurement only)
        self.proto = protocol
        self.node_id = config.node_id
        self.boot_at = boot_at
        self.t = boot_at
        self.params = config.story.params_at(config.age_days)
        self.plant: Plant = plant or ModelPlant(
            self.params, constants=config.constants, limits=config.limits, coulomb_nm=config.coulomb_nm
        )
        self.sensors = Sensors(config.noise, config.quantisation, config.faults, config.seed)
        self.mode = wire.NodeMode.OFF
        self.fault_bits = 0
        self.tests_run = 0
        self.last_test: TestTrace | None = None
        self.controlled_samples = 0  # samples stepped in Voltage/Current mode
        self.late_demands = 0  # of those, samples whose demand did not answer the last feedback
        self._demand: Demand = VoltageDemand(0.0)
        self._last_demand_t = boot_at
        self._settled = True
        self._test: _Test | None = None
        self._hb_counter = 0
        self._next_hb = boot_at
        self._next_step = boot_at
        self._k = 0  # index of the next sample on the node's free-running control clock
        self._demand_counter = -1
        self._fb_last: int | None = None
        self._silent_until = -np.inf
        self._away = False
        self._fault_clears_at = np.inf
        self._out: list[can.Message] = []
        self._limits: dict[tuple[str, str], tuple[float, float]] = {}
        self._temperature_rng = np.random.default_rng([config.seed, 13])
        self._send_identity()

    # --- inputs -------------------------------------------------------------------------------

    def receive(self, frame: Decoded) -> None:
        """Act on a frame from the gateway (others are ignored), at the node's present time."""
        payload = frame.payload
        if self.silent:
            return
        if isinstance(payload, wire.GatewayHeartbeat):
            if payload.identify_request:
                self._send_identity()
        elif isinstance(payload, wire.TestCommand):
            self._on_test_command(payload)
        elif isinstance(payload, wire.ControlDemand):
            self._on_demand(payload)

    def go_silent(self, until: float) -> None:
        """Stop transmitting until time ``until`` [s], as a node that lost power or its bus.

        A test in progress is lost (no TestEnd); the node comes back with a fresh identity.
        """
        self._silent_until = until
        self._away = True
        if self._test is not None:
            self._test = None
            self.mode = wire.NodeMode.OFF
            self._demand = VoltageDemand(0.0)

    def inject_drive_fault(self, clears_after_s: float = 1.0) -> None:
        """A drive fault now: a test in progress ends with DriveFault; fault bit 7 for a while."""
        self.fault_bits |= wire.FAULT_INTERNAL
        self._fault_clears_at = self.t + clears_after_s
        if self._test is not None:
            self._end_test(wire.TestResult.DRIVE_FAULT)

    @property
    def silent(self) -> bool:
        """Whether the node is off the bus now."""
        return self.t < self._silent_until

    @property
    def at_rest(self) -> bool:
        """Drive off and shaft settled: a test may start."""
        return self.mode == wire.NodeMode.OFF and self._settled

    @property
    def age_days(self) -> float:
        """Age now [days]."""
        c = self.config
        return c.age_days + c.ageing_rate * (self.t - self.boot_at) / 86400.0

    # --- time ---------------------------------------------------------------------------------

    def next_event(self) -> float:
        """When the node next has something to do (a sample or a heartbeat) [s]."""
        stepping = not self._settled or self.mode != wire.NodeMode.OFF
        return min(self._next_hb, self._next_step) if stepping else self._next_hb

    def advance(self, until: float) -> list[can.Message]:
        """Run the node up to time ``until`` [s]; returns the frames it sent, in time order."""
        while True:
            stepping = not self._settled or self.mode != wire.NodeMode.OFF
            t_next = self.next_event()
            if t_next > until:
                break
            self.t = t_next
            self._check_back()
            if stepping and t_next >= self._next_step:
                if self.observer is None:
                    self._step()
                else:
                    self._observed_step(self.observer)
            if t_next >= self._next_hb:
                self._heartbeat()
        self.t = max(self.t, until)
        self._check_back()
        out, self._out = self._out, []
        if self.silent:
            return []
        return out

    def _check_back(self) -> None:
        if self._away and not self.silent:
            self._away = False
            self._send_identity()  # back on the bus: as after power-up

    def _emit(self, payload: wire.Payload, check: bool = True) -> None:
        if not self.silent:
            self._out.append(self.proto.encode(payload, self.node_id, timestamp=self.t, check=check))

    def _heartbeat(self) -> None:
        if self.t >= self._fault_clears_at:
            self.fault_bits &= ~wire.FAULT_INTERNAL
            self._fault_clears_at = np.inf
        self._emit(
            wire.Heartbeat(
                mode=int(self.mode),
                at_rest=int(self.at_rest),
                fault_bits=self.fault_bits,
                counter=self._hb_counter,
                tests_run=self.tests_run % 65536,
                uptime=int(self.t - self.boot_at) % (1 << 24),
            )
        )
        if self.config.thermal is not None and self._hb_counter % 10 == 0:
            self._send_temperature()  # 1 Hz at the default 10 Hz heartbeat
        self._hb_counter = (self._hb_counter + 1) % 256
        self._next_hb += self.config.heartbeat_period_s

    def _observed_step(self, observer: RunObserver) -> None:
        timed_out, late = self.fault_bits & wire.FAULT_DEMAND_TIMEOUT, self.late_demands
        self._step()
        now_timed_out = bool(self.fault_bits & wire.FAULT_DEMAND_TIMEOUT) and not timed_out
        observer.node_sample(self.node_id, self.t, now_timed_out, self.late_demands != late)
        observer.checkpoint("node")

    def _step(self) -> None:
        if self._test is not None:
            self._test_sample(self._test)
            return
        dt = 1.0 / self.config.control_rate_hz
        if self.mode in (wire.NodeMode.VOLTAGE, wire.NodeMode.CURRENT):
            if self.t - self._last_demand_t > DEMAND_TIMEOUT_S:
                log.info("node %d: no demand for %.0f ms: drive off", self.node_id, 1e3 * DEMAND_TIMEOUT_S)
                self.fault_bits |= wire.FAULT_DEMAND_TIMEOUT
                self._off()
            else:
                self._count_demand()
                self._feedback()
        self.plant.step(self._demand, dt)
        self._k += 1
        self._next_step = self._grid(self._k)
        s = self.plant.state
        if self.mode == wire.NodeMode.OFF and abs(s.w) < REST_SPEED and abs(s.i) < REST_SPEED:
            self.plant.settle()
            self._settled = True

    def _off(self) -> None:
        self.mode = wire.NodeMode.OFF
        self._demand = VoltageDemand(0.0)

    def _grid(self, k: int) -> float:
        """Time of sample ``k`` of the control clock, which runs from power-up at the control rate [s].

        From the count, not by accumulation: no drift, and a fixed phase a gateway can lock to.
        """
        return self.boot_at + k / self.config.control_rate_hz

    def _resync(self) -> None:
        """Next control sample: the first grid instant not before now."""
        k = math.ceil((self.t - self.boot_at) * self.config.control_rate_hz - 1e-9)
        self._k = max(self._k, k)
        self._next_step = self._grid(self._k)

    def _count_demand(self) -> None:
        """Count a sample whose demand is not the answer to the feedback before it (a missed deadline)."""
        if self._fb_last is not None:
            self.controlled_samples += 1
            if self._demand_counter != self._fb_last:
                self.late_demands += 1

    # --- control ------------------------------------------------------------------------------

    def _on_demand(self, d: wire.ControlDemand) -> None:
        if self._test is not None:
            return  # a test owns the drive until it ends or is aborted
        self._last_demand_t = self.t
        self._demand_counter = d.counter
        if d.mode == wire.DemandMode.VOLTAGE:
            self._activate(wire.NodeMode.VOLTAGE, VoltageDemand(d.voltage_demand))
        elif d.mode == wire.DemandMode.CURRENT:
            self._activate(wire.NodeMode.CURRENT, CurrentDemand(d.current_demand))
        else:
            self._off()

    def _activate(self, mode: wire.NodeMode, demand: Demand) -> None:
        if self.mode == wire.NodeMode.OFF:
            self.fault_bits &= ~wire.FAULT_DEMAND_TIMEOUT
            self._fb_last = None  # the first sample answers no feedback
            self.plant.enable_current_loop()
            if self._settled:
                self._resync()
        elif mode == wire.NodeMode.CURRENT and self.mode != mode:
            self.plant.enable_current_loop()  # from voltage mode (a loop's brake): bumpless too
        self.mode = mode
        self._demand = demand
        self._settled = False

    def _feedback(self) -> None:
        i, w, x = self.sensors.read(self.plant.state, self.t - self.boot_at)
        self._emit(
            wire.Feedback(
                counter=self._k % 256,  # the control clock's sample index: skipped samples show
                current=self._clip("Feedback", "current", i),
                speed=self._clip("Feedback", "speed", w),
                position=self._clip("Feedback", "position", x),
            ),
            check=False,  # every value clipped into its signal's range just above
        )
        self._fb_last = self._k % 256

    def _clip(self, kind: str, name: str, value: float) -> float:
        lo, hi = self._limits.get((kind, name)) or self._limits.setdefault(
            (kind, name), self.proto.limits(kind, name)
        )
        return min(max(value, lo), hi)

    # --- perturbation test --------------------------------------------------------------------

    def _on_test_command(self, cmd: wire.TestCommand) -> None:
        if cmd.command == wire.Command.ABORT:
            if self._test is not None:
                self._end_test(wire.TestResult.ABORTED)
            return
        if cmd.command != wire.Command.START:
            return
        problem = _bad_parameters(cmd)
        if problem:
            log.info("node %d refuses a test: %s", self.node_id, problem)
            self._refuse(cmd, wire.TestResult.BAD_PARAMETERS)
        elif not self.at_rest or self._test is not None:
            self._refuse(cmd, wire.TestResult.BUSY)
        else:
            self._start_test(cmd)

    def _refuse(self, cmd: wire.TestCommand, result: wire.TestResult) -> None:
        self._emit(wire.TestEnd(int(result), 0, 0, cmd.seed, self._position_lsb(self.plant.state.x)))

    def _position_lsb(self, x: float) -> float:
        lsb = self.proto.resolution("TestEnd", "start_position")
        return self._clip("TestEnd", "start_position", lsb * round(x / lsb))

    def _send_temperature(self) -> None:
        env = self.config.thermal
        assert env is not None
        reading = env.reading_c(self.age_days, self._temperature_rng)
        self._emit(wire.Temperature(winding=reading, sensor=int(wire.TemperatureSensor.WINDING)))

    def _start_test(self, cmd: wire.TestCommand) -> None:
        self.params = self.config.story.params_at(self.age_days)
        if self.config.thermal is not None:
            # The story is at 20 C; the test runs at the winding's temperature, reported first.
            self.params = self.config.thermal.params_at(self.params, self.age_days)
            self._send_temperature()
        self.plant.set_params(self.params)
        plan = TestPlan.from_command(cmd)
        n = plan.n_samples
        # The node applies exactly what it reports: its excitation on the protocol's voltage step
        # (the generator documented in docs/gateway.md, which the gateway rebuilds lost samples from).
        u, was_clipped = plan.excitation(self.proto)
        clipped = wire.CLIPPED_U if was_clipped else 0
        _, _, x0 = self.sensors.read(self.plant.state, self.t - self.boot_at)
        self._test = _Test(cmd, n, u, self.t, self._position_lsb(x0), clipped)
        self.mode = wire.NodeMode.TESTING
        self._settled = False
        self._next_step = self.t
        self.fault_bits &= ~wire.FAULT_DEMAND_TIMEOUT

    def _test_sample(self, test: _Test) -> None:
        k = test.k
        state = self.plant.state
        i, w, x = self.sensors.read(state, self.t - self.boot_at)
        u = float(test.u[k])
        values = {"current": i, "speed": w, "position": x - test.x0}
        bits = {"current": wire.CLIPPED_I, "speed": wire.CLIPPED_W, "position": wire.CLIPPED_X}
        for name, v in values.items():
            c = self._clip("TestData", name, v)
            if c != v:
                test.clipped |= bits[name]
                values[name] = c
        self._emit(wire.TestData(k % 256, u, values["current"], values["speed"], values["position"]))
        for row, v in zip(test.trace, (state.i, state.w, state.x, i, w, x), strict=True):
            row.append(v)
        self.plant.step(VoltageDemand(u), 1.0 / test.command.sample_rate)
        test.k += 1
        # sample times from the sample count, not by accumulation: no drift over long tests
        self._next_step = test.t0 + test.k / test.command.sample_rate
        if test.k >= test.n:
            self._end_test(wire.TestResult.COMPLETE)

    def _end_test(self, result: wire.TestResult) -> None:
        test = self._test
        assert test is not None
        self._test = None
        self._emit(wire.TestEnd(int(result), test.clipped, test.k, test.command.seed, test.x0))
        if result == wire.TestResult.COMPLETE:
            self.tests_run += 1
        tr = [np.asarray(r, dtype=float) for r in test.trace]
        self.last_test = TestTrace(
            self.params, test.command.sample_rate, test.u[: test.k].copy(), *tr[:3], *tr[3:]
        )
        self._off()
        self._resync()

    def _send_identity(self) -> None:
        c, lim = self.config.constants, self.config.limits
        self._emit(
            wire.Identity(
                serial_number=self.config.serial_number,
                protocol_version=self.config.protocol_version,
                supply_voltage=lim.supply_v,
                current_limit=lim.current_limit_a,
                control_rate=self.config.control_rate_hz,
            )
        )
        self._emit(
            wire.Constants(
                amplifier_gain=c.amplifier_gain,
                gear_ratio=c.gear_ratio,
                screw_lead=c.screw_lead_m,
                known_ke=self.config.known_ke or 0.0,
            )
        )
        if self.config.protocol_version >= 2:
            self._emit(
                wire.KnownParameters(known_kt=self.config.known_kt or 0.0, known_j=self.config.known_j or 0.0)
            )


def _bad_parameters(cmd: wire.TestCommand) -> str | None:
    """Why a test command cannot be run, or None."""
    rate = cmd.sample_rate
    if cmd.signal not in (wire.TestSignal.NOISE, wire.TestSignal.PRBS):
        return f"signal {cmd.signal} is reserved (0 noise, 1 PRBS)"
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        return f"sample rate {rate:g} Hz outside {MIN_RATE_HZ:g}-{MAX_RATE_HZ:g} Hz"
    n = round(cmd.duration * rate)
    if not 10 <= n <= 65535:
        return f"{n} samples (duration x rate) outside 10-65535"
    if not 0 < cmd.bandwidth < rate / 2:
        return f"bandwidth {cmd.bandwidth:g} Hz must lie between 0 and {rate / 2:g} Hz"
    if not cmd.amplitude > 0:
        return "amplitude must be positive"
    return None
