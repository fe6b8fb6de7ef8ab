"""The real driver against the emulator over a real pseudo-terminal."""
from __future__ import annotations

import math
from typing import Iterator

import pytest
import serial

from services.devices.create import protocol as oi
from services.devices.create.driver import CreateConnectionError, CreateDriver, CreateDriverConfig
from services.devices.create.emulator import CreateEmulator, EmulatorConfig
from services.devices.create.profiles import CREATE2, UnknownSongError

FAST = CreateDriverConfig(mode_pause_s=0.01)


@pytest.fixture
def emu() -> Iterator[CreateEmulator]:
    e = CreateEmulator(EmulatorConfig(accel_limit=2.0))
    yield e
    e.close()


@pytest.fixture
def driver(emu: CreateEmulator) -> Iterator[CreateDriver]:
    d = CreateDriver(emu.port, "create2", FAST)
    assert d.start() == "safe"
    yield d
    d.close()


def settle(emu: CreateEmulator, driver: CreateDriver) -> None:
    """Stop, wait until the robot stands still and the driver has seen its final encoder counts."""
    driver.stop()
    assert emu.wait_until(lambda m: m.speed == (0.0, 0.0) and m.target == (0.0, 0.0), 3.0)
    left, right = emu.encoders
    assert driver.wait_for(lambda s: (s.left_encoder, s.right_encoder) == (left, right), 1.0) is not None


def test_start_enters_safe_and_streams(emu: CreateEmulator, driver: CreateDriver) -> None:
    assert emu.mode == "safe"
    assert emu.commands()[:4] == [bytes([128]), bytes([150, 0]), bytes([131]), oi.stream(CREATE2.stream_packets)]
    state = driver.wait_for(lambda s: s.frames >= 3, 1.0)
    assert state is not None and state.oi_mode == "safe" and driver.oi_mode == "safe"
    assert state.voltage == pytest.approx(15.6) and state.charge == pytest.approx(2.5)
    assert state.charging_state == "not_charging" and not state.bumps.any_bump
    assert driver.stats.bad_frames == 0


def test_full_mode_option(emu: CreateEmulator) -> None:
    with CreateDriver(emu.port, CREATE2, CreateDriverConfig(mode_pause_s=0.01, full_mode=True)) as d:
        assert d.start() == "full"
        assert emu.commands()[2] == bytes([132])


def test_drive_straight_and_odometry(emu: CreateEmulator, driver: CreateDriver) -> None:
    assert driver.drive(0.2, 0.0) == (0.2, 0.2)
    assert emu.wait_for_command(bytes([145, 0, 200, 0, 200]), 1.0) is not None
    assert emu.wait_until(lambda m: m.pose.x > 0.1, 3.0)
    settle(emu, driver)
    truth, odo = emu.pose, driver.pose
    assert odo.x == pytest.approx(truth.x, rel=0.03)
    assert abs(odo.y) < 0.002 and abs(odo.theta) < 0.01


def test_drive_arc_odometry(emu: CreateEmulator, driver: CreateDriver) -> None:
    driver.drive(0.15, 0.8)
    assert emu.wait_until(lambda m: m.pose.theta > 1.0, 5.0)
    settle(emu, driver)
    truth, odo = emu.pose, driver.pose
    assert math.hypot(odo.x - truth.x, odo.y - truth.y) < 0.03 * math.hypot(truth.x, truth.y)
    assert odo.theta == pytest.approx(truth.theta, rel=0.03)


def test_encoder_wrap_is_handled() -> None:
    with CreateEmulator(EmulatorConfig(initial_encoders=(65400, 65300), accel_limit=2.0)) as emu:
        with CreateDriver(emu.port, "create2", FAST) as driver:
            driver.start()
            driver.drive(0.2, 0.0)
            assert emu.wait_until(lambda m: m.encoders[0] > 200 and m.encoders[0] < 30000, 3.0)  # wrapped
            settle(emu, driver)
            assert driver.pose.x == pytest.approx(emu.pose.x, rel=0.03)
            assert driver.pose.x > 0.1


def test_clamped_drive(emu: CreateEmulator, driver: CreateDriver) -> None:
    wheels = driver.drive(1.0, 2.0)
    assert wheels.right == pytest.approx(0.5) and wheels.left < wheels.right
    cmd = emu.wait_for_command(oi.DRIVE_DIRECT, 1.0, since=3)
    assert cmd is not None and cmd[1:3] == (500).to_bytes(2, "big")


def test_songs_and_leds(emu: CreateEmulator, driver: CreateDriver) -> None:
    driver.play_song("happy")
    assert emu.wait_until(lambda m: m.log.played_songs == [0], 1.0)
    assert emu.log().songs[0] == tuple((n.midi, round(n.duration * 64)) for n in CREATE2.song("happy"))
    driver.set_leds(oi.LedBits.DOCK, 255, 200)
    assert emu.wait_until(lambda m: m.log.leds == [(4, 255, 200)], 1.0)
    with pytest.raises(UnknownSongError):
        driver.play_song("tango")


