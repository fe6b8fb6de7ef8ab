from __future__ import annotations

import math

import pytest

from services.devices.create import protocol as oi
from services.devices.create.profiles import CREATE, CREATE2, UnknownProfileError, UnknownSongError, get_profile
from services.devices.create.protocol import CreateValueError, Note, SpecialRadius


# --- golden vectors of docs/DEVICES.md §2 --------------------------------------------------------------------

def test_drive_golden_vectors() -> None:
    assert list(oi.drive(-0.2, 0.5)) == [137, 255, 56, 1, 244]
    assert list(oi.drive(0.2, SpecialRadius.STRAIGHT)) == [137, 0, 200, 128, 0]
    assert list(oi.drive(0.1, SpecialRadius.SPIN_CCW)) == [137, 0, 100, 0, 1]


def test_drive_direct_golden_vector() -> None:
    assert list(oi.drive_direct(0.1, -0.1)) == [145, 0, 100, 255, 156]


def test_song_golden_vector() -> None:
    assert list(oi.song(0, [Note(72, 0.5)])) == [140, 0, 1, 72, 32]
    assert list(oi.song(0, [(72, 0.5)])) == [140, 0, 1, 72, 32]


def test_stream_golden_frames_encode_and_request() -> None:
    assert list(oi.stream([29, 13])) == [148, 2, 29, 13]
    assert list(oi.encode_stream_frame([(29, 2 * 256 + 25), (13, 0)])) == [19, 5, 29, 2, 25, 13, 0, 163]
    assert list(oi.stream([7, 43, 44])) == [148, 3, 7, 43, 44]
    assert list(oi.encode_stream_frame([(7, 3), (43, 1234), (44, -5)])) == [19, 8, 7, 3, 43, 4, 210, 44, 255, 251,
                                                                             180]


# --- modes and simple commands ---------------------------------------------------------------------------------

def test_mode_opcodes() -> None:
    assert oi.start() == oi.passive() == b"\x80"
    assert oi.safe() == bytes([131]) and oi.full() == bytes([132])
    assert oi.stop() == bytes([173]) and oi.reset() == bytes([7])
    assert oi.baud(115200) == bytes([129, 11]) and oi.baud(57600) == bytes([129, 10])
    with pytest.raises(CreateValueError, match="baud"):
        oi.baud(12345)


def test_sensors_query_pause() -> None:
    assert oi.sensors(35) == bytes([142, 35])
    assert oi.query_list([7, 43, 44]) == bytes([149, 3, 7, 43, 44])
    assert oi.pause_resume(False) == bytes([150, 0]) and oi.pause_resume(True) == bytes([150, 1])
    assert oi.reply_length([7, 43, 44]) == 5
    with pytest.raises(CreateValueError, match="99"):
        oi.sensors(99)
    with pytest.raises(CreateValueError, match="stream"):
        oi.stream([])


def test_stream_frame_limit() -> None:
    ids = [46] * 60  # 60 * 3 + 3 bytes
    with pytest.raises(CreateValueError, match="172"):
        oi.stream(ids)
    with pytest.raises(CreateValueError, match="86"):
        oi.stream(list(CREATE2.stream_packets) * 3, max_frame=86)


# --- Drive -----------------------------------------------------------------------------------------------------

@pytest.mark.parametrize("special,raw", [(SpecialRadius.STRAIGHT, (0x80, 0x00)),
                                         (SpecialRadius.STRAIGHT_ALT, (0x7F, 0xFF)),
                                         (SpecialRadius.SPIN_CW, (0xFF, 0xFF)),
                                         (SpecialRadius.SPIN_CCW, (0x00, 0x01))])
def test_special_radii_are_never_clamped(special: SpecialRadius, raw: tuple[int, int]) -> None:
    assert tuple(oi.drive(0.3, special)[3:]) == raw


def test_drive_ranges_are_checked() -> None:
    assert list(oi.drive(0.5, 2.0)) == [137, 1, 244, 7, 208]
    assert list(oi.drive(-0.5, -2.0)) == [137, 254, 12, 248, 48]
    with pytest.raises(CreateValueError, match="velocity"):
        oi.drive(0.51, 1.0)
    with pytest.raises(CreateValueError, match="radius"):
        oi.drive(0.2, 2.5)
    with pytest.raises(CreateValueError, match="radius"):
        oi.drive(0.2, 0.001)  # would encode to the SPIN_CCW value
    with pytest.raises(CreateValueError, match="radius"):
        oi.drive(0.2, 0.0)
    with pytest.raises(CreateValueError, match="velocity"):
        oi.drive(math.nan, 1.0)


