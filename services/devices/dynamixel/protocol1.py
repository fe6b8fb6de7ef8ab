"""Dynamixel Protocol 1.0 codec (AX-12A and the other servos of Robotis Bioloid kits).

Instruction `FF FF id len inst params… chk`, status `FF FF id len err params… chk`, `len = params + 2`,
`chk = ~(id + len + inst|err + Σparams) & 0xFF` (docs/DEVICES.md §3.1). Pure logic.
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

HEADER = b"\xff\xff"
BROADCAST_ID = 0xFE
MAX_ID = 0xFD  # highest id a servo can have (0xFE is broadcast)
MAX_PARAMS = 253  # len is one byte and counts params + 2


class Instruction(IntEnum):
    """Protocol 1.0 instruction codes."""

    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    RESET = 0x06
    SYNC_WRITE = 0x83
    BULK_READ = 0x92  # MX only; AX has neither sync read nor bulk read


ERROR_BITS: dict[int, str] = {
    0: "voltage",
    1: "angle_limit",
    2: "overheating",
    3: "range",
    4: "checksum",
    5: "overload",
    6: "instruction",
}
"""Status error byte: bit number → name."""

ERROR_NAMES: tuple[str, ...] = tuple(ERROR_BITS.values())

ALARM_ERRORS = frozenset({"voltage", "overheating", "overload"})
"""Bits that report the servo's hardware state (the data of the reply is still valid)."""

FAILURE_ERRORS = frozenset(ERROR_NAMES) - ALARM_ERRORS
"""Bits that say the instruction was rejected (angle limit, range, checksum, instruction)."""


def error_names(error: int) -> tuple[str, ...]:
    """Names of the bits set in a status error byte, lowest bit first."""
    if not 0 <= error <= 0xFF:
        raise PacketError(f"error byte {error} out of range 0..255")
    return tuple(name for bit, name in ERROR_BITS.items() if error & (1 << bit))


def error_byte(names: Iterable[str]) -> int:
    """Error byte with the named bits set (inverse of `error_names`)."""
    byte = 0
    for name in names:
        bits = [bit for bit, n in ERROR_BITS.items() if n == name]
        if not bits:
            raise PacketError(f"unknown Protocol 1.0 error name {name!r}; known: {', '.join(ERROR_NAMES)}")
        byte |= 1 << bits[0]
    return byte


def checksum(body: bytes | bytearray) -> int:
    """`~(id + len + inst + Σparams) & 0xFF` over `body` = id, len, inst/err, params."""
    return ~sum(body) & 0xFF


def _check_id(servo_id: int, allow_broadcast: bool = True) -> None:
    top = BROADCAST_ID if allow_broadcast else MAX_ID
    if not 0 <= servo_id <= top:
        raise PacketError(f"id {servo_id} out of range 0..{top:#x}")


def _check_byte(name: str, value: int) -> None:
    if not 0 <= value <= 0xFF:
        raise PacketError(f"{name} {value} out of range 0..255")


def encode_packet(servo_id: int, code: int, params: bytes | bytearray = b"") -> bytes:
    """Frame one packet; `code` is the instruction (host → servo) or the error byte (servo → host)."""
    _check_id(servo_id)
    _check_byte("instruction/error", code)
    if len(params) > MAX_PARAMS:
        raise PacketError(f"params length {len(params)} exceeds {MAX_PARAMS}")
    body = bytes([servo_id, len(params) + 2, code]) + bytes(params)
    return HEADER + body + bytes([checksum(body)])


def encode_status(servo_id: int, error: int = 0, params: bytes | bytearray = b"") -> bytes:
    """A status packet as a servo sends it (the emulator's side)."""
    _check_id(servo_id, allow_broadcast=False)
    return encode_packet(servo_id, error, params)


# --- instruction builders -------------------------------------------------------------------------------------


def ping(servo_id: int) -> bytes:
    """PING: the servo answers an empty status packet."""
    return encode_packet(servo_id, Instruction.PING)


