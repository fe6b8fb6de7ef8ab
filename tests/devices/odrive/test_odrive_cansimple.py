"""The CANSimple codec: the golden vector of docs/DEVICES.md §5.2, the firmware-dependent heartbeat, round trips,
bad input."""
from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from services.devices.odrive import cansimple as cs
from services.devices.odrive.cansimple import AxisState, CanFrame, CanSimpleError, Heartbeat

f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
nodes = st.integers(0, cs.MAX_NODE_ID)


def test_golden_node_3_at_1_5_turns_per_second():
    frame = cs.set_input_vel(3, 1.5)
    assert frame.arbitration_id == 0x06D
    assert frame.data == bytes.fromhex("00 00 C0 3F 00 00 00 00")
    assert (frame.node, frame.cmd) == (3, cs.SET_INPUT_VEL) == cs.split_id(0x06D)
    assert not frame.is_remote


def test_ids_and_fixed_payloads():
    assert cs.arbitration_id(0, cs.HEARTBEAT) == 0x001
    assert cs.arbitration_id(1, cs.SET_AXIS_STATE) == 0x027
    assert cs.arbitration_id(63, 31) == 0x7FF
    assert cs.set_axis_state(1, AxisState.CLOSED_LOOP_CONTROL) == CanFrame(0x027, bytes([8, 0, 0, 0]))
    assert cs.set_axis_state(0, AxisState.IDLE) == CanFrame(0x007, bytes([1, 0, 0, 0]))
    assert cs.encoder_estimates(2, 1.0, -2.0) == CanFrame(0x049, bytes.fromhex("0000803f 000000c0"))
    assert cs.clear_errors(1, "0.6") == CanFrame(0x038, b"\x00")
    assert cs.clear_errors(1, "0.5") == CanFrame(0x038, b"")
    req = cs.request_encoder_estimates(1)
    assert (req.arbitration_id, req.is_remote, req.dlc, req.data) == (0x029, True, 8, b"")
    # set input pos: float turns, then int16 feed-forwards in 0.001 units
    assert cs.set_input_pos(0, 2.0, 1.5, -0.25).data == struct.pack("<fhh", 2.0, 1500, -250)


def test_heartbeat_layout_differs_between_firmware_0_5_and_0_6():
    data = bytes([0x00, 0x08, 0x00, 0x00, 8, 1, 0, 0x81])
    old = cs.decode_heartbeat(data, "0.5")
    assert old == Heartbeat(axis_error=0x800, axis_state=8, motor_error=True, encoder_error=False,
                            controller_error=True, trajectory_done=True)
    new = cs.decode_heartbeat(data, "0.6")
    assert new == Heartbeat(axis_error=0x800, axis_state=8, procedure_result=1, trajectory_done=False)
    assert old.has_error and new.has_error and new.state_name == "closed_loop_control"
    # the flags alone make an error in 0.5; in 0.6 byte 5 is a procedure result, not an error
    flags_only = bytes([0, 0, 0, 0, 1, 1, 0, 0])
    assert cs.decode_heartbeat(flags_only, "0.5").has_error
    assert not cs.decode_heartbeat(flags_only, "0.6").has_error
    assert cs.heartbeat(0, Heartbeat(0, 8, trajectory_done=True), "0.6").data == bytes([0, 0, 0, 0, 8, 0, 1, 0])
    assert cs.heartbeat(0, Heartbeat(0, 8, trajectory_done=True), "0.5").data == bytes([0, 0, 0, 0, 8, 0, 0, 0x80])
    # a short (old firmware) heartbeat still gives error and state
    assert cs.decode_heartbeat(bytes([0, 0, 0, 0, 1]), "0.5") == Heartbeat(0, 1)


@given(nodes, f32, f32)
def test_velocity_and_estimates_round_trip(node, a, b):
    frame = cs.set_input_vel(node, a, b)
    assert cs.split_id(frame.arbitration_id) == (node, cs.SET_INPUT_VEL)
    assert cs.decode_set_input_vel(frame.data) == (a, b)
    assert cs.decode_encoder_estimates(cs.encoder_estimates(node, a, b).data) == (a, b)


@given(nodes, st.integers(0, 2**32 - 1), st.integers(0, 255), st.booleans(), st.booleans(), st.booleans(),
       st.booleans(), st.integers(0, 255))
def test_heartbeat_round_trips_in_both_layouts(node, error, state, motor, encoder, controller, done, result):
    old = Heartbeat(error, state, motor, encoder, controller, done)
    assert cs.decode_heartbeat(cs.heartbeat(node, old, "0.5").data, "0.5") == old
    new = Heartbeat(error, state, trajectory_done=done, procedure_result=result)
    assert cs.decode_heartbeat(cs.heartbeat(node, new, "0.6").data, "0.6") == new


@given(nodes, f32, st.integers(-32768, 32767), st.integers(-32768, 32767))
def test_input_pos_round_trips(node, pos, vel_units, torque_units):
    frame = cs.set_input_pos(node, pos, vel_units * 0.001, torque_units * 0.001)
    p, v, t = cs.decode_set_input_pos(frame.data)
    assert p == pos and v == pytest.approx(vel_units * 0.001) and t == pytest.approx(torque_units * 0.001)


@pytest.mark.parametrize("call, field", [
    (lambda: cs.set_input_vel(64, 1.0), "node id"),
    (lambda: cs.set_input_vel(-1, 1.0), "node id"),
    (lambda: cs.set_input_vel(0, math.nan), "velocity"),
    (lambda: cs.set_input_vel(0, math.inf), "velocity"),
    (lambda: cs.set_input_vel(0, 1e39), "velocity"),
    (lambda: cs.set_input_vel(0, 1.0, math.nan), "torque_ff"),
    (lambda: cs.set_input_pos(0, 1.0, 40.0), "vel_ff"),
    (lambda: cs.arbitration_id(0, 32), "command id"),
    (lambda: cs.split_id(0x800), "arbitration id"),
    (lambda: cs.decode_heartbeat(b"\x00\x00", "0.6"), "heartbeat"),
    (lambda: cs.decode_heartbeat(bytes(8), "0.4"), "firmware"),
    (lambda: cs.decode_encoder_estimates(bytes(7)), "encoder estimates"),
    (lambda: cs.decode_set_axis_state(b""), "set axis state"),
])
def test_bad_input_raises_a_value_error_naming_the_field(call, field):
    with pytest.raises(CanSimpleError, match=field):
        call()
    assert issubclass(CanSimpleError, ValueError)
