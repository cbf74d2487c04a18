"""The winding temperature on the bus: DBC signal, simulated nodes' thermal story, the record.

Oracles: the record contract's range (the DBC's must be the same, at 0.1 K or finer), the node's
own truth (`TestTrace.params` are the story's 20 C parameters through the temperature law at the
winding temperature), and a node without a sensor giving a record without ``temperature_c``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import cantools
import numpy as np
import pytest

from actuator.identification.record_parser import parse_record
from actuator.model.thermal import TEMPERATURE_RANGE_C, at_temperature
from contract.record import TestRecord
from gateway.can import canlog
from gateway.can import protocol as wire
from gateway.can.capture import TestPlan
from gateway.can.protocol import DBC_PATH, Protocol
from gateway.service import ServiceConfig
from gateway.sim.fleet import simulated_fleet
from gateway.sim.thermal import ThermalEnvironment, parse_thermal
from tests.gateway.conftest import Rig, quiet_node

PROTO = Protocol.load()
PLAN = TestPlan(duration_s=1.0)


def test_the_dbc_temperature_matches_the_record_range_at_a_tenth_of_a_kelvin() -> None:
    prop = TestRecord.model_json_schema()["properties"]["temperature_c"]
    (bounds,) = [b for b in [prop, *prop.get("anyOf", [])] if "minimum" in b]
    assert (bounds["minimum"], bounds["maximum"]) == TEMPERATURE_RANGE_C
    db = cantools.database.load_file(DBC_PATH, strict=True)
    for node in range(16):
        sig = db.get_message_by_name(f"Temperature_N{node:02d}").get_signal_by_name("Winding")
        assert (sig.minimum, sig.maximum) == TEMPERATURE_RANGE_C, node
        assert sig.scale <= 0.1 and sig.is_signed
        # The raw range holds the record's range: -60 and 200 are encodable.
        assert sig.offset - sig.scale * 2 ** (sig.length - 1) <= -60
        assert sig.offset + sig.scale * (2 ** (sig.length - 1) - 1) >= 200
    for value in (-60.0, -0.1, 23.4, 199.9, 200.0):
        back = PROTO.decode(PROTO.encode(wire.Temperature(value), 7))
        assert back is not None and isinstance(back.payload, wire.Temperature)
        assert back.payload.winding == pytest.approx(value, abs=0.05)


def test_the_thermal_story_has_a_cold_morning_and_a_hot_afternoon() -> None:
    env = ThermalEnvironment()
    hours = np.arange(0, 48, 0.25)
    temps = np.array([env.winding_c(h / 24) for h in hours])
    assert temps.min() == pytest.approx(-10.0, abs=1.0) and temps.max() == pytest.approx(60.0, abs=1.0)
    at = {h: env.winding_c(h / 24) for h in (6.0, 16.5, 23.0)}
    assert at[6.0] < 5 < 45 < at[16.5]  # before work, cold; at the end of work, hot
    # After work the winding cools towards ambient with its time constant.
    assert env.rise_k(23.0 / 24) == pytest.approx(
        env.rise_k(17.0 / 24) * math.exp(-6.0 / env.tau_h), rel=1e-9
    )
    assert parse_thermal("none") is None and parse_thermal("day:20:5:10") == ThermalEnvironment(
        20, 5, work_rise_k=10
    )
    with pytest.raises(ValueError, match="use none, day"):
        parse_thermal("tropical")
    # a nan mean put -60 C (the sensor's floor) in every record
    for bad in ("day:nan:5:10", "day:20:inf:10", "day:20:5:-inf"):
        with pytest.raises(ValueError, match="must be finite numbers"):
            parse_thermal(bad)


def test_a_node_with_a_sensor_reports_its_temperature_in_the_record(rig_factory: Callable[..., Rig]) -> None:
    env = ThermalEnvironment(sensor_std_k=0.0)
    age = 16.5 / 24  # the end of a working day: hot
    node = quiet_node(2, thermal=env, age_days=age)
    rig = rig_factory([node], config=ServiceConfig(plan=PLAN))
    rig.run(3.0, until=lambda: bool(rig.service.records))
    (rec,) = rig.service.records
    sim = rig.nodes[2]
    true_t = env.winding_c(sim.age_days)
    assert rec["temperature_c"] == pytest.approx(true_t, abs=0.1)  # the node's age moved by ~1 s
    assert parse_record(rec).temperature_c == rec["temperature_c"]
    assert sim.last_test is not None
    p20 = node.story.params_at(sim.age_days).as_dict()
    expected = at_temperature(p20, env.winding_c(sim.age_days), env.coefficients)
    assert sim.last_test.params.R == pytest.approx(expected["R"], rel=1e-4)
    assert sim.last_test.params.R > 1.1 * p20["R"]  # hot: R well above its 20 C value


def test_a_node_without_a_sensor_gives_a_record_without_temperature(rig_factory: Callable[..., Rig]) -> None:
    rig = rig_factory([quiet_node(0)], config=ServiceConfig(plan=PLAN))
    rig.run(3.0, until=lambda: bool(rig.service.records))
    (rec,) = rig.service.records
    assert "temperature_c" not in rec
    assert rig.service.nodes[0].temperature is None  # it sent no Temperature frame


def test_a_simulated_fleet_with_a_day_gives_each_unit_its_own_coefficients() -> None:
    fleet = simulated_fleet(4, seed=3, thermal="day")
    coeffs = {c.thermal.coefficients for c in fleet if c.thermal is not None}
    assert len(coeffs) == 4
    assert all(abs(c.alpha_R / 0.00393 - 1) < 0.1 and abs(c.beta_K / -0.0012 - 1) < 0.25 for c in coeffs)
    assert all(c.thermal is None for c in simulated_fleet(2, seed=3))
    with pytest.raises(ValueError, match="thermal 'hot'"):
        simulated_fleet(2, thermal="hot")


def test_a_saved_can_log_gives_the_same_temperature(rig_factory: Callable[..., Rig], tmp_path: Path) -> None:
    env = ThermalEnvironment(sensor_std_k=0.0)
    node = quiet_node(1, thermal=env, age_days=16.5 / 24)
    cfg = ServiceConfig(plan=PLAN, can_log_dir=tmp_path / "can", can_log_format="asc")
    rig = rig_factory([node], config=cfg)
    rig.run(3.0, until=lambda: bool(rig.service.records))
    (rec,) = rig.service.records
    (log,) = sorted((tmp_path / "can").glob("*.asc"))
    (found,) = canlog.tests_from_log(log, PROTO)
    assert found.record is not None, found.failure
    assert found.record["temperature_c"] == rec["temperature_c"]
