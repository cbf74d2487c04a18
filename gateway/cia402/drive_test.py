"""One perturbation test on one CiA 402 drive: configure, enable, run on SYNC, restore, record.

In order (every step by the ``canopen`` stack: SDO, PDO maps, NMT, ``BaseNode402``):

1. note the state found: NMT state, CiA 402 state (0x6041), mode of operation (0x6061) and the
   PDO maps the test changes; a drive found enabled (another master drives it) or in FAULT is not
   tested;
2. NMT PRE-OPERATIONAL; the cycle period (0x1006, 0x60C2) of the test rate; the PDO maps:
   TPDO 1 position 0x6064 and velocity 0x606C, TPDO 2 current 0x6078 (or torque 0x6077), the
   demand applied (vendor object or torque demand 0x6074) and DC link 0x6079, all on every SYNC;
   TPDO 3 statusword and mode display on change; RPDO 1 the demand (vendor voltage object or
   target torque 0x6071), applied at the next SYNC;
3. NMT OPERATIONAL; the mode of operation; ``BaseNode402.state = "OPERATION ENABLED"``;
4. the test in the SYNC cycle (`gateway.cia402.sync_cycle`); an EMCY, a lost heartbeat or a silent
   drive fails it;
5. back to the state found (on a failure: SWITCH ON DISABLED, demand 0), the mode and the PDO
   maps as they were, the NMT state found.

A failed step gives a `Failure` with the reason; nothing half-captured becomes a record.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from typing import Any

import numpy as np
from canopen import BaseNode402
from canopen.emcy import EmcyError
from canopen.pdo.base import PdoMap
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from actuator.identification.perturbation import PerturbationDesign, split_seed
from contract.record import RecordError
from gateway.can.assembly import Failure
from gateway.cia402.identity import IDENTITY_OBJECTS, DriveIdentity
from gateway.cia402.record import drive_record
from gateway.cia402.sync_cycle import CyclicRun, SyncCycle

__all__ = ["CiaPlan", "DriveTest", "interpolation_period"]

log = logging.getLogger("gateway")
logging.getLogger("canopen.profiles.p402").setLevel(logging.ERROR)  # its SDO-fallback warnings

MAX_LOST_FRACTION = 0.05
_NO_STATE_CHANGE = ("OPERATION ENABLED", "FAULT", "FAULT REACTION ACTIVE")


@dataclass(frozen=True)
class CiaPlan:
    """A test: length, rate, seed, and the excitation of each mode.

    Parameters
    ----------
    duration_s, rate_hz : float
        Length [s] and sample rate = SYNC rate [Hz].
    voltage : PerturbationDesign
        The voltage test's excitation [V].
    current : PerturbationDesign
        The CST test's excitation, amplitude and offset in amperes of current demand.
    seed : int
        Seed of the excitation (the DBC profile's generator, `split_seed`).
    """

    duration_s: float = 4.0
    rate_hz: float = 1000.0
    voltage: PerturbationDesign = field(default_factory=PerturbationDesign)
    current: PerturbationDesign = field(default_factory=lambda: PerturbationDesign("noise", 1.0, 10.0, 0.0))
    seed: int = 0

    @property
    def n_samples(self) -> int:
        """Samples in the test."""
        return round(self.duration_s * self.rate_hz)

    def design(self, mode: str) -> PerturbationDesign:
        """The excitation of a mode."""
        return self.voltage if mode == "voltage" else self.current

    def excitation(self, mode: str) -> np.ndarray:
        """The demand sequence [V or A] (before rounding to the drive's step)."""
        return self.design(mode).input(self.n_samples, self.rate_hz, split_seed(self.seed)[0])


def interpolation_period(period_s: float) -> tuple[int, int] | None:
    """0x60C2 (value, index) with value 10^index = the period [s], value at most 255 (UNSIGNED8);
    None when no such pair is the period (625 us: 6250e-7 and 62.5e-5 do not fit)."""
    for index in range(-3, -7, -1):
        value = period_s / 10.0**index
        if abs(value - round(value)) < 1e-6 and 0 < round(value) <= 255:
            return round(value), index
    return None


class _AbortError(Exception):
    """A step failed; the message is the test's failure reason."""

    def __init__(self, reason: str, retry: bool = True) -> None:
        super().__init__(reason)
        self.retry = retry


@dataclass
class _Found:
    nmt: str
    state: str
    mode: int
    pdos: dict[str, dict[str, Any]]


class DriveTest:
    """One test of one drive.

    Parameters
    ----------
    node : BaseNode402
        The drive, on the gateway's network.
    ident : DriveIdentity
        Who it is (and its test mode).
    plan : CiaPlan
        The test.
    cycle : SyncCycle
        The SYNC master at the plan's rate.
    nmt_found : str
        Its NMT state as the heartbeat says.
    now_utc : callable
        UTC wall time, for the record.
    gap_s : float
        Longest silence mid-test [s].
    """

    def __init__(
        self,
        node: BaseNode402,
        ident: DriveIdentity,
        plan: CiaPlan,
        cycle: SyncCycle,
        nmt_found: str,
        now_utc: Callable[[], datetime] = lambda: datetime.now(UTC),
        gap_s: float = 0.25,
    ) -> None:
        self.node = node
        self.ident = ident
        self.plan = plan
        self.cycle = cycle
        self.nmt_found = nmt_found
        self.now_utc = now_utc
        self.gap_s = gap_s
        self.run: CyclicRun | None = None
        self.safe: str = ""  # how the drive was left, for the log
        self.swapped = False  # another drive answers at the node id: identify it again

    def fail(self, reason: str) -> None:
        """From outside (heartbeat lost): the running test fails."""
        if self.run is not None:
            self.run.fail(reason)

    # --- the test -------------------------------------------------------------------------------

    def execute(self) -> dict[str, Any] | Failure:
        """Run the test; the drive is back in its state (or disabled) when this returns."""
        found: _Found | None = None
        failed = True
        try:
            found = self._found()
            self._configure()
            started = self.now_utc()
            run = self._enable_and_run()
            record = self._record(run, started)
            failed = False
            return record
        except _AbortError as exc:
            return Failure(str(exc), exc.retry)
        except SdoCommunicationError as exc:
            return Failure(f"the drive stopped answering (SDO: {exc})", True)
        except (SdoAbortedError, RuntimeError, ValueError) as exc:
            return Failure(f"the drive refused a step: {exc}", True)
        finally:
            self._restore(found, failed)

    def _found(self) -> _Found:
        n = self.node
        self._identity_again()
        n.tpdo_values.pop(0x6041, None)
        state = _state_of(int(n.sdo[0x6041].raw))
        if state in _NO_STATE_CHANGE:
            raise _AbortError(
                f"the drive is in {state}: not tested (another master drives it, or it is faulted)"
            )
        pdos = {name: _snapshot(m) for name, m in self._maps().items()}
        return _Found(self.nmt_found, state, int(n.sdo[0x6061].raw), pdos)

    def _identity_again(self) -> None:
        """Read the identity and factor objects once more: a log of the test then holds all it
        needs to be read back (`gateway.cia402.log_reader`), and a drive swapped at the node id
        since it was found is not tested under the old one's name."""
        od, sdo = self.node.object_dictionary, self.node.sdo
        for index, sub in IDENTITY_OBJECTS:
            if index in od and (sub is None or sub in od[index]):  # type: ignore[operator]
                value = int(sdo[index].raw if sub is None else sdo[index][sub].raw)
                if (index, sub) == (0x1018, 4) and value != self.ident.serial_number:
                    self.swapped = True
                    raise _AbortError(
                        f"node {self.ident.node_id} answers with serial {value}, not that of "
                        f"{self.ident.actuator_id} found there: a drive was swapped, and is not "
                        "tested under the old one's name",
                        False,
                    )

    def _maps(self) -> dict[str, PdoMap]:
        n = self.node
        return {"rpdo1": n.rpdo[1], "tpdo1": n.tpdo[1], "tpdo2": n.tpdo[2], "tpdo3": n.tpdo[3]}

    def _configure(self) -> None:
        n, ident = self.node, self.ident
        od = n.object_dictionary
        n.nmt.state = "PRE-OPERATIONAL"
        period = 1.0 / self.plan.rate_hz
        if 0x1006 in od:
            n.sdo[0x1006].raw = round(period * 1e6)
        if 0x60C2 in od:
            pair = interpolation_period(period)
            if pair is None:  # the command line refuses such a rate; a wrong period is worse than none
                raise _AbortError(f"0x60C2 cannot express a period of {1e6 * period:g} us", retry=False)
            n.sdo[0x60C2][1].raw, n.sdo[0x60C2][2].raw = pair
        v = ident.vendor
        voltage = ident.mode == "voltage"
        demand_obj = v.voltage_demand if voltage else 0x6071
        applied_obj = (v.voltage_applied if voltage else 0x6074) or None
        current_obj = 0x6078 if 0x6078 in od else 0x6077
        maps = self._maps()
        _set_map(maps["tpdo1"], [0x6064, 0x606C], 1)
        _set_map(maps["tpdo2"], [current_obj] + ([applied_obj] if applied_obj else []) + [0x6079], 1)
        _set_map(maps["tpdo3"], [0x6041, 0x6061], 255, event_timer=100)
        assert demand_obj is not None
        _set_map(maps["rpdo1"], [demand_obj], 1)
        for m in maps.values():
            m.callbacks.clear()
            m.save()
        self._objects = (current_obj, applied_obj)
        n.nmt.state = "OPERATIONAL"
        n.setup_402_state_machine(read_pdos=False)
        for m in (maps["tpdo1"], maps["tpdo2"]):  # the state machine's cache needs only TPDO 3
            if n.on_TPDOs_update_callback in m.callbacks:
                m.callbacks.remove(n.on_TPDOs_update_callback)
        n.tpdo_values[0x6041] = int(n.sdo[0x6041].raw)

    def _set_mode(self, code: int, what: str) -> None:
        n = self.node
        try:
            n.sdo[0x6060].raw = code
        except SdoAbortedError as exc:
            raise _AbortError(f"the drive refused mode of operation {code} ({what}): {exc}", False) from None
        shown = int(n.sdo[0x6061].raw)
        if shown != code:
            raise _AbortError(
                f"the drive did not take mode of operation {code} ({what}): 0x6061 shows {shown}", False
            )

    def _enable_and_run(self) -> CyclicRun:
        n, ident, plan = self.node, self.ident, self.plan
        voltage = ident.mode == "voltage"
        if voltage:
            assert ident.vendor.voltage_mode is not None
            self._set_mode(ident.vendor.voltage_mode, f"{ident.vendor.name} voltage mode")
        else:
            self._set_mode(10, "cyclic synchronous torque")
        demand = self._demand_raw()
        rpdo = n.rpdo[1]
        var = rpdo.map[0]
        var.raw = 0
        rpdo.transmit()
        try:
            n.state = "OPERATION ENABLED"
        except RuntimeError:
            raise _AbortError(
                f"the drive did not reach OPERATION ENABLED: it stays in {n.state} "
                f"(statusword 0x{int(n.statusword):04X})",
                False,
            ) from None
        except ValueError as exc:
            raise _AbortError(f"the drive refused the state transition: {exc}", False) from None
        run = CyclicRun(ident.name, demand, rpdo, var, [n.tpdo[1], n.tpdo[2]], plan.rate_hz, self.gap_s)
        self.run = run

        def on_emcy(err: EmcyError) -> None:
            if err.code & 0xFF00:  # not an error reset
                run.fail(f"EMCY 0x{err.code:04X} ({err.get_desc() or 'no description'}) during the test")

        n.emcy.add_callback(on_emcy)
        try:
            self.cycle.add(run)
            limit = plan.n_samples * (self.cycle.period_s + self.cycle.response_timeout_s) + 5.0
            if not run.done.wait(limit):
                run.fail(f"the test did not end within {limit:.0f} s")
        finally:
            n.emcy.callbacks.remove(on_emcy)
        if run.failure is not None:
            # a drive that faulted (EMCY) needs its fault cleared first: retrying cannot help
            raise _AbortError(run.failure, retry=not run.failure.startswith("EMCY"))
        if run.lost > MAX_LOST_FRACTION * run.n:
            raise _AbortError(
                f"{run.lost} of {run.n} samples lost: more than the "
                f"{100 * MAX_LOST_FRACTION:g} % a test may lose"
            )
        return run

    def _demand_raw(self) -> list[int]:
        s = self.ident.scaling
        e = self.plan.excitation(self.ident.mode or "voltage")
        if self.ident.mode == "voltage":
            g = self.ident.constants.amplifier_gain
            vmax = self.ident.supply_v
            return [s.volts_raw(min(max(g * u, -vmax), vmax)) for u in e.tolist()]
        imax = self.ident.current_limit_a
        return [s.current_to_torque_raw(min(max(i, -imax), imax)) for i in e.tolist()]

    # --- the record -----------------------------------------------------------------------------

    def _record(self, run: CyclicRun, started: datetime) -> dict[str, Any]:
        ident = self.ident
        design = self.plan.design(ident.mode or "voltage")
        unit = "_v" if ident.mode == "voltage" else "_a"
        excitation = {
            "signal": design.signal,
            "amplitude" + unit: design.amplitude_v,
            "bandwidth_hz": design.bandwidth_hz,
            "offset" + unit: design.offset_v,
            "seed": self.plan.seed,
        }
        try:
            return drive_record(
                ident,
                self._objects,
                run.demand,
                run.rows,
                self.plan.rate_hz,
                started,
                repeated=run.repeated,
                excitation=excitation,
                temperature_c=self._temperature(),
            )
        except RecordError as exc:
            raise _AbortError(f"the test cannot be written as a record: {exc}", False) from None

    def _temperature(self) -> float | None:
        v = self.ident.vendor
        if v.winding_temperature is None or v.winding_temperature not in self.node.object_dictionary:
            return None
        try:
            t = float(self.node.sdo[v.winding_temperature].raw) * v.celsius_per_unit
        except (SdoAbortedError, SdoCommunicationError):
            return None
        return t if math.isfinite(t) and -60.0 <= t <= 200.0 else None

    # --- back as found --------------------------------------------------------------------------

    def _restore(self, found: _Found | None, failed: bool) -> None:
        """The drive back to its state, or, after a failure, disabled; said in ``self.safe``."""
        n = self.node
        steps: list[str] = []
        try:
            if n.rpdo.map is not None and 1 in n.rpdo.map and n.rpdo[1].map:
                n.rpdo[1].map[0].raw = 0
                n.rpdo[1].transmit()
            target = "SWITCH ON DISABLED" if failed or found is None else found.state
            if target in ("NOT READY TO SWITCH ON",):
                target = "SWITCH ON DISABLED"
            if _state_of(int(n.sdo[0x6041].raw)) in ("FAULT", "FAULT REACTION ACTIVE"):
                steps.append("left in FAULT (its own fault reaction disabled it)")
            else:
                n.tpdo_values[0x6041] = int(n.sdo[0x6041].raw)
                n.state = target
                steps.append(target)
            if found is not None:
                n.sdo[0x6060].raw = found.mode
                n.nmt.state = "PRE-OPERATIONAL"
                maps = self._maps()
                for name, snap in found.pdos.items():
                    _restore_map(maps[name], snap)
                if found.nmt != "PRE-OPERATIONAL":
                    n.nmt.state = found.nmt
            self.safe = ", ".join(steps)
        except SdoCommunicationError:
            self.safe = (
                "could not be reached to disable it (SDO time-out): without SYNC its own watchdog disables it"
            )
        except (SdoAbortedError, RuntimeError, ValueError) as exc:
            self.safe = f"did not return to its state: {exc}"


_SW = (
    ("NOT READY TO SWITCH ON", 0x4F, 0x00),
    ("SWITCH ON DISABLED", 0x4F, 0x40),
    ("READY TO SWITCH ON", 0x6F, 0x21),
    ("SWITCHED ON", 0x6F, 0x23),
    ("OPERATION ENABLED", 0x6F, 0x27),
    ("FAULT", 0x4F, 0x08),
    ("FAULT REACTION ACTIVE", 0x4F, 0x0F),
    ("QUICK STOP ACTIVE", 0x6F, 0x07),
)


def _state_of(statusword: int) -> str:
    for name, mask, bits in _SW:
        if statusword & mask == bits:
            return name
    return "UNKNOWN"


def _set_map(m: PdoMap, objects: list[int], trans_type: int, event_timer: int | None = None) -> None:
    m.clear()
    for index in objects:
        m.add_variable(index)
    m.trans_type = trans_type
    m.event_timer = event_timer
    m.enabled = True


def _snapshot(m: PdoMap) -> dict[str, Any]:
    m.read()
    return {
        "enabled": m.enabled,
        "trans_type": m.trans_type,
        "event_timer": m.event_timer,
        "vars": [(v.index, v.subindex, v.length) for v in m.map],
    }


def _restore_map(m: PdoMap, snap: dict[str, Any]) -> None:
    m.clear()
    for index, sub, length in snap["vars"]:
        m.add_variable(index, sub, length)
    m.trans_type = snap["trans_type"]
    m.event_timer = snap["event_timer"]
    m.enabled = snap["enabled"]
    m.callbacks.clear()
    m.save()
