"""Pure codec of ODrive CANSimple (docs/DEVICES.md §5.2). Nothing here does I/O or imports python-can.

- 11-bit arbitration id = ``node_id << 5 | cmd`` (node 0..63, cmd 0..31); payloads little-endian.
- ``0x01`` heartbeat (node → host, cyclic): ``axis_error`` u32, ``axis_state`` u8, then three bytes whose meaning
  depends on the firmware — 0.5: motor error flag, encoder error flag, controller flags (bit 0 error, bit 7
  trajectory done); 0.6: procedure result, trajectory-done flag (bit 0), reserved. Hence ``firmware``.
- ``0x07`` set axis state (u32: 1 idle, 8 closed loop); ``0x09`` encoder estimates ``<ff`` (position turns,
  velocity turns/s; cyclic, or the answer to a remote frame); ``0x0C`` set input position ``<fhh`` (turns,
  velocity feed-forward and torque feed-forward in 0.001 units); ``0x0D`` set input velocity ``<ff``
  (turns/s, torque feed-forward Nm); ``0x18`` clear errors (0.6: one ``identify`` byte; 0.5: no data).

Golden: node 3 at 1.5 turns/s → id ``0x06D``, data ``00 00 C0 3F 00 00 00 00``.

Units: the drive's own (turns, turns/s) — wheel metres are converted in the service, from the wheel radius.
"""
from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

HEARTBEAT = 0x01
ESTOP = 0x02
SET_AXIS_STATE = 0x07
GET_ENCODER_ESTIMATES = 0x09
SET_INPUT_POS = 0x0C
SET_INPUT_VEL = 0x0D
CLEAR_ERRORS = 0x18

CMD_BITS = 5
MAX_NODE_ID = 0x3F            # 6 bits of an 11-bit id
MAX_CMD = (1 << CMD_BITS) - 1
FIRMWARES = ("0.5", "0.6")    # heartbeat layouts (module docstring)
FEEDFORWARD_SCALE = 0.001     # units of the int16 feed-forwards of set input position

CMD_NAMES = {HEARTBEAT: "heartbeat", ESTOP: "estop", SET_AXIS_STATE: "set_axis_state",
             GET_ENCODER_ESTIMATES: "encoder_estimates", SET_INPUT_POS: "set_input_pos",
             SET_INPUT_VEL: "set_input_vel", CLEAR_ERRORS: "clear_errors"}


class AxisState(IntEnum):
    """ODrive axis states (the same numbers in firmware 0.5 and 0.6)."""

    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    ENCODER_INDEX_SEARCH = 6
    ENCODER_OFFSET_CALIBRATION = 7
    CLOSED_LOOP_CONTROL = 8
    LOCKIN_SPIN = 9
    ENCODER_DIR_FIND = 10
    HOMING = 11
    ENCODER_HALL_POLARITY_CALIBRATION = 12
    ENCODER_HALL_PHASE_CALIBRATION = 13


def state_name(state: int) -> str:
    """``"closed_loop_control"`` for 8, ``"unknown_42"`` for a number the enum lacks."""
    try:
        return AxisState(state).name.lower()
    except ValueError:
        return f"unknown_{state}"


class CanSimpleError(ValueError):
    """A field out of range or a payload of the wrong length; the message names the field."""


@dataclass(frozen=True)
class CanFrame:
    """One classic CAN frame, independent of python-can."""

    arbitration_id: int   # 11-bit standard id
    data: bytes = b""     # 0..8 bytes
    is_remote: bool = False  # a remote (RTR) frame: a request for the message with this id
    dlc: int | None = None   # data length code of a remote frame (ODrive expects 8); None: len(data)

    @property
    def node(self) -> int:
        return self.arbitration_id >> CMD_BITS

    @property
    def cmd(self) -> int:
        return self.arbitration_id & MAX_CMD


# --- ids and fields ---------------------------------------------------------------------------------------------

