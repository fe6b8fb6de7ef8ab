"""Session recordings: every message of a session in an MCAP file, and how a replay schedules them again.

File layout (written by ``sbd record``, read by ``sbd run tracker --source replay``):

- one MCAP channel per key (topic = the full key, ``sbd/<session>/pose/person``), message encoding ``msgpack``,
  no schema (schema id 0); the payload bytes exactly as they were received;
- ``log_time``: when the recorder received the message (ns since the epoch); ``publish_time``: the message's own
  ``t`` when it has a numeric one, else the receive time; ``sequence``: a per-key counter from 0;
- one metadata record ``sbd`` = ``{session, recorder, version, started}``;
- zstd-compressed chunks, closed every ``flush_interval`` seconds (and when they reach ``chunk_size``) and flushed
  to the disk with fsync, so a crash loses at most the last interval; such a file has no summary or footer, and
  ``read_session`` reads it anyway, up to its last whole chunk.

No Zenoh here (docs/CONVENTIONS.md).
"""
from __future__ import annotations

import math
import os
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Iterator

import msgpack
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

MESSAGE_ENCODING = "msgpack"
METADATA_NAME = "sbd"
VERSION = "1"


class SessionFileError(ValueError):
    """A file that is not a session recording; the message names it."""


def message_time(data: bytes) -> float | None:
    """The ``t`` of a MessagePack map, if it has a finite numeric one."""
    try:
        msg = msgpack.unpackb(data, raw=False, strict_map_key=False)
    except Exception:
        return None
    t = msg.get("t") if isinstance(msg, dict) else None
    if isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t):
        return float(t)
    return None


class SessionWriter:
    """Appends received messages to an MCAP file; ``flush()`` makes everything so far safe on disk."""

    def __init__(self, path: str | Path, session: str, chunk_size: int = 256 * 1024,
                 metadata: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        self._fh: BinaryIO = open(self.path, "wb")
        self._writer = Writer(self._fh, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="sbd record")
        self._writer.add_metadata(METADATA_NAME, {"session": session, "recorder": "sbd record", "version": VERSION,
                                                  "started": f"{time.time():.6f}", **(metadata or {})})
        self._channels: dict[str, int] = {}
        self.counts: Counter[str] = Counter()
        self.total = 0     # messages written
        self.flushed = 0   # messages safe on the disk
        self.closed = False

    def write(self, key: str, data: bytes, received: float) -> None:
        """One message: ``key``, its payload bytes, its receive time (``time.time()`` seconds)."""
        channel = self._channels.get(key)
        if channel is None:
            channel = self._writer.register_channel(key, MESSAGE_ENCODING, 0)
            self._channels[key] = channel
        log_ns = int(received * 1e9)
        t = message_time(data)
        self._writer.add_message(channel, log_time=log_ns, data=data,
                                 publish_time=int(t * 1e9) if t is not None and t > 0 else log_ns,
                                 sequence=self.counts[key])
        self.counts[key] += 1
        self.total += 1

    def flush(self) -> None:
        """Close the chunk in progress and push it to the disk (fsync); nothing to do when nothing is new."""
        if self.flushed == self.total:
            return
        self._writer.flush()
        self._fh.flush()
        os.fsync(self._fh.fileno())
        self.flushed = self.total

    def close(self) -> None:
        """Write the summary and footer (a complete, indexed MCAP file)."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self.flushed = self.total
        finally:
            self._fh.close()


@dataclass(frozen=True)
class Recorded:
    key: str
    data: bytes
    received: float   # receive time, s (log_time)
    published: float  # the message's t (publish_time), s


def read_metadata(path: str | Path) -> dict[str, str]:
    """The ``sbd`` metadata of a recording ({} if none)."""
    for record in _records(path):
        if isinstance(record, Metadata) and record.name == METADATA_NAME:
            return dict(record.metadata)
        if isinstance(record, Message):
            break
    return {}


def read_session(path: str | Path) -> Iterator[Recorded]:
    """Every message in file order (the order they were received); a file cut short by a crash is read up to its
    last whole chunk."""
    channels: dict[int, str] = {}
    for record in _records(path):
        if isinstance(record, Channel):
            channels[record.id] = record.topic
        elif isinstance(record, Message):
            key = channels.get(record.channel_id)
            if key is None:
                continue
            yield Recorded(key, bytes(record.data), record.log_time / 1e9, record.publish_time / 1e9)


def _records(path: str | Path) -> Iterator[Any]:
    p = Path(path)
    try:
        fh = open(p, "rb")
    except FileNotFoundError:
        raise SessionFileError(f"recording {str(p)!r} not found") from None
    with fh:
        reader = StreamReader(fh, skip_magic=False)
        it = reader.records
        while True:
            try:
                record = next(it)
            except StopIteration:
                return
            except Exception as exc:  # a truncated tail (a crash while writing): stop at the last whole record
                if fh.tell() <= 8:
                    raise SessionFileError(f"recording {str(p)!r}: not an MCAP file ({exc!r})") from None
                return
            yield record


# -- replay ---------------------------------------------------------------------------------------------------
@dataclass
class ReplayClock:
    """When each recorded message is due again, and what its ``t`` becomes.

    A message received ``d`` seconds after the first one is due ``d / speed`` after ``start`` (monotonic). Its ``t``
    is kept (``keep_time``) or shifted so that the recording starts now: ``t' = wall_start + (t - first) / speed``,
    ``first`` the first message's receive time — so a republished message's ``t`` is about the time it is sent,
    and keeps its original distance from its receive time (a tracker's capture-to-receive latency).
    """

    first: float          # receive time of the first message, s
    start: float          # monotonic time the replay started
    wall_start: float     # time.time() the replay started
    speed: float = 1.0
    keep_time: bool = False

    def due(self, received: float) -> float:
        return self.start + (received - self.first) / self.speed

    def rewrite(self, t: float) -> float:
        return t if self.keep_time else self.wall_start + (t - self.first) / self.speed
