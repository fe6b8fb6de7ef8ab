"""The python-can driver against the fake ODrive node on a virtual bus (and on udp_multicast where possible)."""
from __future__ import annotations

import uuid

import pytest

from services.devices.odrive import cansimple as cs
from services.devices.odrive.cansimple import AxisState
from services.devices.odrive.driver import OdriveConnectionError, OdriveDriver, OdriveDriverConfig
from services.devices.odrive.fake_node import FakeAxisConfig, FakeOdrive
from support import free_port

from odrive_support import multicast_works


@pytest.fixture(params=["0.5", "0.6"])
def rig(request):
    channel = f"drv-{uuid.uuid4().hex[:8]}"
    fake = FakeOdrive("virtual", channel, (0, 1), FakeAxisConfig(firmware=request.param))
    driver = OdriveDriver(OdriveDriverConfig("virtual", channel, (0, 1), firmware=request.param))
    driver.start()
    yield fake, driver
    driver.close()
    fake.close()


def heard(axes):
    return all(a.heartbeats > 0 and a.estimates > 0 for a in axes.values())


def test_heartbeats_and_estimates_arrive_and_velocity_moves_the_encoder(rig):
    fake, driver = rig
    assert driver.wait_for(heard, 1.0) is not None
    assert driver.axis(0).state == AxisState.IDLE
    driver.closed_loop()
    driver.set_velocity(0, 1.5)
    driver.set_velocity(1, -0.5)
    axes = driver.wait_for(lambda a: a[0].state == AxisState.CLOSED_LOOP_CONTROL and (a[0].position or 0) > 0.3,
                           2.0)
    assert axes is not None and axes[0].velocity == pytest.approx(1.5)
    assert driver.wait_for(lambda a: (a[1].position or 0) < -0.1, 1.0)[1].velocity == pytest.approx(-0.5)
    got = [(r.node, r.name) for r in fake.commands()]
    assert got[:4] == [(0, "set_axis_state"), (1, "set_axis_state"), (0, "set_input_vel"), (1, "set_input_vel")]
    assert cs.decode_set_input_vel(fake.commands(0, cs.SET_INPUT_VEL)[0].data) == (1.5, 0.0)


def test_remote_frame_asks_for_estimates(rig):
    fake, driver = rig
    driver.wait_for(heard, 1.0)
    before = driver.axis(1).estimates
    driver.request_estimates([1])
    assert driver.wait_for(lambda a: a[1].estimates > before, 1.0) is not None
    assert fake.commands(1, cs.GET_ENCODER_ESTIMATES)[0].remote


def test_axis_error_shows_in_the_heartbeat_and_clear_errors_clears_it(rig):
    fake, driver = rig
    driver.wait_for(heard, 1.0)
    driver.closed_loop()
    assert driver.wait_for(lambda a: a[1].state == AxisState.CLOSED_LOOP_CONTROL, 1.0)
    fake.inject_error(1, 0x800)
    axes = driver.wait_for(lambda a: a[1].heartbeat.has_error, 1.0)
    assert axes[1].heartbeat.axis_error == 0x800 and axes[1].state == AxisState.IDLE
    driver.closed_loop([1])                        # refused while the error is latched
    assert fake.wait_until(lambda f: len(f.commands(1, cs.SET_AXIS_STATE)) == 2, 1.0)
    assert fake.axis(1)["state"] == AxisState.IDLE
    driver.clear_errors([1])
    assert driver.wait_for(lambda a: not a[1].heartbeat.has_error, 1.0) is not None


def test_silent_node_stops_heartbeats_and_close_idles_every_axis(rig):
    fake, driver = rig
    driver.wait_for(heard, 1.0)
    driver.closed_loop()
    driver.set_velocity(0, 1.0)
    assert fake.wait_until(lambda f: f.axis(0)["velocity"] == 1.0, 1.0)
    fake.stop_heartbeats(0)
    count = driver.axis(0).heartbeats
    assert driver.wait_for(lambda a: a[1].heartbeats >= count + 3, 1.0)
    assert driver.axis(0).heartbeats == count
    driver.close()
    assert fake.wait_until(lambda f: all(f.axis(n)["state"] == AxisState.IDLE for n in (0, 1)), 1.0)
    assert fake.axis(0)["input_vel"] == 0.0
    with pytest.raises(OdriveConnectionError, match="closed"):
        driver.set_velocity(0, 1.0)


def test_frames_of_other_nodes_and_bad_payloads_are_not_taken():
    channel = f"drv-{uuid.uuid4().hex[:8]}"
    with OdriveDriver(OdriveDriverConfig("virtual", channel, (0, 1))) as driver:
        assert not driver.handle(cs.heartbeat(5, cs.Heartbeat(), "0.6"))          # not ours
        assert not driver.handle(cs.set_input_vel(0, 1.0))                        # a command (our echo)
        assert not driver.handle(cs.CanFrame(cs.arbitration_id(0, cs.HEARTBEAT), b"\x00"))  # too short
        assert driver.handle(cs.encoder_estimates(1, 2.0, 0.5))
        assert driver.axis(1).position == 2.0 and driver.axis(0).heartbeat is None
        assert (driver.stats.ignored, driver.stats.bad_frames) == (2, 1)


def test_opening_a_missing_interface_raises_a_connection_error():
    with pytest.raises(OdriveConnectionError, match="cannot open"):
        OdriveDriver(OdriveDriverConfig("socketcan", "nosuchcan0"))


@pytest.mark.skipif(not multicast_works(), reason="UDP multicast does not loop back on this machine")
def test_udp_multicast_echo_of_our_own_frames_is_ignored():
    port = free_port()
    config = OdriveDriverConfig("udp_multicast", "239.74.163.2", (0, 1), udp_port=port)
    with FakeOdrive("udp_multicast", "239.74.163.2", (0, 1), udp_port=port) as fake, OdriveDriver(config) as d:
        d.start()
        assert d.wait_for(heard, 2.0) is not None
        d.closed_loop()
        d.set_velocity(1, 2.0)
        assert fake.wait_until(lambda f: f.axis(1)["velocity"] == 2.0, 2.0)
        assert d.wait_for(lambda a: a[1].velocity == 2.0, 2.0) is not None
        assert d.stats.ignored >= 3                    # our three commands, received back
