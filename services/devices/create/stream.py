"""Resynchronising parser of Open Interface Stream (148) frames, fed arbitrary byte chunks.

A frame is ``[19][n][id][data]…[checksum]``: ``n`` counts the bytes between itself and the checksum, and all
bytes of the frame, checksum included, sum to 0 mod 256. The parser is a state machine over a small buffer
that always starts at a candidate header:

    HEADER  look for 19; every other byte is junk
    LENGTH  the next byte is n; reject at once an n that cannot be right (too small, too long, or not the
            length of the requested packet list)
    BODY    wait for n + 1 more bytes, then check the checksum and that the payload splits exactly into known
            packets (and, when configured, exactly the requested ids in order)

On any mismatch the candidate header is dropped and scanning restarts at the byte right after it, so a real
frame that began inside a false candidate (19 occurs in data; the firmware prints ASCII text such as a reset
banner into the stream) is still found. Nothing is lost by a false candidate unless the false candidate itself
passes every check, and that is then a frame with a correct checksum.

Latency: a frame is emitted as soon as its last byte arrives. A false header can hold back the bytes after it
until it is resolved, i.e. for at most one maximum frame length of further input (one frame length when the
id list is configured).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Sequence

from services.devices.create import protocol as oi


class Frame(dict):
    """One accepted frame: a ``dict`` {packet id: decoded value} with extras:

    ``raw``    the frame's bytes (header to checksum);
    ``raw_values`` {packet id: raw integer};
    ``start``  the offset of its header in the parser's input (bytes fed since creation / ``reset``).
    """

    raw: bytes
    raw_values: dict[int, int]
    start: int

    def __init__(self, values: dict[int, Any], raw: bytes, raw_values: dict[int, int], start: int) -> None:
        super().__init__(values)
        self.raw = raw
        self.raw_values = raw_values
        self.start = start

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(self.keys())


@dataclass
class StreamParserConfig:
    """What the parser accepts."""

    expected_ids: tuple[int, ...] | None = None  # exact ids requested with 148; None: any known ids (our choice)
    max_frame: int = oi.MAX_STREAM_FRAME          # longest frame, bytes (≤ 172 at 115200 baud: docs/DEVICES.md §2.4)


@dataclass
class StreamStats:
    good_frames: int = 0      # frames accepted
    bad_frames: int = 0       # candidate headers rejected (bad length, structure or checksum)
    bad_checksums: int = 0    # of which: the checksum was wrong
    junk_bytes: int = 0       # bytes that belong to no accepted frame (false headers included)


class StreamParser:
    """Feed bytes with ``feed(chunk)``; it returns the frames completed by that chunk, in order."""

    def __init__(self, config: StreamParserConfig | None = None) -> None:
        self.config = config or StreamParserConfig()
        ids = self.config.expected_ids
        self._expected_n: int | None = None
        if ids is not None:
            ids = tuple(ids)
            for i in ids:
                oi.packet_spec(i)  # unknown id -> CreateValueError naming it
            self.config.expected_ids = ids
            self._expected_n = oi.stream_frame_length(ids) - 3
            if self._expected_n + 3 > self.config.max_frame:
                raise oi.CreateValueError(
                    f"expected_ids make a {self._expected_n + 3}-byte frame, over max_frame {self.config.max_frame}")
        self.stats = StreamStats()
        self._buf = bytearray()   # starts at a candidate header when non-empty
        self._buf_start = 0       # input offset of _buf[0]

    def reset(self) -> None:
        """Forget buffered bytes and statistics (e.g. after reopening the port)."""
        self.stats = StreamStats()
        self._buf = bytearray()
        self._buf_start = 0

    @property
    def pending(self) -> int:
        """Bytes held back waiting to complete a candidate frame."""
        return len(self._buf)

    def _length_ok(self, n: int) -> bool:
        if self._expected_n is not None:
            return n == self._expected_n
        return 2 <= n <= self.config.max_frame - 3

    def _check(self, frame: bytes) -> list[tuple[int, bytes]] | None:
        parts = oi.split_payload(frame[2:-1])
        if parts is None:
            return None
        if self.config.expected_ids is not None and tuple(i for i, _ in parts) != self.config.expected_ids:
            return None
        return parts

    def feed(self, chunk: bytes | bytearray | memoryview) -> list[Frame]:
        """Consume ``chunk`` and return the frames it completed. Never raises on any input."""
        buf = self._buf
        buf += chunk
        base = self._buf_start
        stats = self.stats
        out: list[Frame] = []
        pos = 0
        header = oi.STREAM_HEADER
        while True:
            h = buf.find(header, pos)
            if h < 0:
                stats.junk_bytes += len(buf) - pos
                pos = len(buf)
                break
            stats.junk_bytes += h - pos
            pos = h
            if len(buf) < h + 2:
                break                                    # LENGTH: wait for n
            n = buf[h + 1]
            if not self._length_ok(n):
                stats.bad_frames += 1
                stats.junk_bytes += 1
                pos = h + 1
                continue
            if self.config.expected_ids is not None and len(buf) >= h + 3 and buf[h + 2] != self.config.expected_ids[0]:
                stats.bad_frames += 1                    # first id wrong: reject without waiting for the body
                stats.junk_bytes += 1
                pos = h + 1
                continue
            end = h + n + 3
            if len(buf) < end:
                break                                    # BODY: wait for the rest
            frame = bytes(buf[h:end])
            parts = self._check(frame) if sum(frame) & 0xFF == 0 else None
            if parts is None:
                stats.bad_frames += 1
                if sum(frame) & 0xFF:
                    stats.bad_checksums += 1
                stats.junk_bytes += 1
                pos = h + 1
                continue
            raw_values = {i: oi.PACKETS[i].raw_from(d) for i, d in parts}
            values = {i: oi.PACKETS[i].decode(r) for i, r in raw_values.items()}
            out.append(Frame(values, frame, raw_values, base + h))
            stats.good_frames += 1
            pos = end
        del buf[:pos]
        self._buf_start = base + pos
        return out


def parse_all(data: bytes, expected_ids: Sequence[int] | None = None) -> list[Frame]:
    """All frames in ``data`` (a convenience for tests and tools)."""
    parser = StreamParser(StreamParserConfig(tuple(expected_ids) if expected_ids is not None else None))
    return parser.feed(data)
