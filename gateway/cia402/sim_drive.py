"""Simulated CiA 402 drives: ``canopen.LocalNode`` objects from ``gateway/ema-drive.eds``.

Each drive runs the same plant, sensors and health story as the simulated nodes of the DBC
profile (`gateway.plant`, `gateway.stories`), behind a standard CiA 402 object dictionary:

- NMT and heartbeat (``canopen.NmtSlave``), identity 0x1018 (serial = the actuator's), SDO server;
- the 0x6040 / 0x6041 state machine, modes of operation 0x6060 / 0x6061: the manufacturer
  voltage mode -1 (the demand 0x2000 is the winding voltage in mV, open loop) and cyclic
  synchronous torque 10 (target torque 0x6071, per mille of the rated torque, closed by the drive's
  current loop), as 0x6502 says;
- the drive's cycle is the SYNC: on each SYNC it samples its sensors, sends its synchronous
  TPDOs, then applies the demand its RPDO brought before the SYNC for one communication cycle
  period (0x1006). Its physics therefore run on the gateway's SYNC, not on a wall clock: a test
  in lock-step SYNC is simulated time, exact and as fast as the CPU allows;
- enabled, without SYNC for ``watchdog_s`` (250 ms) it disables itself and sends EMCY 0x8250;
- faults for tests: going silent, an EMCY with a drive fault, refusing a mode or the enable.

`DriveHost` puts several drives on one ``canopen.Network``, as one simulator box on a bus.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import can
import canopen
from canopen.pdo.base import PdoMap
from canopen.sdo.exceptions import SdoAbortedError

from gateway.cia402.eds import DEFAULT_EDS, load_eds
from gateway.cia402.scaling import Scaling
from gateway.sim.config import NodeConfig
from gateway.sim.plant import CurrentDemand, Demand, ModelPlant, Sensors, VoltageDemand

__all__ = ["MODE_CST", "MODE_VOLTAGE", "DriveHost", "SimulatedDrive", "Statusword"]

log = logging.getLogger(__name__)

MODE_VOLTAGE = -1
MODE_CST = 10
FEED_UNIT_M = 1e-7  # the simulated drive's feed and position unit (vendors.toml says the same)
VOLTS_PER_UNIT = 1e-3
RATED_CURRENT_A = 5.0
WATCHDOG_S = 0.25
ABORT_VALUE_RANGE = 0x06090030
ABORT_DEVICE_STATE = 0x08000022  # data cannot be transferred because of the present device state
EMCY_RPDO_TIMEOUT = 0x8250


class Statusword:
    """Statusword values of the states (bit 9 remote, bit 4 voltage enabled where it is)."""

    SWITCH_ON_DISABLED = 0x0240
    READY_TO_SWITCH_ON = 0x0221
    SWITCHED_ON = 0x0233
    OPERATION_ENABLED = 0x0237
    QUICK_STOP_ACTIVE = 0x0217
    FAULT = 0x0208


@dataclass
class _Faults:
    silent: bool = False
    refuse_modes: set[int] = field(default_factory=set)
    refuse_enable: bool = False
    emcy_at_sample: tuple[int, int] | None = None  # (sample after enable, error code)
    silent_at_sample: int | None = None


class SimulatedDrive:
    """One simulated CiA 402 servo drive.

    Parameters
    ----------
    config : NodeConfig
        The actuator, as for the DBC profile's simulated nodes (its ``node_id`` k becomes
        CANopen node id k + 1: CANopen ids start at 1).
    eds : Path, optional
        The EDS (default ``gateway/ema-drive.eds``).
    modes : sequence of int
        Modes of operation it offers: -1 (voltage) and/or 10 (CST).
    clock : callable
        Monotonic seconds, for the health story's ageing (default `time.monotonic`).
    """

    def __init__(
        self,
        config: NodeConfig,
        eds: Path | None = None,
        modes: Sequence[int] = (MODE_VOLTAGE, MODE_CST),
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.config = config
        self.node_id = config.node_id + 1
        self.node = canopen.LocalNode(self.node_id, load_eds(eds or DEFAULT_EDS, self.node_id))
        self.modes = tuple(modes)
        self.clock = clock
        self.boot_at = clock()
        self.params = config.story.params_at(config.age_days)
        c = config.constants
        # the factory's calibration: rated torque = as-built Kt x rated current
        self.scaling = Scaling(
            gear_motor_revs=round(c.gear_ratio * 1000),
            gear_shaft_revs=1000,
            feed=round(c.screw_lead_m / FEED_UNIT_M),
            feed_shaft_revs=1,
            feed_unit_m=FEED_UNIT_M,
            rated_current_ma=round(RATED_CURRENT_A * 1000),
            rated_torque_mnm=round(self.params.Kt * RATED_CURRENT_A * 1000),
            max_current_permille=round(1000 * config.limits.current_limit_a / RATED_CURRENT_A),
            volts_per_unit=VOLTS_PER_UNIT,
        )
        self.plant = ModelPlant(self.params, constants=c, limits=config.limits, coulomb_nm=config.coulomb_nm)
        self.sensors = Sensors(config.noise, config.quantisation, config.faults, config.seed)
        self.faults = _Faults()
        self.statusword = Statusword.SWITCH_ON_DISABLED
        self.mode = 0
        self.error_code = 0
        self.t = 0.0  # drive time [s]: the sum of its cycles
        self.samples = 0  # SYNCs answered while enabled, since the last enable
        self.last_sync = clock()
        self.tests_enabled = 0
        self._cw = 0
        self._applied_raw = 0
        self._torque_raw = 0
        self._reading: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self._sync_pdos: list[PdoMap] = []
        self._event_pdos: list[PdoMap] = []
        self._rpdo_vars: dict[int, object] = {}
        self._fresh = False
        self.cycle_s = 1e-3
        self._store_identity()
        self.node.add_write_callback(self._on_write)
        self.node.add_read_callback(self._on_read)

    # --- object dictionary ----------------------------------------------------------------------

    def _store_identity(self) -> None:
        s, n = self.scaling, self.node
        supported = (0x200 if MODE_CST in self.modes else 0) | (0x10000 if MODE_VOLTAGE in self.modes else 0)
        for index, sub, value in (
            (0x1018, 4, self.config.serial_number),
            (0x6091, 1, s.gear_motor_revs),
            (0x6091, 2, s.gear_shaft_revs),
            (0x6092, 1, s.feed),
            (0x6092, 2, s.feed_shaft_revs),
            (0x6075, 0, s.rated_current_ma),
            (0x6076, 0, s.rated_torque_mnm),
            (0x6073, 0, s.max_current_permille),
            (0x6502, 0, supported),
        ):
            obj = n.object_dictionary[index]
            od = obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[sub]
            n.data_store.setdefault(index, {})[sub] = od.encode_raw(int(value or 0))

    def live_value(self, index: int) -> int | None:
        """The raw value of a measured or state object now (None: not a live object)."""
        i, w, x = self._reading
        s = self.scaling
        values = {
            0x6041: lambda: self.statusword,
            0x6061: lambda: self.mode,
            0x603F: lambda: self.error_code,
            0x6064: lambda: s.position_raw(x),
            0x606C: lambda: s.speed_raw(w),
            0x6078: lambda: s.current_raw(i),
            0x6077: lambda: s.current_raw(i),  # torque per mille = current per mille (Kt calibrated)
            0x6074: lambda: self._torque_raw,
            0x6079: lambda: round(1000 * self.config.limits.supply_v),
            0x2001: lambda: self._applied_raw,
            0x2002: lambda: 200,  # winding at 20.0 C
        }
        f = values.get(index)
        return None if f is None else int(f())

    def _on_read(self, index: int, subindex: int, od: object) -> int | None:
        return self.live_value(index)

    def _on_write(self, index: int, subindex: int, od: object, data: bytes) -> None:
        if self.faults.silent:
            raise SdoAbortedError(ABORT_DEVICE_STATE)
        value = int.from_bytes(data, "little", signed=index in (0x6060, 0x6071, 0x2000))
        if index == 0x6040:
            self._controlword(value)
        elif index == 0x6060:
            if (value != 0 and value not in self.modes) or value in self.faults.refuse_modes:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            if self.statusword == Statusword.OPERATION_ENABLED and value != self.mode:
                raise SdoAbortedError(ABORT_DEVICE_STATE)
            self.mode = value
            self._event()

    def _controlword(self, cw: int) -> None:
        """The CiA 402 state machine: the command in the controlword moves the state."""
        rising_reset = bool(cw & 0x80) and not self._cw & 0x80
        self._cw = cw
        sw, S = self.statusword, Statusword
        new = sw
        if sw == S.FAULT:
            if rising_reset:
                new = S.SWITCH_ON_DISABLED
                self.error_code = 0
                self.node.emcy.reset()
        elif not cw & 0x02:  # disable voltage
            new = S.SWITCH_ON_DISABLED
        elif not cw & 0x04:  # quick stop
            new = S.QUICK_STOP_ACTIVE if sw == S.OPERATION_ENABLED else S.SWITCH_ON_DISABLED
        elif cw & 0x0F == 0x06:  # shutdown
            if sw in (S.SWITCH_ON_DISABLED, S.SWITCHED_ON, S.OPERATION_ENABLED):
                new = S.READY_TO_SWITCH_ON
        elif cw & 0x0F == 0x07:  # switch on (from enabled: disable operation)
            if sw in (S.READY_TO_SWITCH_ON, S.OPERATION_ENABLED):
                new = S.SWITCHED_ON
        elif cw & 0x0F == 0x0F:  # enable operation
            if sw in (S.SWITCHED_ON, S.QUICK_STOP_ACTIVE) and not self.faults.refuse_enable:
                new = S.OPERATION_ENABLED
        self._enter(new)

    def _enter(self, new: int) -> None:
        if new == self.statusword:
            return
        if new == Statusword.OPERATION_ENABLED:
            self._enable()
        self.statusword = new
        self._event()

    def _enable(self) -> None:
        """Operation enabled: the shaft has come to rest since the last test, the story has aged."""
        self.plant.settle()
        self.params = self.config.story.params_at(self.age_days)
        self.plant.set_params(self.params)
        self.plant.enable_current_loop()
        # the drive reads its sensors once as it enables (as the DBC node notes its start
        # position), so a test's noise is the DBC node's for the same seed
        st = self.plant.state
        self._reading = self.sensors.read(st, self.t)
        self.samples = 0
        self.tests_enabled += 1
        self.last_sync = self.clock()

    @property
    def age_days(self) -> float:
        """Age now [days] (the host's clock, times the ageing rate)."""
        c = self.config
        return c.age_days + c.ageing_rate * (self.clock() - self.boot_at) / 86400.0

    @property
    def enabled(self) -> bool:
        """In OPERATION ENABLED."""
        return self.statusword == Statusword.OPERATION_ENABLED

    # --- NMT and PDOs ---------------------------------------------------------------------------

    def boot(self) -> None:
        """Power-up: boot-up message, then PRE-OPERATIONAL with the heartbeat running."""
        self.node.nmt.state = "RESET"
        self.node.nmt.state = "PRE-OPERATIONAL"

    def on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        """After the NMT slave took a command: PDOs (re)read on entering OPERATIONAL."""
        if self.faults.silent or len(data) < 2 or data[1] not in (0, self.node_id):
            return
        if self.node.nmt.state == "OPERATIONAL":
            self._read_pdos()
            for pdo in self._event_pdos:
                self._fill(pdo)
                pdo.transmit()
        else:
            self._sync_pdos, self._event_pdos = [], []
            if self.enabled:
                self._enter(Statusword.SWITCH_ON_DISABLED)  # leaving OPERATIONAL stops the drive

    def _read_pdos(self) -> None:
        self.node.tpdo.read()
        self.node.rpdo.read()
        assert self.node.tpdo.map is not None and self.node.rpdo.map is not None
        tp = [m for m in self.node.tpdo.map.values() if m.enabled and m.map]
        self._sync_pdos = [m for m in tp if m.trans_type is not None and 1 <= m.trans_type <= 240]
        self._event_pdos = [m for m in tp if m.trans_type in (254, 255)]
        self._rpdo_vars = {
            v.index: v for m in self.node.rpdo.map.values() if m.enabled for v in m.map if v.length
        }
        for m in self.node.rpdo.map.values():
            if m.enabled and self._on_rpdo not in m.callbacks:
                m.add_callback(self._on_rpdo)
        self.cycle_s = self.period_s()

    def _on_rpdo(self, pdo: PdoMap) -> None:
        self._fresh = self.enabled  # a demand written before the enable feeds no cycle

    def _fill(self, pdo: PdoMap) -> None:
        for var in pdo.map:
            value = self.live_value(var.index)
            if value is not None:
                var.raw = value

    def _event(self) -> None:
        """An event-driven TPDO (the statusword's) goes out when the state changes."""
        if self.node.nmt.state != "OPERATIONAL" or self.faults.silent:
            return
        for pdo in self._event_pdos:
            if any(v.index in (0x6041, 0x6061) for v in pdo.map):
                self._fill(pdo)
                pdo.transmit()

    def _rpdo(self, index: int) -> int:
        var = self._rpdo_vars.get(index)
        return int(var.raw) if var is not None else 0  # type: ignore[attr-defined]

    def on_sync(self, period_s: float) -> None:
        """One drive cycle: sample, send the synchronous TPDOs, apply the demand for a period."""
        if self.faults.silent or self.node.nmt.state != "OPERATIONAL":
            return
        self.last_sync = self.clock()
        f = self.faults
        if self.enabled and f.silent_at_sample is not None and self.samples >= f.silent_at_sample:
            self.go_silent()
            return
        if self.enabled and f.emcy_at_sample is not None and self.samples >= f.emcy_at_sample[0]:
            self.drive_fault(f.emcy_at_sample[1])
        # The sensors are read on the cycles the master feeds (an RPDO since the last SYNC), so a
        # test's noise is the DBC node's for the same seed (bench/gateway.py compares the two);
        # other cycles report the true state.
        st = self.plant.state
        fed, self._fresh = self._fresh, False
        self._reading = self.sensors.read(st, self.t) if self.enabled and fed else (st.i, st.w, st.x)
        demand = self._demand()
        for pdo in self._sync_pdos:
            self._fill(pdo)
            pdo.transmit()
        self.plant.step(demand, period_s)
        self.t += period_s
        if self.enabled:
            self.samples += 1

    def _demand(self) -> Demand:
        if not self.enabled:
            self._applied_raw = self._torque_raw = 0
            return VoltageDemand(0.0)
        s = self.scaling
        if self.mode == MODE_VOLTAGE:
            vmax = round(self.config.limits.supply_v / s.volts_per_unit)
            self._applied_raw = max(-vmax, min(vmax, self._rpdo(0x2000)))
            self._torque_raw = 0
            return VoltageDemand(s.volts(self._applied_raw) / self.config.constants.amplifier_gain)
        if self.mode == MODE_CST:
            tmax = s.max_current_permille
            self._torque_raw = max(-tmax, min(tmax, self._rpdo(0x6071)))
            self._applied_raw = 0
            return CurrentDemand(s.torque_to_current_a(self._torque_raw))
        return VoltageDemand(0.0)

    def period_s(self) -> float:
        """The drive's cycle: 0x1006 [us] if set, else the interpolation period 0x60C2, else 1 ms."""
        us = int.from_bytes(self.node.get_data(0x1006, 0), "little")
        if us:
            return us * 1e-6
        value = int.from_bytes(self.node.get_data(0x60C2, 1), "little")
        exp = int.from_bytes(self.node.get_data(0x60C2, 2), "little", signed=True)
        return value * 10.0**exp if value else 1e-3

    # --- faults ---------------------------------------------------------------------------------

    def drive_fault(self, code: int = 0x2310) -> None:
        """A drive fault now (default 0x2310, continuous over-current): FAULT state and an EMCY."""
        self.faults.emcy_at_sample = None
        self.error_code = code
        self.node.emcy.send(code, 0x01)
        self._enter(Statusword.FAULT)

    def go_silent(self) -> None:
        """Lose the bus: no heartbeat, SDO, PDO; the drive disables itself (it cannot be reached)."""
        self.faults.silent_at_sample = None
        self.faults.silent = True
        self.node.nmt.stop_heartbeat()
        self.node.remove_network()  # no SDO answers, no NMT any more
        self.statusword = Statusword.SWITCH_ON_DISABLED

    def watchdog(self, now: float, limit_s: float = WATCHDOG_S) -> None:
        """Enabled and without SYNC for ``limit_s`` [s]: disable, EMCY 0x8250."""
        if self.enabled and not self.faults.silent and now - self.last_sync > limit_s:
            log.info("drive %d: no SYNC for %.0f ms: disabled", self.node_id, 1e3 * limit_s)
            self.drive_fault(EMCY_RPDO_TIMEOUT)


class DriveHost:
    """Simulated drives on one bus: one ``canopen.Network``, SYNC fanned out to every drive.

    Parameters
    ----------
    bus : can.BusABC
        The drives' own connection to the bus (``virtual``: a second bus on the gateway's channel).
    drives : sequence of SimulatedDrive
        The drives.
    watchdog_s : float
        A drive enabled without SYNC for this long disables itself [s] (on simulated time, a
        loaded host can pause the SYNC master longer than a real bus would: give more).
    """

    def __init__(
        self, bus: can.BusABC, drives: Sequence[SimulatedDrive], watchdog_s: float = WATCHDOG_S
    ) -> None:
        self.drives = list(drives)
        self.watchdog_s = watchdog_s
        self.network = canopen.Network(bus)
        self.network.NOTIFIER_CYCLE = 0.05  # a quick stop at shutdown
        for d in self.drives:
            self.network.add_node(d.node)
            self.network.subscribe(0, d.on_nmt)  # after the NMT slave's own handler
        self.network.subscribe(0x80, self._on_sync)
        self.network.connect()
        self._stop = threading.Event()
        self._watchdog = threading.Thread(target=self._watch, name="drive-watchdog", daemon=True)
        for d in self.drives:
            d.boot()
        self._watchdog.start()

    def _on_sync(self, can_id: int, data: bytearray, timestamp: float) -> None:
        for d in self.drives:
            try:
                d.on_sync(d.cycle_s)
            except Exception:  # one drive's bug must not stop the others' cycles
                log.exception("simulated drive %d failed on SYNC", d.node_id)

    def _watch(self) -> None:
        while not self._stop.wait(0.02):
            now = time.monotonic()
            for d in self.drives:
                d.watchdog(now, self.watchdog_s)

    def close(self) -> None:
        """Stop the heartbeats and the watchdog, and disconnect (shuts the drives' bus down)."""
        self._stop.set()
        for d in self.drives:
            d.node.nmt.stop_heartbeat()
        self._watchdog.join(timeout=1.0)
        self.network.disconnect()
