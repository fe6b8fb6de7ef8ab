"""The fake ODrive axis alone (pure, time passed in): cyclic frames, state changes, integration, errors."""
from __future__ import annotations

import pytest

from services.devices.odrive import cansimple as cs
from services.devices.odrive.cansimple import AxisState
from services.devices.odrive.fake_node import FakeAxis, FakeAxisConfig


def by_cmd(frames, cmd):
    return [f for f in frames if f.cmd == cmd]


def test_heartbeats_every_100_ms_and_estimates_every_10_ms():
    axis = FakeAxis(2, FakeAxisConfig(firmware="0.5"), now=0.0)
    frames = []
    t = 0.0
    while t <= 1.0 + 1e-9:
        frames += axis.advance(t)
        t += 0.001
    beats = by_cmd(frames, cs.HEARTBEAT)
    assert len(beats) == 11 and all(f.node == 2 for f in beats)
    assert cs.decode_heartbeat(beats[0].data, "0.5") == cs.Heartbeat(0, AxisState.IDLE)
    assert len(by_cmd(frames, cs.GET_ENCODER_ESTIMATES)) == 101


def test_velocity_is_integrated_only_in_closed_loop():
    axis = FakeAxis(0, now=0.0)
    axis.handle(cs.set_input_vel(0, 2.0), 0.0)
    axis.advance(1.0)
    assert axis.position == 0.0 and axis.velocity == 0.0      # idle: the motor is unpowered
    axis.handle(cs.set_axis_state(0, AxisState.CLOSED_LOOP_CONTROL), 1.0)
    axis.advance(2.5)
    assert axis.position == pytest.approx(3.0) and axis.velocity == 2.0
    assert cs.decode_encoder_estimates(axis.handle(cs.request_encoder_estimates(0), 2.5)[0].data) == \
        pytest.approx((3.0, 2.0))
    axis.handle(cs.set_axis_state(0, AxisState.IDLE), 2.5)
    axis.advance(3.0)
    assert axis.position == pytest.approx(3.0) and axis.input_vel == 0.0
    assert axis.handle(cs.set_input_vel(1, 5.0), 3.0) == [] and axis.input_vel == 0.0  # another node's


def test_an_error_disarms_and_blocks_closed_loop_until_cleared():
    axis = FakeAxis(1, now=0.0)
    axis.handle(cs.set_axis_state(1, AxisState.CLOSED_LOOP_CONTROL), 0.0)
    axis.handle(cs.set_input_vel(1, 1.0), 0.0)
    axis.inject_error(0x800)
    assert axis.state == AxisState.IDLE and axis.heartbeat().axis_error == 0x800
    axis.handle(cs.set_axis_state(1, AxisState.CLOSED_LOOP_CONTROL), 0.1)
    assert axis.state == AxisState.IDLE and axis.heartbeat().procedure_result == 1
    axis.handle(cs.clear_errors(1), 0.2)
    axis.handle(cs.set_axis_state(1, AxisState.CLOSED_LOOP_CONTROL), 0.3)
    assert axis.state == AxisState.CLOSED_LOOP_CONTROL and axis.heartbeat().axis_error == 0
    axis.handle(cs.estop(1), 0.4)
    assert axis.state == AxisState.IDLE and axis.error


def test_a_silent_axis_sends_nothing():
    axis = FakeAxis(0, now=0.0)
    axis.heartbeats_on = False
    assert axis.advance(0.5) == []
    axis.heartbeats_on = True
    assert by_cmd(axis.advance(0.6), cs.HEARTBEAT)