def test_choose_drive() -> None:
    b = CREATE2.wheel_base
    assert oi.choose_drive(0.2, 0.0, b) == oi.DriveArgs(0.2, SpecialRadius.STRAIGHT)
    assert oi.choose_drive(-0.3, 0.0, b) == oi.DriveArgs(-0.3, SpecialRadius.STRAIGHT)
    ccw = oi.choose_drive(0.0, 1.0, b)
    assert ccw.radius is SpecialRadius.SPIN_CCW and ccw.velocity == pytest.approx(b / 2)
    cw = oi.choose_drive(0.0, -1.0, b)
    assert cw.radius is SpecialRadius.SPIN_CW and cw.velocity == pytest.approx(b / 2)
    arc = oi.choose_drive(0.2, 0.4, b)
    assert arc.radius == pytest.approx(0.5) and arc.velocity == pytest.approx(0.2)
    back = oi.choose_drive(-0.2, -0.4, b)  # reversing, turning right: positive radius (docs/DEVICES.md §2.2)
    assert back.radius == pytest.approx(0.5)
    assert oi.drive(back.velocity, back.radius) == bytes([137, 255, 56, 1, 244])
    # radius 2.5 m is not representable: nearest curvature is 2 m; 10 m: straight
    assert oi.choose_drive(0.25, 0.1, b).radius == pytest.approx(2.0)
    assert oi.choose_drive(0.5, 0.05, b).radius is SpecialRadius.STRAIGHT
    # a straight command at 0.2 m/s is never turned into a 2 m arc
    assert oi.drive_twist(0.2, 0.0, b) == bytes([137, 0, 200, 128, 0])


def test_choose_drive_limits_the_outer_wheel_and_keeps_the_radius() -> None:
    b = CREATE2.wheel_base
    args = oi.choose_drive(0.5, 2.0, b)  # radius 0.25 m, outer wheel would be 0.735 m/s
    assert args.radius == pytest.approx(0.25)
    assert args.velocity * (1 + b / 2 / 0.25) == pytest.approx(0.5)
    spin = oi.choose_drive(0.0, 10.0, b)
    assert spin.velocity == pytest.approx(0.5) and spin.radius is SpecialRadius.SPIN_CCW


# --- Drive Direct ----------------------------------------------------------------------------------------------

def test_wheel_speeds_and_clamping_preserve_curvature() -> None:
    b = CREATE2.wheel_base
    assert oi.wheel_speeds(0.2, 0.0, b) == (0.2, 0.2)
    left, right = oi.wheel_speeds(0.0, 1.0, b)
    assert right == pytest.approx(b / 2) and left == pytest.approx(-b / 2)
    assert oi.wheel_speeds(0.0, 1.0, b).right == right  # named: no caller depends on an order
    left, right = oi.wheel_speeds(0.8, 0.0, b)
    assert (right, left) == (0.5, 0.5)
    v, omega = 0.45, 1.5
    left, right = oi.wheel_speeds(v, omega, b)
    assert max(abs(right), abs(left)) == pytest.approx(0.5)
    # curvature omega/v is kept
    assert ((right - left) / b) / ((right + left) / 2) == pytest.approx(omega / v)
    assert oi.drive_direct_twist(0.2, 0.0, b) == bytes([145, 0, 200, 0, 200])
    with pytest.raises(CreateValueError, match="right"):
        oi.drive_direct(0.6, 0.0)
    with pytest.raises(CreateValueError, match="left"):
        oi.drive_direct(0.0, -0.6)


# --- LEDs and songs --------------------------------------------------------------------------------------------

def test_leds() -> None:
    assert oi.leds(oi.LedBits.DOCK | oi.LedBits.SPOT, 255, 128) == bytes([139, 6, 255, 128])
    with pytest.raises(CreateValueError, match="colour"):
        oi.leds(0, 256, 0)


def test_song_validation() -> None:
    assert oi.song(3, [(31, 1 / 64), (127, 255 / 64)]) == bytes([140, 3, 2, 31, 1, 127, 255])
    with pytest.raises(CreateValueError, match="MIDI"):
        oi.song(0, [(30, 0.5)])
    with pytest.raises(CreateValueError, match="MIDI"):
        oi.song(0, [(128, 0.5)])
    with pytest.raises(CreateValueError, match="duration"):
        oi.song(0, [(72, 0.0)])
    with pytest.raises(CreateValueError, match="duration"):
        oi.song(0, [(72, 4.0)])
    with pytest.raises(CreateValueError, match="song length"):
        oi.song(0, [(72, 0.1)] * 17)
    with pytest.raises(CreateValueError, match="song number"):
        oi.song(5, [(72, 0.1)], max_song_number=4)
    assert oi.play(2) == bytes([141, 2])


