"""Dynamixel Protocol 2.0 codec (X series), written by us because the official SDK does not stuff outgoing packets.

`FF FF FD 00 id lenL lenH inst params… crcL crcH`, `len = (stuffed inst + params) + 2`. Status packets have
`inst = 0x55` and an error byte first in the parameters. CRC-16 (poly 0x8005, init 0, no reflection, no final
xor) over everything from the first FF to the last parameter, after stuffing. Stuffing: from `inst` to the end
of the parameters every `FF FF FD` is followed by an extra `FD` (docs/DEVICES.md §3.3). Pure logic.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from enum import IntEnum

from .packets import (
    Frame,
    FrameStatus,
    InstructionPacket,
    Kind,
    Packet,
    PacketError,
    PacketParser,
    decode_one,
    StatusPacket,
)

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 0xFC  # highest servo id (0xFD is reserved, 0xFE is broadcast)
MAX_LENGTH = 1024  # largest `len` accepted, both ways (our choice: the SDK's packet buffer size)
STUFF_PATTERN = b"\xff\xff\xfd"


class Instruction(IntEnum):
    """Protocol 2.0 instruction codes."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93


ALERT_BIT = 0x80
RESULT_CODES: dict[int, str] = {
    1: "result_fail",
    2: "instruction",
    3: "crc",
    4: "range",
    5: "length",
    6: "limit",
    7: "access",
}
"""Status error byte, low 7 bits: result code → name. Bit 7 is the alert ("alert": see hardware error status)."""

ERROR_NAMES: tuple[str, ...] = ("alert", *RESULT_CODES.values())
ALARM_ERRORS = frozenset({"alert"})
"""The alert bit reports the servo's hardware state; the data of the reply is still valid."""
FAILURE_ERRORS = frozenset(RESULT_CODES.values())
"""Result codes say the instruction failed."""

RESET_ALL = 0xFF  # factory reset option: everything
RESET_EXCEPT_ID = 0x01  # factory reset option: everything but the id
RESET_EXCEPT_ID_BAUD = 0x02  # factory reset option: everything but the id and the baud rate


def error_names(error: int) -> tuple[str, ...]:
    """Names in a status error byte: "alert" if bit 7 is set, then the result code's name if nonzero."""
    if not 0 <= error <= 0xFF:
        raise PacketError(f"error byte {error} out of range 0..255")
    names: list[str] = []
    if error & ALERT_BIT:
        names.append("alert")
    code = error & 0x7F
    if code:
        names.append(RESULT_CODES.get(code, f"result_{code}"))
    return tuple(names)


def error_byte(names: Iterable[str]) -> int:
    """Error byte for the names (at most one result code, plus "alert")."""
    byte = 0
    codes = {name: code for code, name in RESULT_CODES.items()}
    for name in names:
        if name == "alert":
            byte |= ALERT_BIT
        elif name in codes:
            if byte & 0x7F:
                raise PacketError(f"error names: more than one result code ({name!r})")
            byte |= codes[name]
        else:
            raise PacketError(f"unknown Protocol 2.0 error name {name!r}; known: {', '.join(ERROR_NAMES)}")
    return byte


def _crc_table() -> tuple[int, ...]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray, crc: int = 0) -> int:
    """CRC-16/UMTS (poly 0x8005, init 0, no reflection, no final xor): `crc16(b"123456789") == 0xFEE8`."""
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]
    return crc


def stuff(region: bytes | bytearray) -> bytes:
    """Add an `FD` after every `FF FF FD` in `region` (instruction byte through the last parameter)."""
    out = bytearray()
    for byte in region:
        out.append(byte)
        if byte == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(region: bytes | bytearray) -> bytes:
    """Remove the `FD` after every `FF FF FD`; raise `PacketError` if one is missing (a header inside a packet)."""
    out = bytearray()
    i = 0
    n = len(region)
    while i < n:
        byte = region[i]
        out.append(byte)
        i += 1
        if byte == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            if i >= n or region[i] != 0xFD:
                raise PacketError(f"region byte {i}: FF FF FD not followed by the stuffing byte FD")
            i += 1  # skip the stuffing byte; `out` now ends in FD, so no pattern can overlap this one
    return bytes(out)


