"""Control tables of the AX-12A (Protocol 1.0) and X-series (Protocol 2.0) servos, and unit conversions.

Registers are `name → (address, size)`, little-endian, names as in the ROBOTIS e-Manual in snake case. The
conversions turn register values into SI-ish units at the edge (rad, rad/s, V, °C, load as a signed fraction of
full torque) and back. Pure logic.

Positions: AX-12A 0–1023 over 300°, centre 512 = 0 rad (300°/1024 per tick, so the centre is exact);
X series 0–4095 over 360°, centre 2048 = 0 rad (360°/4096 per tick). Positive radians = increasing ticks (CCW).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Literal



class RegisterError(ValueError):
    """An unknown register name or a value that does not fit a register; the message names it."""


RPM_TO_RAD_S = 2.0 * math.pi / 60.0


@dataclass(frozen=True)
class ControlTable:
    """One servo model's control table and unit conventions."""

    model: str  # model name as ROBOTIS writes it
    model_number: int  # value of register `model_number` (e-Manual)
    protocol: int  # 1 or 2
    registers: Mapping[str, tuple[int, int]]  # name → (address, size in bytes)
    read_only: frozenset[str]  # registers a write must not touch
    signed: frozenset[str]  # registers holding two's-complement values
    defaults: Mapping[str, int]  # factory values (e-Manual); registers not listed start at 0
    eeprom_end: int  # first RAM address; X series refuses EEPROM writes while torque is on
    ticks_max: int  # highest position value (1023 / 4095)
    span_rad: float  # angle in rad spanned by `span_ticks` ticks (300° AX, 360° X)
    span_ticks: int  # ticks in `span_rad` (1024 for 300°, 4096 for 360°)
    centre_ticks: int  # position value that is 0 rad
    speed_unit_rpm: float  # rpm per unit of the speed registers (0.111 AX, 0.229 X)
    speed_encoding: Literal["sign_bit10", "twos"]  # AX present speed/load: bit 10 = direction; X: signed
    max_speed_raw: int  # speed used when the moving speed / profile velocity register is 0 ("as fast as it can")
    load_register: str  # register with the present load (or current)
    load_full_scale: float  # raw magnitude that is full load (1023 AX, 1000 XL430 0.1 % units, current limit XM)
    voltage_register: str  # present (input) voltage register, 0.1 V units
    speed_register: str  # the register that sets the speed of position moves
    present_speed_register: str  # the register with the present speed
    hardware_error_bits: Mapping[int, str] = field(default_factory=dict)  # X: hardware error status bits

    # --- registers -------------------------------------------------------------------------------------------

    def register(self, name: str) -> tuple[int, int]:
        """`(address, size)` of a register; `RegisterError` naming it if the model has none."""
        try:
            return self.registers[name]
        except KeyError:
            raise RegisterError(f"{self.model} has no register {name!r}") from None

    def address(self, name: str) -> int:
        """Address of a register."""
        return self.register(name)[0]

    def size(self, name: str) -> int:
        """Size in bytes of a register."""
        return self.register(name)[1]

    def encode(self, name: str, value: int) -> bytes:
        """Register value → little-endian bytes; `RegisterError` if it does not fit."""
        _, size = self.register(name)
        is_signed = name in self.signed
        try:
            return int(value).to_bytes(size, "little", signed=is_signed)
        except OverflowError:
            raise RegisterError(f"{self.model} {name}: value {value} does not fit {size} byte(s)") from None

    def decode(self, name: str, data: bytes | bytearray) -> int:
        """Little-endian bytes → register value."""
        _, size = self.register(name)
        if len(data) != size:
            raise RegisterError(f"{self.model} {name}: {len(data)} bytes, expected {size}")
        return int.from_bytes(data, "little", signed=name in self.signed)

    def memory_size(self) -> int:
        """Bytes from address 0 to the end of the last register."""
        return max(addr + size for addr, size in self.registers.values())

    # --- position --------------------------------------------------------------------------------------------

    @property
    def rad_per_tick(self) -> float:
        """Angle of one position tick."""
        return self.span_rad / self.span_ticks

    def ticks_to_rad(self, ticks: int | float) -> float:
        """Position value → angle in rad from the centre."""
        return (ticks - self.centre_ticks) * self.rad_per_tick

    def rad_to_ticks(self, rad: float, clamp: bool = False) -> int:
        """Angle in rad from the centre → nearest position value; `RegisterError` out of range unless `clamp`."""
        ticks = round(self.centre_ticks + rad / self.rad_per_tick)
        if 0 <= ticks <= self.ticks_max:
            return ticks
        if clamp:
            return min(max(ticks, 0), self.ticks_max)
        raise RegisterError(f"{self.model} position {rad:.4f} rad is {ticks} ticks, outside 0..{self.ticks_max}")

    def check_ticks(self, ticks: int, what: str = "position") -> int:
        """Return `ticks` if it is a valid position value, else raise `RegisterError` naming `what`."""
        if not isinstance(ticks, int) or isinstance(ticks, bool) or not 0 <= ticks <= self.ticks_max:
            raise RegisterError(f"{self.model} {what} {ticks!r} outside 0..{self.ticks_max}")
        return ticks

    # --- speed -----------------------------------------------------------------------------------------------

    def _signed_magnitude(self, raw: int) -> int:
        if self.speed_encoding == "sign_bit10":
            magnitude = raw & 0x3FF
            return -magnitude if raw & 0x400 else magnitude
        return raw

    def speed_to_rad_s(self, raw: int) -> float:
        """Present speed register → rad/s (signed; positive = increasing ticks)."""
        return self._signed_magnitude(raw) * self.speed_unit_rpm * RPM_TO_RAD_S

    def rad_s_to_moving_speed(self, rad_s: float) -> int:
        """Speed of position moves (magnitude, rad/s) → moving speed / profile velocity value (≥ 1; 0 = maximum)."""
        if rad_s < 0 or not math.isfinite(rad_s):
            raise RegisterError(f"{self.model} moving speed {rad_s} rad/s must be finite and ≥ 0")
        raw = round(rad_s / (self.speed_unit_rpm * RPM_TO_RAD_S))
        return min(max(raw, 1), self.max_speed_raw)

    def moving_speed_to_rad_s(self, raw: int) -> float:
        """Moving speed / profile velocity value → rad/s (0 means the model's maximum speed)."""
        return (raw or self.max_speed_raw) * self.speed_unit_rpm * RPM_TO_RAD_S

    def encode_present_speed(self, rad_s: float) -> int:
        """rad/s → present speed register value (the emulator's side)."""
        raw = round(rad_s / (self.speed_unit_rpm * RPM_TO_RAD_S))
        if self.speed_encoding == "sign_bit10":
            magnitude = min(abs(raw), 0x3FF)
            return magnitude | (0x400 if raw < 0 else 0)
        return raw

    # --- load, voltage, temperature --------------------------------------------------------------------------

    def load_to_fraction(self, raw: int) -> float:
        """Present load register → signed fraction of full load (AX: bit 10 = CW = negative)."""
        return self._signed_magnitude(raw) / self.load_full_scale

    def fraction_to_load(self, fraction: float) -> int:
        """Signed fraction of full load → present load register value (the emulator's side)."""
        raw = round(fraction * self.load_full_scale)
        if self.speed_encoding == "sign_bit10":
            magnitude = min(abs(raw), 0x3FF)
            return magnitude | (0x400 if raw < 0 else 0)
        return raw

    @staticmethod
    def voltage_to_v(raw: int) -> float:
        """Present voltage register (0.1 V units) → V."""
        return raw / 10.0

    @staticmethod
    def temperature_to_c(raw: int) -> float:
        """Present temperature register (1 °C units) → °C."""
        return float(raw)

    def hardware_errors(self, raw: int) -> tuple[str, ...]:
        """X series hardware error status register → names of the bits set."""
        return tuple(name for bit, name in self.hardware_error_bits.items() if raw & (1 << bit))


