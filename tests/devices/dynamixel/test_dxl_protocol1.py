"""Protocol 1.0 codec: golden vectors of docs/DEVICES.md §3.1, error names, resynchronising parser, round trips."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from services.devices.dynamixel import protocol1 as p1
from services.devices.dynamixel.packets import InstructionPacket, PacketError, StatusPacket

H = bytes.fromhex


# --- golden vectors (docs/DEVICES.md §3.1) --------------------------------------------------------------------


def test_golden_ping() -> None:
    assert p1.ping(1) == H("FF FF 01 02 01 FB")
    assert p1.encode_status(1) == H("FF FF 01 02 00 FC")
    assert p1.decode(H("FF FF 01 02 00 FC")) == StatusPacket(1, 0, b"", ())


def test_golden_read_present_position() -> None:
    assert p1.read(1, 0x24, 2) == H("FF FF 01 04 02 24 02 D2")
    reply = H("FF FF 01 04 00 00 02 F8")
    assert p1.encode_status(1, 0, (512).to_bytes(2, "little")) == reply
    status = p1.decode(reply)
    assert isinstance(status, StatusPacket)
    assert int.from_bytes(status.params, "little") == 512


def test_golden_torque_on_and_goal() -> None:
    assert p1.write(1, 0x18, b"\x01") == H("FF FF 01 04 03 18 01 DE")
    assert p1.write(1, 0x1E, (512).to_bytes(2, "little")) == H("FF FF 01 05 03 1E 00 02 D6")


def test_golden_sync_write() -> None:
    goals = {1: 512, 2: 256, 3: 768, 4: 1023}
    pkt = p1.sync_write(0x1E, 2, {i: v.to_bytes(2, "little") for i, v in goals.items()})
    assert pkt == H("FF FF FE 10 83 1E 02 01 00 02 02 00 01 03 00 03 04 FF 03 3C")


def test_other_instructions() -> None:
    assert p1.reg_write(1, 0x1E, b"\x00\x02") == H("FF FF 01 05 04 1E 00 02 D5")
    assert p1.action() == H("FF FF FE 02 05 FA")
    assert p1.reset(1) == H("FF FF 01 02 06 F6")
    assert p1.checksum(H("01 04 02 24 02")) == 0xD2


def test_decode_instruction() -> None:
    pkt = p1.decode(H("FF FF 01 04 02 24 02 D2"), kind="instruction")
    assert pkt == InstructionPacket(1, p1.Instruction.READ, b"\x24\x02")


# --- error bits ----------------------------------------------------------------------------------------------


def test_error_names_every_bit() -> None:
    expected = ["voltage", "angle_limit", "overheating", "range", "checksum", "overload", "instruction"]
    for bit, name in enumerate(expected):
        assert p1.error_names(1 << bit) == (name,)
        assert p1.error_byte([name]) == 1 << bit
    assert p1.error_names(0b0100100) == ("overheating", "overload")
    status = p1.decode(p1.encode_status(3, 0b0100100))
    assert isinstance(status, StatusPacket) and status.errors == ("overheating", "overload")


def test_error_byte_rejects_unknown_name() -> None:
    with pytest.raises(PacketError, match="'bogus'"):
        p1.error_byte(["bogus"])


# --- validation ----------------------------------------------------------------------------------------------


def test_builders_reject_bad_fields() -> None:
    with pytest.raises(PacketError, match="id 255"):
        p1.ping(255)
    with pytest.raises(PacketError, match="address 256"):
        p1.read(1, 256, 1)
    with pytest.raises(PacketError, match="id 2 has 1 bytes, expected 2"):
        p1.sync_write(30, 2, {1: b"\x00\x02", 2: b"\x01"})
    with pytest.raises(PacketError, match="exceeds"):
        p1.write(1, 0, bytes(253))


def test_decode_names_the_bad_byte() -> None:
    with pytest.raises(PacketError, match="byte 5: checksum 0xfd, expected 0xfc"):
        p1.decode(H("FF FF 01 02 00 FD"))
    with pytest.raises(PacketError, match="byte 2: id 0xfe"):
        p1.decode(H("FF FF FE 02 00 FF"))
    with pytest.raises(PacketError, match="header"):
        p1.decode(H("FE FF 01 02 00 FC"))
    with pytest.raises(PacketError, match="truncated"):
        p1.decode(H("FF FF 01 04 00 00"))
    with pytest.raises(PacketError, match="bit 7"):
        p1.decode(p1.encode_packet(1, 0x80))


# --- parser --------------------------------------------------------------------------------------------------


def test_parser_resyncs_on_garbage_false_headers_and_bad_checksums() -> None:
    good = [p1.encode_status(1, 0, b"\x00\x02"), p1.encode_status(2, 0x10, b""), p1.encode_status(3, 0, b"\xff\xff")]
    corrupted = bytearray(p1.encode_status(9, 0, b"\x01\x02"))
    corrupted[-1] ^= 0x55
    stream = (
        b"hello\r\n"
        + good[0]
        + b"\xff"  # lone FF
        + b"\xff\xff\xff"  # run of FF before a header
        + good[1]
        + bytes(corrupted)
        + b"\xff\xff\xfe\x02"  # header with the broadcast id: not a status
        + good[2]
    )
    parser = p1.parser()
    got = [pkt for b in stream for pkt in parser.feed(bytes([b]))]  # one byte at a time
    assert [p.id for p in got] == [1, 2, 3]
    assert got[1].errors == ("checksum",)
    assert parser.stats.bad_frames >= 2


def test_parser_drain_gives_up_on_a_false_header_with_a_long_length() -> None:
    parser = p1.parser()
    reply = p1.encode_status(1, 0, b"\x00\x02")
    assert parser.feed(b"\xff\xff\x01\xf0" + reply) == []  # waits for 0xF0 bytes that never come
    assert [p.params for p in parser.drain()] == [b"\x00\x02"]  # type: ignore[union-attr]
    assert parser.buffered == 0


def test_parser_keeps_a_split_header() -> None:
    parser = p1.parser()
    reply = p1.encode_status(1)
    assert parser.feed(b"junk" + reply[:1]) == []
    assert parser.feed(reply[1:]) == [p1.decode(reply)]


# --- round trips ---------------------------------------------------------------------------------------------

ids = st.integers(0, p1.MAX_ID)
params = st.binary(max_size=p1.MAX_PARAMS)


@given(ids, st.integers(0, 0x7F), params)
def test_status_round_trip(servo_id: int, error: int, data: bytes) -> None:
    raw = p1.encode_status(servo_id, error, data)
    assert raw[3] == len(data) + 2
    assert sum(raw[2:]) & 0xFF == 0xFF  # body + checksum sum to 0xFF
    assert p1.decode(raw) == StatusPacket(servo_id, error, data, p1.error_names(error))


@given(st.integers(0, p1.BROADCAST_ID), st.integers(0, 0xFF), params)
def test_instruction_round_trip(servo_id: int, inst: int, data: bytes) -> None:
    raw = p1.encode_packet(servo_id, inst, data)
    assert p1.decode(raw, kind="instruction") == InstructionPacket(servo_id, inst, data)


garbage = st.binary(max_size=12).map(lambda b: b.replace(b"\xff", b"\x00"))


@given(
    st.lists(st.tuples(garbage, ids, st.integers(0, 0x7F), st.binary(max_size=40)), min_size=1, max_size=6),
    st.lists(st.integers(1, 16), min_size=1, max_size=50),
)
def test_stream_round_trip_in_random_chunks(
    items: list[tuple[bytes, int, int, bytes]], cuts: list[int]
) -> None:
    stream = b"".join(g + p1.encode_status(i, e, d) for g, i, e, d in items)
    parser = p1.parser()
    got = []
    pos = 0
    k = 0
    while pos < len(stream):
        n = cuts[k % len(cuts)]
        got += parser.feed(stream[pos : pos + n])
        pos += n
        k += 1
    assert got == [StatusPacket(i, e, d, p1.error_names(e)) for _, i, e, d in items]
