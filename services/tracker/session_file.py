"""Session recordings: reading the MCAP files of ``sbd record``, and how a replay schedules their messages again.

``sbd record`` writes (docs/FOXGLOVE.md §2; the writer is ``sbd/record.py``'s, the channels
``services/dashboard/foxglove``'s), ``sbd run tracker --source replay`` reads:

- **version 2** (metadata ``sbd.version`` "2"): one JSON channel per key, topic = the full key
  (``sbd/<session>/pose/person``), schema ``sbd.<channel>`` (JSON Schema), each message the payload as
  validated; payloads that broke their schema on the ``/sbd/invalid`` channel as ``{key, reason, payload}``
  (the bytes in base64); Foxglove's own channels beside them (``/pose/...``, ``/tf``, ``/arena``: topics not
  under ``sbd/``, not read back here);
- **version 1** (before Foxglove): one channel per key, message encoding ``msgpack``, no schema, the payload
  bytes as received; ``publish_time`` the message's ``t``.

Both: ``log_time`` is when the recorder received the message (ns since the epoch); one metadata record ``sbd`` =
``{session, recorder, version, started}``; compressed chunks flushed to the disk every ``--flush-interval``, so a
file cut short by a crash has no summary or footer and ``read_session`` reads it anyway, up to its last whole
chunk. Every message comes back as MessagePack bytes (version 2's JSON re-packed), as a receiver would get it.

No Zenoh here (docs/CONVENTIONS.md).
"""
from __future__ import annotations

import base64
import binascii
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterator

import msgpack
from mcap.records import Channel, Message, Metadata, Schema
from mcap.stream_reader import StreamReader

METADATA_NAME = "sbd"
MSGPACK = "msgpack"              # version 1's message encoding
JSON = "json"                    # version 2's
INVALID_SCHEMA = "sbd.invalid"   # version 2: the payloads that broke their schema
KEY_PREFIX = "sbd/"              # a session's own channels (their topic is the key)


class SessionFileError(ValueError):
    """A file that is not a session recording; the message names it."""


def message_time(msg: Any) -> float | None:
    """The ``t`` of a decoded message, if it has a finite numeric one."""
    t = msg.get("t") if isinstance(msg, dict) else None
    if isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t):
        return float(t)
    return None


@dataclass(frozen=True)
class Recorded:
    key: str
    data: bytes       # the payload, MessagePack
    received: float   # receive time, s (log_time)
    published: float  # the message's t, s (the receive time for a message without one)


def read_metadata(path: str | Path) -> dict[str, str]:
    """The ``sbd`` metadata of a recording ({} if none)."""
    for record in _records(path):
        if isinstance(record, Metadata) and record.name == METADATA_NAME:
            return dict(record.metadata)
        if isinstance(record, Message):
            break
    return {}


def read_session(path: str | Path) -> Iterator[Recorded]:
    """Every message of the session in file order (the order they were received), from a file of either
    version; a file cut short by a crash is read up to its last whole chunk."""
    schemas: dict[int, str] = {}
    channels: dict[int, tuple[str, str]] = {}  # id -> (topic, how to read it: MSGPACK, JSON or INVALID_SCHEMA)
    for record in _records(path):
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            if record.message_encoding == MSGPACK:
                channels[record.id] = (record.topic, MSGPACK)
            elif record.message_encoding == JSON and schemas.get(record.schema_id) == INVALID_SCHEMA:
                channels[record.id] = (record.topic, INVALID_SCHEMA)
            elif record.message_encoding == JSON and record.topic.startswith(KEY_PREFIX):
                channels[record.id] = (record.topic, JSON)
        elif isinstance(record, Message):
            found = channels.get(record.channel_id)
            if found is None:
                continue
            key, how = found
            received = record.log_time / 1e9
            if how == MSGPACK:
                yield Recorded(key, bytes(record.data), received, record.publish_time / 1e9)
                continue
            try:
                msg = json.loads(record.data)
                if how == INVALID_SCHEMA:
                    key, data = msg["key"], base64.b64decode(msg["payload"], validate=True)
                    yield Recorded(key, data, received, received)
                    continue
            except (ValueError, KeyError, TypeError, binascii.Error):
                continue  # not what the writer writes: nothing to replay
            t = message_time(msg)
            yield Recorded(key, msgpack.packb(msg, use_bin_type=True), received, received if t is None else t)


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