def _check_id(servo_id: int, allow_broadcast: bool = True) -> None:
    top = BROADCAST_ID if allow_broadcast else MAX_ID
    if not 0 <= servo_id <= top:
        raise PacketError(f"id {servo_id} out of range 0..{top:#x}")


def _check_u16(name: str, value: int) -> None:
    if not 0 <= value <= 0xFFFF:
        raise PacketError(f"{name} {value} out of range 0..65535")


def _u16(value: int) -> bytes:
    return value.to_bytes(2, "little")


def encode_packet(servo_id: int, instruction: int, params: bytes | bytearray = b"") -> bytes:
    """Frame one packet: stuff instruction + params, compute `len` and the CRC."""
    _check_id(servo_id)
    if not 0 <= instruction <= 0xFF:
        raise PacketError(f"instruction {instruction} out of range 0..255")
    region = stuff(bytes([instruction]) + bytes(params))
    length = len(region) + 2
    if length > MAX_LENGTH:
        raise PacketError(f"packet length {length} exceeds {MAX_LENGTH}")
    head = HEADER + bytes([servo_id]) + _u16(length) + region
    return head + _u16(crc16(head))


def encode_status(servo_id: int, error: int = 0, params: bytes | bytearray = b"") -> bytes:
    """A status packet as a servo sends it (the emulator's side)."""
    _check_id(servo_id, allow_broadcast=False)
    if not 0 <= error <= 0xFF:
        raise PacketError(f"error byte {error} out of range 0..255")
    return encode_packet(servo_id, Instruction.STATUS, bytes([error]) + bytes(params))


# --- instruction builders -------------------------------------------------------------------------------------


def ping(servo_id: int) -> bytes:
    """PING: the servo answers model number (u16) and firmware version (u8); broadcast: every servo, in id order."""
    return encode_packet(servo_id, Instruction.PING)


def read(servo_id: int, address: int, length: int) -> bytes:
    """READ `length` bytes from `address`."""
    _check_u16("address", address)
    _check_u16("length", length)
    return encode_packet(servo_id, Instruction.READ, _u16(address) + _u16(length))


def write(servo_id: int, address: int, data: bytes | bytearray) -> bytes:
    """WRITE `data` at `address`."""
    _check_u16("address", address)
    if not data:
        raise PacketError("data is empty")
    return encode_packet(servo_id, Instruction.WRITE, _u16(address) + bytes(data))


def reg_write(servo_id: int, address: int, data: bytes | bytearray) -> bytes:
    """REG WRITE: like WRITE, applied when ACTION arrives."""
    _check_u16("address", address)
    if not data:
        raise PacketError("data is empty")
    return encode_packet(servo_id, Instruction.REG_WRITE, _u16(address) + bytes(data))


def action(servo_id: int = BROADCAST_ID) -> bytes:
    """ACTION: apply registered writes."""
    return encode_packet(servo_id, Instruction.ACTION)


def reset(servo_id: int, option: int = RESET_ALL) -> bytes:
    """FACTORY RESET with `option` (RESET_ALL, RESET_EXCEPT_ID, RESET_EXCEPT_ID_BAUD)."""
    if option not in (RESET_ALL, RESET_EXCEPT_ID, RESET_EXCEPT_ID_BAUD):
        raise PacketError(f"reset option {option:#x} is not 0xFF, 0x01 or 0x02")
    return encode_packet(servo_id, Instruction.FACTORY_RESET, bytes([option]))


def reboot(servo_id: int) -> bytes:
    """REBOOT: the servo answers, then restarts (RAM back to defaults, torque off)."""
    return encode_packet(servo_id, Instruction.REBOOT)


