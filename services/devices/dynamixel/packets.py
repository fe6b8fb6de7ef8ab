"""Types shared by the Dynamixel Protocol 1.0 and 2.0 codecs: packets, errors and the resynchronising parser.

Pure logic: no I/O, no clock. The protocol modules (`protocol1`, `protocol2`) plug a frame decoder into
`PacketParser`; the parser keeps the bytes, finds headers, and skips one byte past every header that does not
start a valid packet, so it recovers from garbage, truncated packets and corrupted checksums.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from typing import Callable, Literal, Protocol

Kind = Literal["status", "instruction"]
"""Which direction a parser decodes: `status` packets come from servos, `instruction` packets from the host."""


class PacketError(ValueError):
    """Bytes that are not a valid packet, or arguments that cannot be encoded; the message names the byte/field."""


@dataclass(frozen=True)
class InstructionPacket:
    """A host → servo packet, parameters unstuffed."""

    id: int  # servo id, 0xFE = broadcast
    instruction: int  # instruction code (ping 0x01, read 0x02, …)
    params: bytes  # parameters after the instruction byte, unstuffed (Protocol 2.0)


@dataclass(frozen=True)
class StatusPacket:
    """A servo → host status packet, parameters unstuffed, error byte decoded by name."""

    id: int  # id of the servo that answered
    error: int  # raw error byte
    params: bytes  # parameters after the error byte (read data, ping data)
    errors: tuple[str, ...]  # names of the error bits/result code set in `error`, empty when none


Packet = InstructionPacket | StatusPacket


class FrameStatus(Enum):
    """Outcome of trying to decode one frame at a header position."""

    OK = "ok"  # a valid packet was decoded
    NEED_MORE = "need_more"  # plausible so far, more bytes are needed
    BAD = "bad"  # not a valid packet: skip one byte and look for the next header


@dataclass(frozen=True)
class Frame:
    """Result of `FrameDecoder` at a header position."""

    status: FrameStatus
    packet: Packet | None = None  # set when status is OK
    end: int = 0  # index one past the packet when OK
    reason: str = ""  # why the frame is BAD (names the byte at fault)
    bad_id: int | None = None  # id of a complete frame whose checksum/CRC failed (a servo answers those)


class FrameDecoder(Protocol):
    """Decodes the frame starting at `start` (where the header has been found) in `buf`."""

    def __call__(self, buf: bytes | bytearray, start: int, kind: Kind) -> Frame: ...


@dataclass
class ParserStats:
    """Counters of what a parser has seen."""

    packets: int = 0  # valid packets decoded
    bad_frames: int = 0  # headers that did not start a valid packet (checksum/CRC, field, stuffing errors)
    skipped_bytes: int = 0  # bytes discarded while resynchronising


class PacketParser:
    """Incremental, resynchronising packet parser for one protocol and one direction.

    `feed(data)` returns the packets completed by `data`. A header whose frame is invalid costs one byte: the
    search restarts at the next byte, so a false header inside garbage or a corrupted packet never hides the
    packet behind it. A plausible but incomplete frame waits for more bytes; `drain()` gives up on it and
    rescans what is buffered (the bus calls it when a reply times out).
    """

    def __init__(
        self,
        header: bytes,
        decoder: FrameDecoder,
        kind: Kind,
        on_bad: Callable[[str, int | None], None] | None = None,
    ) -> None:
        self._header = header
        self._decoder = decoder
        self._kind = kind
        self._buf = bytearray()
        self._on_bad = on_bad
        self.stats = ParserStats()

    @property
    def buffered(self) -> int:
        """Bytes held, waiting for a packet to complete."""
        return len(self._buf)

    def clear(self) -> None:
        """Forget everything buffered (the bus does this before each transaction)."""
        self._buf.clear()

    def feed(self, data: bytes | bytearray) -> list[Packet]:
        """Add bytes; return every packet they complete, in order."""
        self._buf += data
        return self._scan(final=False)

    def drain(self) -> list[Packet]:
        """Treat an incomplete frame at the front as garbage and return every complete packet still buffered."""
        return self._scan(final=True)

    def _scan(self, final: bool) -> list[Packet]:
        out: list[Packet] = []
        buf = self._buf
        pos = 0
        while True:
            i = buf.find(self._header, pos)
            if i < 0:
                # Keep a possible partial header at the end (a lone trailing FF) unless draining.
                keep = 0 if final else _partial_header_len(buf, pos, self._header)
                end = len(buf) - keep
                self.stats.skipped_bytes += end - pos
                pos = end
                break
            self.stats.skipped_bytes += i - pos
            frame = self._decoder(buf, i, self._kind)
            if frame.status is FrameStatus.OK:
                out.append(frame.packet)  # type: ignore[arg-type]  # OK frames carry a packet
                self.stats.packets += 1
                pos = frame.end
            elif frame.status is FrameStatus.NEED_MORE and not final:
                pos = i
                break
            else:
                if frame.status is FrameStatus.BAD:
                    self.stats.bad_frames += 1
                    if self._on_bad is not None:
                        self._on_bad(frame.reason, frame.bad_id)
                self.stats.skipped_bytes += 1
                pos = i + 1
        del buf[:pos]
        return out


def _partial_header_len(buf: bytearray, pos: int, header: bytes) -> int:
    """Length of the longest proper prefix of `header` that `buf[pos:]` ends with."""
    for k in range(min(len(header) - 1, len(buf) - pos), 0, -1):
        if buf.endswith(header[:k]):
            return k
    return 0


def decode_one(data: bytes | bytearray, header: bytes, decode_frame: FrameDecoder, kind: Kind) -> Packet:
    """Decode exactly one packet of either protocol; raise `PacketError` naming the byte at fault."""
    if data[:len(header)] != header:
        raise PacketError(f"bytes 0-{len(header) - 1}: header {bytes(data[:len(header)]).hex(' ')}, "
                          f"expected {header.hex(' ')}")
    frame = decode_frame(data, 0, kind)
    if frame.status is FrameStatus.NEED_MORE:
        raise PacketError(f"truncated packet: {len(data)} bytes")
    if frame.status is FrameStatus.BAD:
        raise PacketError(frame.reason)
    if frame.end != len(data):
        raise PacketError(f"byte {frame.end}: {len(data) - frame.end} bytes after the packet")
    return frame.packet  # type: ignore[return-value]  # OK frames carry a packet
