"""CiA 402 unit scaling, the interpolation period, and the drive mode -> test matrix (pure)."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from actuator.model.params import Constants
from gateway.cia402.drive_test import interpolation_period
from gateway.cia402.identity import DriveIdentity, choose_mode
from gateway.cia402.scaling import Scaling
from gateway.cia402.vendors import UNKNOWN, load_vendors

SCALING = Scaling(10000, 1000, 50000, 1, 1e-7, 5000, 250, 2000)


def test_scaling_reads_the_factor_objects_and_round_trips_to_one_step() -> None:
    s = SCALING
    assert (s.gear_ratio, s.screw_lead_m, s.rated_current_a, s.current_limit_a) == pytest.approx(
        (10.0, 0.005, 5.0, 10.0)
    )
    assert s.torque_constant == pytest.approx(0.05)  # 250 mN m / 5 A
    # motor speed through the screw: 1 rad/s at the motor is lead / (2 pi N) m/s at the screw
    assert s.speed_rad_s(s.speed_raw(100.0)) == pytest.approx(100.0, abs=2 * math.pi * 10 / 0.005 * 1e-7)
    assert s.position_m(s.position_raw(0.0123456)) == pytest.approx(0.0123456, abs=0.5e-7)
    assert s.current_a(s.current_raw(1.2345)) == pytest.approx(1.2345, abs=2.5e-3)
    assert s.torque_to_current_a(s.current_to_torque_raw(-0.7)) == pytest.approx(-0.7, abs=2.5e-3)
    assert Scaling(10, 0, 1, 1, 1e-6, 5000, None, 1000).problems() == [
        "gear ratio shaft revolutions (0x6091 sub 2) is 0: it must be above 0"
    ]


@pytest.mark.parametrize(("period", "expected"), [(1e-3, (1, -3)), (2.5e-3, (25, -4)), (1 / 4000, (25, -5))])
def test_interpolation_period_is_value_times_ten_to_the_index(
    period: float, expected: tuple[int, int]
) -> None:
    pair = interpolation_period(period)
    assert pair == expected and pair[0] * 10.0 ** pair[1] == pytest.approx(period)


@pytest.mark.parametrize("period", [625e-6, 333e-6, 1.0 / 3000])
def test_a_period_0x60c2_cannot_express_is_none_not_a_wrong_one(period: float) -> None:
    # it used to fall back to 1 ms: a drive interpolating at the wrong period, silently
    assert interpolation_period(period) is None


def _ident(modes: int, vendor_row: bool = True, torque: int | None = 250) -> DriveIdentity:
    vendor = load_vendors()[0] if vendor_row else UNKNOWN
    return DriveIdentity(
        1, 1, 1, 0, 1, vendor, replace(SCALING, rated_torque_mnm=torque), Constants(), 24.0, 10.0, modes, 100
    )


def test_the_test_that_fits_the_drive() -> None:
    assert choose_mode(_ident(0x10200))[0] == "voltage"  # voltage mode (bit 16) and CST: all six
    assert choose_mode(_ident(0x00200))[0] == "cst"  # CST only: the mechanical test
    assert choose_mode(_ident(0x10200, vendor_row=False))[0] == "cst"  # no vendor row: no voltage mode
    mode, why = choose_mode(_ident(0x00080))  # CSP only
    assert mode is None and "neither a voltage mode" in why and "0x00000080" in why
    assert choose_mode(_ident(0x00200, torque=None))[0] is None  # CST without a rated torque
    assert choose_mode(_ident(0x10200), "cst")[0] == "cst"  # the config file forces it
    assert choose_mode(_ident(0x00200), "voltage")[0] is None