def _int(value: int, field: str, lo: int, hi: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise CanSimpleError(f"{field} must be an integer {lo}..{hi}, got {value!r}")
    return value


def _f32(value: float, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise CanSimpleError(f"{field} must be a finite number, got {value!r}")
    if abs(value) > 3.4028234663852886e38:
        raise CanSimpleError(f"{field} {value} does not fit a float32")
    return float(value)


def check_firmware(firmware: str) -> str:
    if firmware not in FIRMWARES:
        raise CanSimpleError(f"firmware must be one of {', '.join(FIRMWARES)}, got {firmware!r}")
    return firmware


def arbitration_id(node: int, cmd: int) -> int:
    """``node << 5 | cmd``."""
    return _int(node, "node id", 0, MAX_NODE_ID) << CMD_BITS | _int(cmd, "command id", 0, MAX_CMD)


def split_id(arbitration_id: int) -> tuple[int, int]:
    """``(node, cmd)`` of an 11-bit id."""
    _int(arbitration_id, "arbitration id", 0, 0x7FF)
    return arbitration_id >> CMD_BITS, arbitration_id & MAX_CMD


def _frame(node: int, cmd: int, data: bytes) -> CanFrame:
    return CanFrame(arbitration_id(node, cmd), data)


def _need(data: bytes, n: int, what: str) -> bytes:
    if len(data) < n:
        raise CanSimpleError(f"{what} payload needs {n} bytes, got {len(data)}")
    return bytes(data)


# --- host → node ---------------------------------------------------------------------------------------------

def set_axis_state(node: int, state: int) -> CanFrame:
    """0x07: request axis state ``state`` (``AxisState.IDLE``, ``AxisState.CLOSED_LOOP_CONTROL``, ...)."""
    return _frame(node, SET_AXIS_STATE, struct.pack("<I", _int(int(state), "axis state", 0, 0xFFFFFFFF)))


def set_input_vel(node: int, velocity: float, torque_ff: float = 0.0) -> CanFrame:
    """0x0D: velocity setpoint in turns/s (and torque feed-forward, Nm)."""
    return _frame(node, SET_INPUT_VEL, struct.pack("<ff", _f32(velocity, "velocity"), _f32(torque_ff, "torque_ff")))


def set_input_pos(node: int, position: float, vel_ff: float = 0.0, torque_ff: float = 0.0) -> CanFrame:
    """0x0C: position setpoint in turns, feed-forwards in turns/s and Nm (sent as int16 × 0.001)."""
    parts = []
    for name, value in (("vel_ff", vel_ff), ("torque_ff", torque_ff)):
        raw = round(_f32(value, name) / FEEDFORWARD_SCALE)
        parts.append(_int(raw, f"{name} (0.001 units)", -32768, 32767))
    return _frame(node, SET_INPUT_POS, struct.pack("<fhh", _f32(position, "position"), *parts))


def clear_errors(node: int, firmware: str = "0.6") -> CanFrame:
    """0x18: clear the errors (0.6 takes an ``identify`` byte, sent as 0; 0.5 takes no data)."""
    return _frame(node, CLEAR_ERRORS, b"\x00" if check_firmware(firmware) == "0.6" else b"")


def estop(node: int) -> CanFrame:
    """0x02: emergency stop (the axis disarms with an error)."""
    return _frame(node, ESTOP, b"")


def request_encoder_estimates(node: int) -> CanFrame:
    """0x09 as a remote frame: ask the node for its encoder estimates now."""
    return CanFrame(arbitration_id(node, GET_ENCODER_ESTIMATES), b"", is_remote=True, dlc=8)


def decode_set_axis_state(data: bytes) -> int:
    return struct.unpack_from("<I", _need(data, 4, "set axis state"))[0]


def decode_set_input_vel(data: bytes) -> tuple[float, float]:
    """(velocity turns/s, torque_ff Nm)."""
    return struct.unpack_from("<ff", _need(data, 8, "set input velocity"))


def decode_set_input_pos(data: bytes) -> tuple[float, float, float]:
    """(position turns, vel_ff turns/s, torque_ff Nm)."""
    pos, vel, torque = struct.unpack_from("<fhh", _need(data, 8, "set input position"))
    return pos, vel * FEEDFORWARD_SCALE, torque * FEEDFORWARD_SCALE


# --- node → host ---------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Heartbeat:
    """0x01 of one axis. The three flag fields exist in 0.5 only, ``procedure_result`` in 0.6 only."""

    axis_error: int = 0               # u32 error bits (0: none)
    axis_state: int = AxisState.IDLE  # current AxisState
    motor_error: bool = False         # 0.5: the motor has an error
    encoder_error: bool = False       # 0.5: the encoder has an error
    controller_error: bool = False    # 0.5: the controller has an error
    trajectory_done: bool = False     # both: the trajectory planner is done
    procedure_result: int = 0         # 0.6: result of the last procedure (0 success)

    @property
    def has_error(self) -> bool:
        return bool(self.axis_error) or self.motor_error or self.encoder_error or self.controller_error

    @property
    def state_name(self) -> str:
        return state_name(self.axis_state)


def heartbeat(node: int, hb: Heartbeat, firmware: str = "0.6") -> CanFrame:
    """Encode a heartbeat as ``firmware`` lays it out (the fake node sends these)."""
    error = _int(hb.axis_error, "axis_error", 0, 0xFFFFFFFF)
    state = _int(int(hb.axis_state), "axis_state", 0, 255)
    if check_firmware(firmware) == "0.5":
        flags = (int(hb.controller_error) | int(hb.trajectory_done) << 7)
        data = struct.pack("<IBBBB", error, state, int(hb.motor_error), int(hb.encoder_error), flags)
    else:
        data = struct.pack("<IBBBB", error, state, _int(hb.procedure_result, "procedure_result", 0, 255),
                           int(hb.trajectory_done), 0)
    return _frame(node, HEARTBEAT, data)


def decode_heartbeat(data: bytes, firmware: str = "0.6") -> Heartbeat:
    """A heartbeat payload (at least error and state; missing trailing bytes read as 0)."""
    data = _need(data, 5, "heartbeat").ljust(8, b"\x00")
    error, state, b5, b6, b7 = struct.unpack_from("<IBBBB", data)
    if check_firmware(firmware) == "0.5":
        return Heartbeat(error, state, motor_error=bool(b5), encoder_error=bool(b6),
                         controller_error=bool(b7 & 0x01), trajectory_done=bool(b7 & 0x80))
    return Heartbeat(error, state, trajectory_done=bool(b6 & 0x01), procedure_result=b5)


def encoder_estimates(node: int, position: float, velocity: float) -> CanFrame:
    """0x09 answer: position turns, velocity turns/s."""
    return _frame(node, GET_ENCODER_ESTIMATES,
                  struct.pack("<ff", _f32(position, "position"), _f32(velocity, "velocity")))


def decode_encoder_estimates(data: bytes) -> tuple[float, float]:
    """(position turns, velocity turns/s)."""
    return struct.unpack_from("<ff", _need(data, 8, "encoder estimates"))