def _freeze(d: dict[str, tuple[int, int]]) -> Mapping[str, tuple[int, int]]:
    return MappingProxyType(dict(d))


# AX-12A (e-Manual "AX-12/AX-12A"): EEPROM 0–23, RAM 24–49.
_AX_REGISTERS = {
    "model_number": (0, 2),
    "firmware_version": (2, 1),
    "id": (3, 1),
    "baud_rate": (4, 1),
    "return_delay_time": (5, 1),
    "cw_angle_limit": (6, 2),
    "ccw_angle_limit": (8, 2),
    "temperature_limit": (11, 1),
    "min_voltage_limit": (12, 1),
    "max_voltage_limit": (13, 1),
    "max_torque": (14, 2),
    "status_return_level": (16, 1),
    "alarm_led": (17, 1),
    "shutdown": (18, 1),
    "torque_enable": (24, 1),
    "led": (25, 1),
    "cw_compliance_margin": (26, 1),
    "ccw_compliance_margin": (27, 1),
    "cw_compliance_slope": (28, 1),
    "ccw_compliance_slope": (29, 1),
    "goal_position": (30, 2),
    "moving_speed": (32, 2),
    "torque_limit": (34, 2),
    "present_position": (36, 2),
    "present_speed": (38, 2),
    "present_load": (40, 2),
    "present_voltage": (42, 1),
    "present_temperature": (43, 1),
    "registered": (44, 1),
    "moving": (46, 1),
    "lock": (47, 1),
    "punch": (48, 2),
}