# --- sensor packets --------------------------------------------------------------------------------------------

def test_packet_table_sizes_and_signs() -> None:
    expected = {7: (1, False), 19: (2, True), 20: (2, True), 21: (1, False), 22: (2, False), 23: (2, True),
                25: (2, False), 26: (2, False), 35: (1, False), 43: (2, False), 44: (2, False)}
    for pid, (size, signed) in expected.items():
        assert (oi.PACKETS[pid].size, oi.PACKETS[pid].signed) == (size, signed), pid


def test_decoding_to_si() -> None:
    bumps = oi.decode_packet(7, bytes([0b1101]))
    assert bumps == oi.BumpsWheelDrops(bump_right=True, bump_left=False, wheel_drop_right=True,
                                       wheel_drop_left=True)
    assert bumps.any_bump and bumps.any_wheel_drop
    assert oi.decode_packet(19, bytes([0xFF, 0x38])) == pytest.approx(-0.2)
    assert oi.decode_packet(20, bytes([0, 90])) == pytest.approx(math.pi / 2)
    assert oi.decode_packet(21, bytes([2])) == "full_charging"
    assert oi.decode_packet(21, bytes([9])) == "unknown_9"
    assert oi.decode_packet(22, (15600).to_bytes(2, "big")) == pytest.approx(15.6)
    assert oi.decode_packet(23, (-1500 & 0xFFFF).to_bytes(2, "big")) == pytest.approx(-1.5)
    assert oi.decode_packet(25, (2500).to_bytes(2, "big")) == pytest.approx(2.5)
    assert oi.decode_packet(26, (3000).to_bytes(2, "big")) == pytest.approx(3.0)
    assert [oi.decode_packet(35, bytes([m])) for m in range(4)] == ["off", "passive", "safe", "full"]
    assert oi.decode_packet(43, bytes([255, 251])) == 65531
    with pytest.raises(CreateValueError, match="needs 2 bytes"):
        oi.decode_packet(22, b"\x01")


def test_decode_reply() -> None:
    data = bytes([3, 4, 210, 255, 251])
    values = oi.decode_reply([7, 43, 44], data)
    assert values[43] == 1234 and values[44] == 65531 and values[7].bump_left
    with pytest.raises(CreateValueError, match="needs 5 bytes"):
        oi.decode_reply([7, 43, 44], data[:4])


def test_encode_packet_ranges() -> None:
    with pytest.raises(CreateValueError, match="packet 7"):
        oi.encode_packets([(7, 256)])
    with pytest.raises(CreateValueError, match="packet 7"):
        oi.encode_packets([(7, -1)])
    with pytest.raises(CreateValueError, match="packet 19"):
        oi.encode_packets([(19, 40000)])
    assert oi.encode_packets({44: -5}) == bytes([44, 255, 251])


# --- profiles --------------------------------------------------------------------------------------------------

def test_profiles() -> None:
    assert get_profile("create") is CREATE and get_profile("create2") is CREATE2
    assert (CREATE.baud, CREATE.wheel_base, CREATE.has_encoders) == (57600, 0.260, False)
    assert (CREATE2.baud, CREATE2.wheel_base, CREATE2.has_encoders) == (115200, 0.235, True)
    assert CREATE.stream_packets == (7, 19, 20, 21, 22, 23, 25, 26, 35)
    assert CREATE2.stream_packets == (7, 19, 20, 21, 22, 23, 25, 26, 35, 43, 44)
    assert CREATE.max_wheel_speed == CREATE2.max_wheel_speed == 0.5
    assert oi.stream_frame_length(CREATE.stream_packets) <= CREATE.max_stream_frame
    with pytest.raises(UnknownProfileError, match="roomba.*create, create2"):
        get_profile("roomba")


def test_profile_songs() -> None:
    for profile in (CREATE, CREATE2):
        for action in ("happy", "sad"):
            notes = profile.song(action)
            oi.song(profile.song_slot, notes, profile.max_song_number)  # valid on the wire
    with pytest.raises(UnknownSongError, match="'dance'.*happy, sad"):
        CREATE2.song("dance")