def test_close_goes_back_to_passive(emu: CreateEmulator) -> None:
    d = CreateDriver(emu.port, "create2", FAST)
    d.start()
    d.drive(0.2, 0.0)
    assert emu.wait_for_command(bytes([145, 0, 200, 0, 200]), 1.0) is not None
    n = len(emu.commands())
    d.close()
    assert emu.wait_until(lambda m: m.mode == "passive" and not m.streaming, 1.0)
    assert emu.commands()[n:] == [bytes([145, 0, 0, 0, 0]), bytes([150, 0]), bytes([128])]
    assert emu.wheel_speeds == (0.0, 0.0)
    d.close()  # twice is fine
    with pytest.raises(CreateConnectionError, match="closed"):
        d.drive(0.1, 0.0)


def test_vanished_port_raises_connection_error(emu: CreateEmulator) -> None:
    d = CreateDriver(emu.port, "create2", FAST)
    d.start()
    emu.vanish()
    with pytest.raises(CreateConnectionError):
        d.wait_for(lambda s: False, 2.0)
    assert isinstance(d.error, CreateConnectionError)
    with pytest.raises(CreateConnectionError, match="lost"):
        d.drive(0.1, 0.0)
    d.close()  # does not raise on a lost port
    # the service reconnects: a new pty, a new driver
    port = emu.reappear()
    with CreateDriver(port, "create2", FAST) as d2:
        modes: list[str | None] = []
        d2.add_listener(lambda state, frame: modes.append(state.oi_mode))
        assert d2.start() == "safe"
        # the robot still streamed for the lost driver: none of that stream's frames sent between Start
        # (Passive) and Safe may reach the new driver, or start() would read "passive" (a refused Safe)
        assert modes and set(modes) == {"safe"}, modes


def test_open_missing_port_raises_connection_error() -> None:
    with pytest.raises(CreateConnectionError, match="cannot open"):
        CreateDriver("/dev/does-not-exist-create", "create2", FAST)


def test_silent_robot_raises_connection_error(emu: CreateEmulator) -> None:
    emu.vanish()
    port = emu.reappear()

    class Deaf(serial.Serial):
        def write(self, data: bytes) -> int | None:  # the robot never hears us: no stream
            return len(data)

    ser = Deaf(port, 115200, timeout=0.02)
    d = CreateDriver(ser, "create2", CreateDriverConfig(mode_pause_s=0.0, first_frame_timeout_s=0.2))
    with pytest.raises(CreateConnectionError, match="no stream frames"):
        d.start()
    d.close()


def test_fault_drops_to_passive_is_reported(emu: CreateEmulator, driver: CreateDriver) -> None:
    driver.drive(0.2, 0.0)
    emu.drop_to_passive("wheel_drop")
    state = driver.wait_for(lambda s: s.oi_mode == "passive", 1.0)
    assert state is not None and state.bumps.wheel_drop_left and state.bumps.wheel_drop_right
    emu.clear_fault()
    driver.send(oi.safe())
    assert driver.wait_for(lambda s: s.oi_mode == "safe" and not s.bumps.any_wheel_drop, 1.0) is not None


def test_junk_and_bad_checksums_are_survived(emu: CreateEmulator, driver: CreateDriver) -> None:
    emu.inject_text(b"Roomba by iRobot!\r\n\x13\x13\x13junk")
    emu.corrupt_next_checksums(3)
    assert emu.wait_until(lambda m: m.log.corrupted_frames == 3, 1.0)
    frames = driver.state.frames
    assert driver.wait_for(lambda s: s.frames >= frames + 5, 1.0) is not None
    stats = driver.stats
    assert stats.bad_checksums >= 3 and stats.junk_bytes > 0


def test_poll_mode_without_thread(emu: CreateEmulator) -> None:
    config = CreateDriverConfig(mode_pause_s=0.01, reader_thread=False)
    with CreateDriver(emu.port, "create2", config) as d:
        assert d.start() == "safe"
        seen = []
        d.add_listener(lambda state, frame: seen.append(frame))
        assert d.wait_for(lambda s: len(seen) >= 3, 1.0) is not None
        assert all(f.ids == CREATE2.stream_packets for f in seen)


def test_create1_profile_uses_distance_and_angle(emu: CreateEmulator) -> None:
    # the emulator is a Create 2, but it answers the Create's packet list; odometry then comes from 19/20
    with CreateDriver(emu.port, "create", FAST) as d:
        d.start()
        assert emu.stream_ids == (7, 19, 20, 21, 22, 23, 25, 26, 35)
        d.drive_wheels(0.2, 0.2)
        assert emu.wait_until(lambda m: m.pose.x > 0.1, 3.0)
        d.stop()
        assert emu.wait_until(lambda m: m.speed == (0.0, 0.0), 3.0)
        x = emu.pose.x
        assert d.wait_for(lambda s: abs(s.pose.x - x) < 0.01 * x, 1.0) is not None