AX12A = ControlTable(
    model="AX-12A",
    model_number=12,
    protocol=1,
    registers=_freeze(_AX_REGISTERS),
    read_only=frozenset(
        {
            "model_number",
            "firmware_version",
            "present_position",
            "present_speed",
            "present_load",
            "present_voltage",
            "present_temperature",
            "registered",
            "moving",
        }
    ),
    signed=frozenset(),
    defaults=MappingProxyType(
        {
            "model_number": 12,
            "firmware_version": 24,  # our choice (any recent firmware)
            "id": 1,
            "baud_rate": 1,  # 1 Mbps
            "return_delay_time": 250,  # 2 µs units: 0.5 ms
            "cw_angle_limit": 0,
            "ccw_angle_limit": 1023,
            "temperature_limit": 70,
            "min_voltage_limit": 60,
            "max_voltage_limit": 140,
            "max_torque": 1023,
            "status_return_level": 2,
            "alarm_led": 36,
            "shutdown": 36,
            "cw_compliance_margin": 1,
            "ccw_compliance_margin": 1,
            "cw_compliance_slope": 32,
            "ccw_compliance_slope": 32,
            "goal_position": 512,  # our choice: the emulator powers up centred (a real servo: present position)
            "torque_limit": 1023,
            "present_position": 512,
            "present_voltage": 120,  # our choice: 12.0 V supply
            "present_temperature": 30,  # our choice
            "punch": 32,
        }
    ),
    eeprom_end=24,
    ticks_max=1023,
    span_rad=math.radians(300.0),
    span_ticks=1024,
    centre_ticks=512,
    speed_unit_rpm=0.111,
    speed_encoding="sign_bit10",
    max_speed_raw=1023,
    load_register="present_load",
    load_full_scale=1023.0,
    voltage_register="present_voltage",
    speed_register="moving_speed",
    present_speed_register="present_speed",
)

# X series (e-Manual XL430-W250 / XM430-W350, Protocol 2.0): EEPROM 0–63, RAM 64–.
_X_REGISTERS = {
    "model_number": (0, 2),
    "model_information": (2, 4),
    "firmware_version": (6, 1),
    "id": (7, 1),
    "baud_rate": (8, 1),
    "return_delay_time": (9, 1),
    "drive_mode": (10, 1),
    "operating_mode": (11, 1),
    "secondary_id": (12, 1),
    "protocol_type": (13, 1),
    "homing_offset": (20, 4),
    "moving_threshold": (24, 4),
    "temperature_limit": (31, 1),
    "max_voltage_limit": (32, 2),
    "min_voltage_limit": (34, 2),
    "pwm_limit": (36, 2),
    "current_limit": (38, 2),
    "velocity_limit": (44, 4),
    "max_position_limit": (48, 4),
    "min_position_limit": (52, 4),
    "shutdown": (63, 1),
    "torque_enable": (64, 1),
    "led": (65, 1),
    "status_return_level": (68, 1),
    "registered_instruction": (69, 1),
    "hardware_error_status": (70, 1),
    "velocity_i_gain": (76, 2),
    "velocity_p_gain": (78, 2),
    "position_d_gain": (80, 2),
    "position_i_gain": (82, 2),
    "position_p_gain": (84, 2),
    "feedforward_2nd_gain": (88, 2),
    "feedforward_1st_gain": (90, 2),
    "bus_watchdog": (98, 1),
    "goal_pwm": (100, 2),
    "goal_current": (102, 2),
    "goal_velocity": (104, 4),
    "profile_acceleration": (108, 4),
    "profile_velocity": (112, 4),
    "goal_position": (116, 4),
    "realtime_tick": (120, 2),
    "moving": (122, 1),
    "moving_status": (123, 1),
    "present_pwm": (124, 2),
    "present_load": (126, 2),  # XL430: 0.1 % of full torque; XM430 names it present_current (2.69 mA units)
    "present_velocity": (128, 4),
    "present_position": (132, 4),
    "velocity_trajectory": (136, 4),
    "position_trajectory": (140, 4),
    "present_input_voltage": (144, 2),
    "present_temperature": (146, 1),
}

X_HARDWARE_ERROR_BITS: Mapping[int, str] = MappingProxyType(
    {0: "input_voltage", 2: "overheating", 3: "motor_encoder", 4: "electrical_shock", 5: "overload"}
)
"""X series hardware error status (address 70): bit → name. Any bit set raises the alert bit of every status."""

