"""The shipped EDS loads with canopen.import_od and has what the cia402 profile needs; bad EDS files,
vendor tables and drive configs are refused with one line naming the object or the key."""

from __future__ import annotations

import re
from pathlib import Path

import canopen
import pytest

from gateway.cia402.drive_config import DriveConfigError, load_drive_config
from gateway.cia402.eds import DEFAULT_EDS, REQUIRED, EdsError, load_eds, missing_objects
from gateway.cia402.vendors import VendorTableError, load_vendors, match_vendor


def test_shipped_eds_loads_with_import_od_and_has_every_required_object() -> None:
    od = canopen.import_od(str(DEFAULT_EDS), 5)
    assert missing_objects(od, REQUIRED) == []
    # the objects the profile relies on have the CiA 402 types and PDO mapping
    assert od[0x6064].data_type == canopen.objectdictionary.INTEGER32 and od[0x6064].pdo_mappable
    assert od[0x6078].data_type == canopen.objectdictionary.INTEGER16 and od[0x6078].pdo_mappable
    assert od[0x6040].data_type == canopen.objectdictionary.UNSIGNED16 and od[0x6040].pdo_mappable
    assert od[0x6060].data_type == canopen.objectdictionary.INTEGER8
    assert od[0x1000].default == 0x00020192  # CiA 402 device profile
    assert od[0x1400][1].default == 0x200 + 5  # $NODEID resolved
    assert od[0x6502].default & 0x200  # cyclic synchronous torque supported
    vendor = match_vendor(load_vendors(), od[0x1018][1].default, od[0x1018][2].default)
    assert vendor.voltage_mode == -1 and vendor.missing_in(od) == []
    assert load_eds(DEFAULT_EDS, 5)[0x6064].name == "Position actual value"


def _without(text: str, index: int) -> str:
    """The EDS without object ``index`` (its section, sub-sections and list entry)."""
    tag = f"{index:04X}"
    text = re.sub(rf"\[{tag}(sub[0-9A-F]+)?\]\n(?:[^\[].*\n|\n)*", "", text)
    return re.sub(rf"^\d+=0x{tag}\n", "", text, flags=re.M)


def test_an_eds_without_a_required_object_is_refused_naming_it(tmp_path: Path) -> None:
    bad = tmp_path / "drive.eds"
    bad.write_text(_without(DEFAULT_EDS.read_text(), 0x6064))
    with pytest.raises(EdsError) as err:
        load_eds(bad)
    msg = str(err.value)
    assert "object 0x6064 (position actual value)" in msg and str(bad) in msg and "\n" not in msg


def test_an_eds_that_does_not_load_is_refused_in_one_line(tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.eds"
    garbage.write_text("this is not an EDS\n[[[\n")
    with pytest.raises(EdsError, match=r"does not load as an EDS") as err:
        load_eds(garbage)
    assert "\n" not in str(err.value)
    with pytest.raises(EdsError, match="no such EDS file"):
        load_eds(tmp_path / "missing.eds")
    with pytest.raises(EdsError, match=r"ends in \.eds"):
        load_eds(tmp_path / "drive.txt")


def test_a_vendor_table_with_a_bad_row_is_refused_naming_the_key(tmp_path: Path) -> None:
    p = tmp_path / "vendors.toml"
    p.write_text('[[vendor]]\nname = "X"\nvendor_id = 7\nvoltage_mode = -1\n')
    with pytest.raises(VendorTableError, match="voltage_mode needs its voltage_demand"):
        load_vendors(p)
    p.write_text('[[vendor]]\nname = "X"\nvendor_id = 7\nwinding_temp = 0x2002\n')
    with pytest.raises(VendorTableError, match="unknown key 'winding_temp'"):
        load_vendors(p)
    p.write_text('[[vendor]]\nname = "X"\nvendor_id = 7\n')
    assert match_vendor(load_vendors(p), 7, 99).prefix == "V00000007"


def test_a_drive_config_with_a_bad_value_is_refused_naming_the_table(tmp_path: Path) -> None:
    p = tmp_path / "drives.toml"
    p.write_text(
        '[defaults]\namplifier_gain = 2.0\n[actuator."EMA-0002"]\nscrew_lead_m = 0.004\nmode = "cst"\n'
    )
    cfg = load_drive_config(p)
    own = cfg.for_actuator("EMA-0002")
    assert (own.amplifier_gain, own.screw_lead_m, own.mode) == (2.0, 0.004, "cst")
    assert cfg.for_actuator("EMA-0001").screw_lead_m is None
    p.write_text('[actuator."EMA-0002"]\ngear_ratio = 0\n')
    with pytest.raises(
        DriveConfigError, match=r'\[actuator."EMA-0002"\]: gear_ratio must be a number above 0'
    ):
        load_drive_config(p)
    p.write_text('[actuator."EMA-0002"]\nknown = {Kt = 0.05, J = 1e-4}\n')
    with pytest.raises(DriveConfigError, match="Kt or J, not both"):
        load_drive_config(p)
