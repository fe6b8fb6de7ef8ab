"""The emulated robot without a pty: bytes in, bytes out, time passed in."""
from __future__ import annotations

import math

import pytest

from services.devices.create import protocol as oi
from services.devices.create.emulator import Create2Model, EmulatorConfig
from services.devices.create.stream import StreamParser


def started(mode: bytes = oi.safe(), **config: object) -> Create2Model:
    m = Create2Model(EmulatorConfig(**config), now=0.0)
    m.receive(oi.start() + mode, 0.0)
    return m


def test_modes() -> None:
    m = Create2Model(now=0.0)
    assert m.mode == "off"
    m.receive(oi.safe(), 0.0)
    assert m.mode == "off"  # ignored before Start
    m.receive(oi.start(), 0.0)
    assert m.mode == "passive"
    m.receive(oi.safe(), 0.0)
    assert m.mode == "safe"
    m.receive(oi.full(), 0.0)
    assert m.mode == "full"
    m.receive(oi.start(), 0.0)
    assert m.mode == "passive"
    m.receive(oi.stop(), 0.0)
    assert m.mode == "off"
    m.receive(oi.start(), 0.0)
    assert m.receive(oi.reset(), 0.0).startswith(b"bl-start") and m.mode == "off"


def test_drive_direct_with_acceleration_limit() -> None:
    m = started(accel_limit=1.0)
    m.receive(oi.drive_direct(0.2, 0.2), 0.0)
    m.advance(0.1)
    assert m.speed == pytest.approx((0.1, 0.1))
    m.advance(1.2)
    assert m.speed == pytest.approx((0.2, 0.2))
    # 0.02 m while accelerating for 0.2 s, then 0.2 m/s for 1.0 s
    assert m.pose.x == pytest.approx(0.02 + 0.2, abs=1e-9) and m.pose.y == pytest.approx(0.0)
    left, right = m.encoders
    assert left == right == math.floor(0.22 / oi.ENCODER_M_PER_COUNT)


def test_drive_ignored_in_passive_and_special_radii() -> None:
    m = started(mode=b"")
    m.receive(oi.drive_direct(0.2, 0.2), 0.0)
    m.advance(1.0)
    assert m.pose.x == 0.0
    m = started(accel_limit=100.0)
    m.receive(oi.drive(0.1, oi.SpecialRadius.SPIN_CCW), 0.0)
    m.advance(1.0)
    assert m.speed == pytest.approx((0.1, -0.1))
    assert m.pose.theta == pytest.approx(0.2 / 0.235, rel=0.01) and abs(m.pose.x) < 1e-9
    m.receive(oi.drive(0.2, oi.SpecialRadius.STRAIGHT), 1.0)
    m.advance(2.0)
    assert m.speed == pytest.approx((0.2, 0.2))
    m.receive(oi.drive(0.2, 0.5), 2.0)
    m.advance(3.0)
    right, left = m.speed
    assert (right + left) / 2 == pytest.approx(0.2) and (right - left) / 0.235 == pytest.approx(0.4)


def test_encoders_wrap() -> None:
    m = started(initial_encoders=(65530, 65530), accel_limit=100.0)
    m.receive(oi.drive_direct(0.1, 0.1), 0.0)
    m.advance(0.1)  # about 22 counts
    left, right = m.encoders
    assert left == right and 10 <= left <= 20


def test_stream_frames_every_period_and_queries() -> None:
    m = started()
    m.receive(oi.stream([7, 35, 43, 44]), 0.0)
    frames = m.advance(0.0) + m.advance(0.0151) + m.advance(0.031)
    parser = StreamParser()
    out = [f for raw in frames for f in parser.feed(raw)]
    assert len(out) == 3 and out[0][35] == "safe"
    m.receive(oi.pause_resume(False), 0.031)
    assert m.advance(0.2) == []
    m.receive(oi.pause_resume(True), 0.2)
    assert len(m.advance(0.2)) == 1
    assert m.receive(oi.sensors(35), 0.2) == bytes([2])
    assert oi.decode_reply([35, 22], m.receive(oi.query_list([35, 22]), 0.2)) == {35: "safe", 22: 15.6}
    m.corrupt_next_checksums(1)
    (bad,) = m.advance(0.216)
    assert sum(bad) & 0xFF != 0


def test_distance_and_angle_reset_on_read() -> None:
    m = started(accel_limit=100.0)
    m.receive(oi.drive_direct(0.1, 0.1), 0.0)
    m.advance(1.0)
    distance = oi.decode_reply([19], m.receive(oi.sensors(19), 1.0))[19]
    assert distance == pytest.approx(0.1, abs=0.002)
    assert m.receive(oi.sensors(19), 1.0) == bytes([0, 0])


def test_faults_drop_to_passive_until_cleared() -> None:
    m = started()
    m.receive(oi.drive_direct(0.2, 0.2), 0.0)
    m.advance(0.5)
    m.drop_to_passive("wheel_drop")
    assert m.mode == "passive" and m.speed == (0.0, 0.0)
    assert oi.decode_reply([7], m.receive(oi.sensors(7), 0.5))[7].any_wheel_drop
    m.receive(oi.safe(), 0.5)
    assert m.mode == "passive"  # refused while the wheels hang
    m.clear_fault()
    m.receive(oi.safe(), 0.5)
    assert m.mode == "safe"
    m.drop_to_passive("cliff")
    assert oi.decode_reply([9, 7], m.receive(oi.query_list([9, 7]), 0.5)) [9] is True
    with pytest.raises(ValueError, match="reason"):
        m.drop_to_passive("bored")


def test_songs_leds_and_command_log() -> None:
    m = Create2Model(now=0.0)
    m.receive(oi.start() + oi.song(0, [(72, 0.5)]) + oi.play(0), 0.0)
    assert m.log.played_songs == []  # Play needs Safe/Full
    m.receive(oi.safe()[:1], 0.0)
    m.receive(oi.play(0) + oi.leds(2, 0, 255)[:2], 0.0)   # split mid-command
    m.receive(oi.leds(2, 0, 255)[2:], 0.0)
    assert m.log.songs == {0: ((72, 32),)} and m.log.played_songs == [0]
    assert m.log.leds == [(2, 0, 255)]
    assert m.log.commands == [b"\x80", bytes([140, 0, 1, 72, 32]), bytes([141, 0]), b"\x83", bytes([141, 0]),
                              bytes([139, 2, 0, 255])]