def read(servo_id: int, address: int, length: int) -> bytes:
    """READ `length` bytes from `address`."""
    _check_byte("address", address)
    _check_byte("length", length)
    return encode_packet(servo_id, Instruction.READ, bytes([address, length]))


def write(servo_id: int, address: int, data: bytes | bytearray) -> bytes:
    """WRITE `data` at `address`."""
    _check_byte("address", address)
    if not data:
        raise PacketError("data is empty")
    return encode_packet(servo_id, Instruction.WRITE, bytes([address]) + bytes(data))


def reg_write(servo_id: int, address: int, data: bytes | bytearray) -> bytes:
    """REG WRITE: like WRITE, applied when ACTION arrives."""
    _check_byte("address", address)
    if not data:
        raise PacketError("data is empty")
    return encode_packet(servo_id, Instruction.REG_WRITE, bytes([address]) + bytes(data))


def action(servo_id: int = BROADCAST_ID) -> bytes:
    """ACTION: apply registered writes (usually broadcast)."""
    return encode_packet(servo_id, Instruction.ACTION)


def reset(servo_id: int) -> bytes:
    """RESET: factory defaults, id included (the servo comes back as id 1)."""
    return encode_packet(servo_id, Instruction.RESET)


def sync_write(address: int, size: int, data: Mapping[int, bytes | bytearray]) -> bytes:
    """SYNC WRITE (broadcast, no reply): `size` bytes at `address` for every id in `data`."""
    _check_byte("address", address)
    _check_byte("size", size)
    if not data:
        raise PacketError("sync write data is empty")
    params = bytearray([address, size])
    for servo_id, chunk in data.items():
        _check_id(servo_id, allow_broadcast=False)
        if len(chunk) != size:
            raise PacketError(f"sync write data for id {servo_id} has {len(chunk)} bytes, expected {size}")
        params.append(servo_id)
        params += chunk
    return encode_packet(BROADCAST_ID, Instruction.SYNC_WRITE, params)


# --- decoding -------------------------------------------------------------------------------------------------


def decode_frame(buf: bytes | bytearray, start: int, kind: Kind) -> Frame:
    """Decode the frame whose `FF FF` header is at `buf[start]` (the `PacketParser` hook)."""
    if len(buf) - start < 4:
        return Frame(FrameStatus.NEED_MORE)
    servo_id = buf[start + 2]
    length = buf[start + 3]
    top = MAX_ID if kind == "status" else BROADCAST_ID
    if servo_id > top:
        return Frame(FrameStatus.BAD, reason=f"byte 2: id {servo_id:#04x} > {top:#04x}")
    if length < 2:
        return Frame(FrameStatus.BAD, reason=f"byte 3: length {length} < 2")
    total = length + 4
    if len(buf) - start < total:
        return Frame(FrameStatus.NEED_MORE)
    code = buf[start + 4]
    if kind == "status" and code & 0x80:
        return Frame(FrameStatus.BAD, reason=f"byte 4: error byte {code:#04x} has the unused bit 7 set")
    body = buf[start + 2 : start + total - 1]
    expected = checksum(body)
    got = buf[start + total - 1]
    if got != expected:
        return Frame(
            FrameStatus.BAD,
            reason=f"byte {total - 1}: checksum {got:#04x}, expected {expected:#04x}",
            bad_id=servo_id,
        )
    params = bytes(buf[start + 5 : start + total - 1])
    packet: Packet
    if kind == "status":
        packet = StatusPacket(servo_id, code, params, error_names(code))
    else:
        packet = InstructionPacket(servo_id, code, params)
    return Frame(FrameStatus.OK, packet=packet, end=start + total)


def decode(data: bytes | bytearray, kind: Kind = "status") -> Packet:
    """Decode exactly one packet; raise `PacketError` naming the byte at fault."""
    return decode_one(data, HEADER, decode_frame, kind)


def parser(kind: Kind = "status", on_bad: Callable[[str, int | None], None] | None = None) -> PacketParser:
    """A resynchronising stream parser for Protocol 1.0 packets of `kind`."""
    return PacketParser(HEADER, decode_frame, kind, on_bad)
