"""Control tables and unit conversions."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from services.devices.dynamixel.control_tables import (
    AX12A,
    MODELS,
    XL430_W250,
    XM430_W350,
    RegisterError,
    table_for,
    table_for_model_number,
)


def test_addresses_from_devices_md() -> None:
    ax = AX12A.registers
    assert ax["id"] == (3, 1) and ax["baud_rate"] == (4, 1) and ax["return_delay_time"] == (5, 1)
    assert ax["cw_angle_limit"] == (6, 2) and ax["ccw_angle_limit"] == (8, 2)
    assert ax["status_return_level"] == (16, 1) and ax["torque_enable"] == (24, 1) and ax["led"] == (25, 1)
    assert ax["goal_position"] == (30, 2) and ax["moving_speed"] == (32, 2)
    assert ax["present_position"] == (36, 2) and ax["present_speed"] == (38, 2) and ax["present_load"] == (40, 2)
    x = XL430_W250.registers
    assert x["id"] == (7, 1) and x["baud_rate"] == (8, 1) and x["return_delay_time"] == (9, 1)
    assert x["operating_mode"] == (11, 1) and x["homing_offset"] == (20, 4)
    assert x["max_position_limit"] == (48, 4) and x["min_position_limit"] == (52, 4)
    assert x["torque_enable"] == (64, 1) and x["led"] == (65, 1) and x["hardware_error_status"] == (70, 1)
    assert x["goal_velocity"] == (104, 4) and x["goal_position"] == (116, 4)
    assert x["present_load"] == (126, 2) and x["present_velocity"] == (128, 4) and x["present_position"] == (132, 4)
    assert XM430_W350.registers["present_current"] == (126, 2)


def test_tables_do_not_overlap() -> None:
    for table in MODELS.values():
        spans = sorted(table.registers.values())
        for (a, n), (b, _) in zip(spans, spans[1:]):
            assert a + n <= b, f"{table.model}: register at {a} overlaps {b}"
        assert table.read_only <= table.registers.keys()
        assert table.signed <= table.registers.keys()


def test_positions() -> None:
    assert AX12A.ticks_to_rad(512) == 0.0
    assert AX12A.ticks_to_rad(0) == pytest.approx(-math.radians(150))
    assert AX12A.rad_to_ticks(0.0) == 512
    assert AX12A.ticks_to_rad(1023) == pytest.approx(math.radians(150 - 300 / 1024))  # 300°/1024 per tick
    assert AX12A.rad_to_ticks(math.radians(150), clamp=True) == 1023
    assert XL430_W250.ticks_to_rad(2048) == 0.0
    assert XL430_W250.ticks_to_rad(3072) == pytest.approx(math.pi / 2)
    assert XL430_W250.rad_to_ticks(-math.pi) == 0
    with pytest.raises(RegisterError, match="outside 0..4095"):
        XL430_W250.rad_to_ticks(math.pi)
    assert XL430_W250.rad_to_ticks(math.pi, clamp=True) == 4095
    with pytest.raises(RegisterError, match="goal of id 3 1024 outside 0..1023"):
        AX12A.check_ticks(1024, "goal of id 3")


@given(st.integers(0, 1023))
def test_ax_ticks_round_trip(ticks: int) -> None:
    assert AX12A.rad_to_ticks(AX12A.ticks_to_rad(ticks)) == ticks


@given(st.integers(0, 4095))
def test_x_ticks_round_trip(ticks: int) -> None:
    assert XL430_W250.rad_to_ticks(XL430_W250.ticks_to_rad(ticks)) == ticks


def test_speed_load_voltage_temperature() -> None:
    rpm = 2 * math.pi / 60
    assert AX12A.speed_to_rad_s(100) == pytest.approx(11.1 * rpm)
    assert AX12A.speed_to_rad_s(1024 + 100) == pytest.approx(-11.1 * rpm)  # bit 10: clockwise
    assert AX12A.encode_present_speed(-11.1 * rpm) == 1024 + 100
    assert XL430_W250.speed_to_rad_s(-100) == pytest.approx(-22.9 * rpm)
    assert AX12A.moving_speed_to_rad_s(0) == pytest.approx(1023 * 0.111 * rpm)  # 0 = maximum
    assert AX12A.rad_s_to_moving_speed(11.1 * rpm) == 100
    assert AX12A.rad_s_to_moving_speed(0.0) == 1  # never 0, which would mean "as fast as possible"
    with pytest.raises(RegisterError, match="moving speed -1"):
        AX12A.rad_s_to_moving_speed(-1)
    assert AX12A.load_to_fraction(1023) == 1.0
    assert AX12A.load_to_fraction(1024 + 512) == pytest.approx(-512 / 1023)
    assert AX12A.fraction_to_load(-0.5) == 1024 + 512
    assert XL430_W250.load_to_fraction(-500) == -0.5
    assert XM430_W350.load_to_fraction(1193) == 1.0
    assert AX12A.voltage_to_v(123) == pytest.approx(12.3)
    assert XL430_W250.temperature_to_c(41) == 41.0
    assert XL430_W250.hardware_errors(0b100101) == ("input_voltage", "overheating", "overload")


def test_encode_decode_registers() -> None:
    assert XL430_W250.encode("present_position", -1) == b"\xff\xff\xff\xff"
    assert XL430_W250.decode("present_velocity", b"\xff\xff\xff\xff") == -1
    assert AX12A.encode("goal_position", 512) == b"\x00\x02"
    with pytest.raises(RegisterError, match="goal_position: value 70000 does not fit 2 byte"):
        AX12A.encode("goal_position", 70000)
    with pytest.raises(RegisterError, match="no register 'present_current'"):
        XL430_W250.register("present_current")


def test_lookup() -> None:
    assert table_for("AX-12A") is AX12A
    assert table_for(XM430_W350) is XM430_W350
    assert table_for_model_number(1060) is XL430_W250
    assert table_for_model_number(9999) is None
    with pytest.raises(RegisterError, match="unknown servo model 'MX-28'"):
        table_for("MX-28")