def sync_write(address: int, size: int, data: Mapping[int, bytes | bytearray]) -> bytes:
    """SYNC WRITE (broadcast, no reply): `size` bytes at `address` for every id in `data`."""
    _check_u16("address", address)
    _check_u16("size", size)
    if not data:
        raise PacketError("sync write data is empty")
    params = bytearray(_u16(address) + _u16(size))
    for servo_id, chunk in data.items():
        _check_id(servo_id, allow_broadcast=False)
        if len(chunk) != size:
            raise PacketError(f"sync write data for id {servo_id} has {len(chunk)} bytes, expected {size}")
        params.append(servo_id)
        params += chunk
    return encode_packet(BROADCAST_ID, Instruction.SYNC_WRITE, params)


def sync_read(address: int, size: int, ids: Iterable[int]) -> bytes:
    """SYNC READ (broadcast): every listed servo answers `size` bytes at `address`, in the order listed."""
    _check_u16("address", address)
    _check_u16("size", size)
    id_list = list(ids)
    if not id_list:
        raise PacketError("sync read ids are empty")
    for servo_id in id_list:
        _check_id(servo_id, allow_broadcast=False)
    if len(set(id_list)) != len(id_list):
        raise PacketError(f"sync read ids contain duplicates: {id_list}")
    return encode_packet(BROADCAST_ID, Instruction.SYNC_READ, _u16(address) + _u16(size) + bytes(id_list))


# --- decoding -------------------------------------------------------------------------------------------------


def decode_frame(buf: bytes | bytearray, start: int, kind: Kind) -> Frame:
    """Decode the frame whose `FF FF FD 00` header is at `buf[start]` (the `PacketParser` hook)."""
    if len(buf) - start < 7:
        return Frame(FrameStatus.NEED_MORE)
    servo_id = buf[start + 4]
    length = buf[start + 5] | (buf[start + 6] << 8)
    top = MAX_ID if kind == "status" else BROADCAST_ID
    if servo_id > top:
        return Frame(FrameStatus.BAD, reason=f"byte 4: id {servo_id:#04x} > {top:#04x}")
    minimum = 4 if kind == "status" else 3
    if not minimum <= length <= MAX_LENGTH:
        return Frame(FrameStatus.BAD, reason=f"bytes 5-6: length {length} outside {minimum}..{MAX_LENGTH}")
    total = 7 + length
    if len(buf) - start < 8:
        return Frame(FrameStatus.NEED_MORE)
    instruction = buf[start + 7]
    if (kind == "status") != (instruction == Instruction.STATUS):
        want = "0x55" if kind == "status" else "not 0x55"
        return Frame(FrameStatus.BAD, reason=f"byte 7: instruction {instruction:#04x}, expected {want}")
    if len(buf) - start < total:
        return Frame(FrameStatus.NEED_MORE)
    got = buf[start + total - 2] | (buf[start + total - 1] << 8)
    expected = crc16(memoryview(buf)[start : start + total - 2])
    if got != expected:
        return Frame(
            FrameStatus.BAD,
            reason=f"bytes {total - 2}-{total - 1}: CRC {got:#06x}, expected {expected:#06x}",
            bad_id=servo_id,
        )
    try:
        region = unstuff(buf[start + 7 : start + total - 2])
    except PacketError as exc:
        return Frame(FrameStatus.BAD, reason=str(exc))
    packet: Packet
    if kind == "status":
        error = region[1]
        packet = StatusPacket(servo_id, error, region[2:], error_names(error))
    else:
        packet = InstructionPacket(servo_id, region[0], region[1:])
    return Frame(FrameStatus.OK, packet=packet, end=start + total)


def decode(data: bytes | bytearray, kind: Kind = "status") -> Packet:
    """Decode exactly one packet; raise `PacketError` naming the byte at fault."""
    return decode_one(data, HEADER, decode_frame, kind)


def parser(kind: Kind = "status", on_bad: Callable[[str, int | None], None] | None = None) -> PacketParser:
    """A resynchronising stream parser for Protocol 2.0 packets of `kind`."""
    return PacketParser(HEADER, decode_frame, kind, on_bad)
