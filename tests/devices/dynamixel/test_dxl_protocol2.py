"""Protocol 2.0 codec: CRC, golden vectors of docs/DEVICES.md §3.3, byte stuffing, error names, parser, round trips."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from services.devices.dynamixel import protocol2 as p2
from services.devices.dynamixel.packets import InstructionPacket, PacketError, StatusPacket

H = bytes.fromhex
PAT = b"\xff\xff\xfd"


def test_crc_check_value() -> None:
    assert p2.crc16(b"123456789") == 0xFEE8
    assert p2.crc16(b"") == 0


# --- golden vectors (docs/DEVICES.md §3.3) --------------------------------------------------------------------


def test_golden_ping() -> None:
    assert p2.ping(1) == H("FF FF FD 00 01 03 00 01 19 4E")


def test_golden_read() -> None:
    assert p2.read(1, 132, 4) == H("FF FF FD 00 01 07 00 02 84 00 04 00 1D 15")


def test_golden_torque_on() -> None:
    assert p2.write(1, 64, b"\x01") == H("FF FF FD 00 01 06 00 03 40 00 01 DB 66")


def test_golden_sync_write() -> None:
    data = {1: (150).to_bytes(4, "little"), 2: (170).to_bytes(4, "little")}
    expected = H("FF FF FD 00 FE 11 00 83 74 00 04 00 01 96 00 00 00 02 AA 00 00 00 82 87")
    assert p2.sync_write(116, 4, data) == expected


def test_golden_sync_read() -> None:
    assert p2.sync_read(132, 4, [1, 2, 3, 4]) == H("FF FF FD 00 FE 0B 00 82 84 00 04 00 01 02 03 04 30 3E")


def test_golden_instructions_decode_back() -> None:
    pkt = p2.decode(H("FF FF FD 00 FE 0B 00 82 84 00 04 00 01 02 03 04 30 3E"), kind="instruction")
    assert pkt == InstructionPacket(0xFE, p2.Instruction.SYNC_READ, H("84 00 04 00 01 02 03 04"))


def test_other_instructions() -> None:
    for pkt, inst, params in [
        (p2.reboot(1), p2.Instruction.REBOOT, b""),
        (p2.reset(1), p2.Instruction.FACTORY_RESET, b"\xff"),
        (p2.reset(1, p2.RESET_EXCEPT_ID), p2.Instruction.FACTORY_RESET, b"\x01"),
        (p2.action(), p2.Instruction.ACTION, b""),
        (p2.reg_write(3, 116, b"\x00\x08\x00\x00"), p2.Instruction.REG_WRITE, H("74 00 00 08 00 00")),
    ]:
        decoded = p2.decode(pkt, kind="instruction")
        assert isinstance(decoded, InstructionPacket)
        assert (decoded.instruction, decoded.params) == (inst, params)
    with pytest.raises(PacketError, match="reset option 0x3"):
        p2.reset(1, 3)


def test_status_ping_reply() -> None:
    raw = p2.encode_status(1, 0, (1060).to_bytes(2, "little") + b"\x2d")
    status = p2.decode(raw)
    assert status == StatusPacket(1, 0, H("24 04 2D"), ())
    assert raw[7] == 0x55


# --- error names ---------------------------------------------------------------------------------------------


def test_error_names() -> None:
    names = ["result_fail", "instruction", "crc", "range", "length", "limit", "access"]
    for code, name in enumerate(names, start=1):
        assert p2.error_names(code) == (name,)
        assert p2.error_byte([name]) == code
        assert p2.error_names(0x80 | code) == ("alert", name)
    assert p2.error_names(0x80) == ("alert",)
    assert p2.error_names(0) == ()
    with pytest.raises(PacketError, match="more than one result code"):
        p2.error_byte(["range", "access"])


# --- stuffing ------------------------------------------------------------------------------------------------


def _region(packet: bytes) -> bytes:
    return packet[7:-2]


@pytest.mark.parametrize("pos", range(0, 9))
def test_pattern_at_every_position(pos: int) -> None:
    base = bytes(range(1, 9))
    data = base[:pos] + PAT + base[pos:]
    pkt = p2.write(7, 0x1234, data)
    region = _region(pkt)
    assert region == bytes([p2.Instruction.WRITE]) + H("34 12") + base[:pos] + PAT + b"\xfd" + base[pos:]
    assert int.from_bytes(pkt[5:7], "little") == len(region) + 2  # len counts the added byte
    assert p2.decode(pkt, kind="instruction") == InstructionPacket(7, p2.Instruction.WRITE, H("34 12") + data)


def test_pattern_across_the_address_field() -> None:
    # address 0xFFFF then data FD: the pattern spans the fixed parameters and the data
    pkt = p2.write(1, 0xFFFF, b"\xfd\x01")
    assert _region(pkt) == H("03 FF FF FD FD 01")
    assert p2.decode(pkt, kind="instruction") == InstructionPacket(1, 3, H("FF FF FD 01"))


def test_overlapping_and_repeated_patterns() -> None:
    assert p2.stuff(PAT + PAT) == PAT + b"\xfd" + PAT + b"\xfd"
    assert p2.stuff(b"\xff" + PAT) == b"\xff" + PAT + b"\xfd"  # FF FF FF FD: one pattern
    assert p2.stuff(PAT + b"\xfd") == PAT + b"\xfd\xfd"  # data FD after a pattern stays
    assert p2.stuff(b"\xff\xff\xfd\xff\xff\xfd\xff\xff") == H("FF FF FD FD FF FF FD FD FF FF")
    for data in (PAT + PAT, b"\xff" + PAT, PAT + b"\xfd", PAT * 5, b"\xff\xff\xfd\xfd\xfd"):
        assert p2.unstuff(p2.stuff(data)) == data


def test_trailing_ff_ff_is_not_stuffed_even_when_the_crc_starts_with_fd() -> None:
    # Find a packet whose parameters end in FF FF and whose CRC's low byte is FD: the CRC is never stuffed.
    for k in range(65536):
        data = k.to_bytes(2, "little") + b"\xff\xff"
        pkt = p2.encode_status(1, 0, data)
        if pkt[-2] == 0xFD and PAT not in data:
            break
    else:  # pragma: no cover - a CRC low byte of FD exists for some byte
        pytest.fail("no CRC with low byte FD found")
    assert _region(pkt) == b"\x55\x00" + data  # no stuffing added
    assert p2.decode(pkt) == StatusPacket(1, 0, data, ())
    parser = p2.parser()
    assert parser.feed(pkt + p2.encode_status(2)) == [StatusPacket(1, 0, data, ()), StatusPacket(2, 0, b"", ())]


def test_missing_stuffing_is_rejected() -> None:
    # What the official SDK sends for such data: the pattern unstuffed, len and CRC over the unstuffed bytes.
    head = p2.HEADER + bytes([1]) + (2 + 4 + 2).to_bytes(2, "little") + b"\x55\x00" + PAT + b"\x00"
    raw = head + p2.crc16(head).to_bytes(2, "little")
    with pytest.raises(PacketError, match="not followed by the stuffing byte"):
        p2.decode(raw)
    with pytest.raises(PacketError, match="region byte 3"):
        p2.unstuff(PAT + b"\x00")
    with pytest.raises(PacketError):
        p2.unstuff(PAT)


# --- validation ----------------------------------------------------------------------------------------------


def test_decode_names_the_bad_byte() -> None:
    good = p2.encode_status(1, 0, b"\x01")
    bad = good[:-1] + bytes([good[-1] ^ 1])
    with pytest.raises(PacketError, match="bytes 10-11: CRC"):
        p2.decode(bad)
    with pytest.raises(PacketError, match="byte 7: instruction 0x02, expected 0x55"):
        p2.decode(p2.read(1, 0, 1))
    with pytest.raises(PacketError, match="byte 4: id 0xfe"):
        p2.decode(p2.encode_packet(0xFE, 0x55, b"\x00"))
    with pytest.raises(PacketError, match="header"):
        p2.decode(good[1:])
    with pytest.raises(PacketError, match="sync read ids contain duplicates"):
        p2.sync_read(132, 4, [1, 1])
    with pytest.raises(PacketError, match="id 253"):
        p2.sync_write(116, 4, {253: bytes(4)})


# --- parser --------------------------------------------------------------------------------------------------


def test_parser_resyncs() -> None:
    good = [p2.encode_status(1, 0, PAT + b"\x00"), p2.encode_status(2, 0x84, b""), p2.encode_status(3, 0, b"\x07")]
    corrupted = bytearray(p2.encode_status(5, 0, b"\x01\x02"))
    corrupted[9] ^= 0x40
    stream = (
        b"\xff\xff\xfd"  # a header cut short
        + good[0]  # contains FF FF FD 00 in its data, stuffed
        + b"\xff\xff\xfd\x00\x01\xff\xff"  # a false header with a huge length …
        + bytes(corrupted)
        + p2.read(1, 132, 4)  # an instruction (our echo) is not a status
        + good[1]
        + b"\xff\xff\xfd\xfd"  # stuffing-like bytes outside a packet
        + good[2]
    )
    parser = p2.parser()
    got = [pkt for b in stream for pkt in parser.feed(bytes([b]))]
    assert got == [p2.decode(g) for g in good]
    assert got[0].params == PAT + b"\x00"  # type: ignore[union-attr]
    assert got[1].errors == ("alert", "range")  # type: ignore[union-attr]


def test_parser_drain() -> None:
    parser = p2.parser()
    reply = p2.encode_status(1, 0, b"\x00\x08\x00\x00")
    assert parser.feed(b"\xff\xff\xfd\x00\x01\xf0\x03\x55" + reply) == []
    assert parser.drain() == [p2.decode(reply)]


# --- round trips ---------------------------------------------------------------------------------------------

tricky = st.lists(
    st.one_of(st.sampled_from([b"\xff", b"\xfd", b"\x00", PAT, PAT + b"\xfd", b"\xff\xff"]), st.binary(max_size=3)),
    max_size=30,
).map(b"".join)


@given(tricky)
def test_stuff_round_trip(data: bytes) -> None:
    stuffed = p2.stuff(data)
    assert p2.unstuff(stuffed) == data
    assert len(stuffed) == len(data) + data.count(PAT)
    i = stuffed.find(PAT)
    while i >= 0:  # every pattern in the stuffed bytes is followed by the stuffing FD
        assert stuffed[i + 3 : i + 4] == b"\xfd"
        i = stuffed.find(PAT, i + 4)


@given(st.integers(0, p2.MAX_ID), st.integers(0, 0xFF), tricky)
def test_status_round_trip(servo_id: int, error: int, data: bytes) -> None:
    raw = p2.encode_status(servo_id, error, data)
    assert int.from_bytes(raw[5:7], "little") == len(raw) - 7
    assert p2.decode(raw) == StatusPacket(servo_id, error, data, p2.error_names(error))


@given(st.integers(0, p2.BROADCAST_ID), st.integers(0, 0xFF).filter(lambda i: i != 0x55), tricky)
def test_instruction_round_trip(servo_id: int, inst: int, data: bytes) -> None:
    raw = p2.encode_packet(servo_id, inst, data)
    assert p2.decode(raw, kind="instruction") == InstructionPacket(servo_id, inst, data)


garbage = st.binary(max_size=12).map(lambda b: b.replace(b"\xff", b"\x00"))


@given(
    st.lists(st.tuples(garbage, st.integers(0, p2.MAX_ID), st.integers(0, 0xFF), tricky), min_size=1, max_size=5),
    st.lists(st.integers(1, 16), min_size=1, max_size=50),
)
def test_stream_round_trip_in_random_chunks(items: list[tuple[bytes, int, int, bytes]], cuts: list[int]) -> None:
    stream = b"".join(g + p2.encode_status(i, e, d) for g, i, e, d in items)
    parser = p2.parser()
    got = []
    pos = k = 0
    while pos < len(stream):
        n = cuts[k % len(cuts)]
        got += parser.feed(stream[pos : pos + n])
        pos += n
        k += 1
    assert got == [StatusPacket(i, e, d, p2.error_names(e)) for _, i, e, d in items]