_X_READ_ONLY = frozenset(
    {
        "model_number",
        "model_information",
        "firmware_version",
        "registered_instruction",
        "hardware_error_status",
        "realtime_tick",
        "moving",
        "moving_status",
        "present_pwm",
        "present_load",
        "present_current",
        "present_velocity",
        "present_position",
        "velocity_trajectory",
        "position_trajectory",
        "present_input_voltage",
        "present_temperature",
    }
)
_X_SIGNED = frozenset(
    {
        "homing_offset",
        "goal_pwm",
        "goal_current",
        "goal_velocity",
        "present_pwm",
        "present_load",
        "present_current",
        "present_velocity",
        "present_position",
        "velocity_trajectory",
        "position_trajectory",
    }
)


def _x_defaults(model_number: int, **extra: int) -> Mapping[str, int]:
    d = {
        "model_number": model_number,
        "firmware_version": 45,  # our choice (any recent firmware)
        "id": 1,
        "baud_rate": 1,  # 57600 bps: the X series factory default (3 = 1 Mbps)
        "return_delay_time": 250,  # 2 µs units: 0.5 ms
        "operating_mode": 3,  # position control
        "protocol_type": 2,
        "moving_threshold": 10,
        "temperature_limit": 80,
        "max_voltage_limit": 160,
        "min_voltage_limit": 95,
        "pwm_limit": 885,
        "velocity_limit": 265,  # 0.229 rpm units: about 60 rpm
        "max_position_limit": 4095,
        "min_position_limit": 0,
        "shutdown": 52,
        "status_return_level": 2,
        "velocity_i_gain": 1000,
        "velocity_p_gain": 100,
        "position_p_gain": 800,
        "goal_position": 2048,  # our choice: the emulator powers up centred
        "present_position": 2048,
        "present_input_voltage": 120,  # our choice: 12.0 V supply
        "present_temperature": 30,  # our choice
    }
    d.update(extra)
    return MappingProxyType(d)


def _x_table(model: str, model_number: int, load_register: str, load_full_scale: float, **extra: int) -> ControlTable:
    registers = dict(_X_REGISTERS)
    if load_register != "present_load":
        registers[load_register] = registers.pop("present_load")
    return ControlTable(
        model=model,
        model_number=model_number,
        protocol=2,
        registers=_freeze(registers),
        read_only=_X_READ_ONLY & registers.keys(),
        signed=_X_SIGNED & registers.keys(),
        defaults=_x_defaults(model_number, **extra),
        eeprom_end=64,
        ticks_max=4095,
        span_rad=2.0 * math.pi,
        span_ticks=4096,
        centre_ticks=2048,
        speed_unit_rpm=0.229,
        speed_encoding="twos",
        max_speed_raw=265,
        load_register=load_register,
        load_full_scale=load_full_scale,
        voltage_register="present_input_voltage",
        speed_register="profile_velocity",
        present_speed_register="present_velocity",
        hardware_error_bits=X_HARDWARE_ERROR_BITS,
    )


XL430_W250 = _x_table("XL430-W250", 1060, "present_load", 1000.0)
"""XL430-W250: present load in 0.1 % of full torque (±1000)."""

XM430_W350 = _x_table("XM430-W350", 1020, "present_current", 1193.0, current_limit=1193)
"""XM430-W350: present current in 2.69 mA units; load fraction = current / current limit (1193 = 3.2 A)."""

MODELS: Mapping[str, ControlTable] = MappingProxyType(
    {t.model: t for t in (AX12A, XL430_W250, XM430_W350)}
)
"""Known models by name."""

DEFAULT_TABLE: Mapping[int, ControlTable] = MappingProxyType({1: AX12A, 2: XL430_W250})
"""The table the bus helpers assume when none is given, per protocol."""


def table_for(model: str | ControlTable) -> ControlTable:
    """Look a model up by name (a `ControlTable` passes through); `RegisterError` naming unknown models."""
    if isinstance(model, ControlTable):
        return model
    try:
        return MODELS[model]
    except KeyError:
        raise RegisterError(f"unknown servo model {model!r}; known: {', '.join(MODELS)}") from None


def table_for_model_number(model_number: int) -> ControlTable | None:
    """The table of a model number read from a servo, or None if we do not know it."""
    for table in MODELS.values():
        if table.model_number == model_number:
            return table
    return None


__all__ = [
    "AX12A",
    "DEFAULT_TABLE",
    "MODELS",
    "XL430_W250",
    "XM430_W350",
    "X_HARDWARE_ERROR_BITS",
    "ControlTable",
    "RegisterError",
    "table_for",
    "table_for_model_number",
]
