"""Append-only, crash-safe record files and the trash folders beside them (docs/DATASETS.md, docs/MOTIONS.md §2).

A file is a ``magic`` signature (8 bytes: what it holds and its format version) then records
``SYNC | length (u32 LE) | crc32 (u32 LE) | payload``, the payload one MessagePack map with a ``type``. A torn
or corrupted record is found by its length and CRC and skipped (resynchronising on the next intact record), so
a crash mid-write loses only the record it was writing. Shared by the matcher's datasets and the motions
service's programs.
"""
from __future__ import annotations

import math
import os
import struct
import time
import zlib
from pathlib import Path
from typing import Any, Mapping, Protocol, Sequence

import msgpack

SYNC = b"\xa5\x5a"               # start of every record (lets the reader resynchronise after damage)
_HEAD = struct.Struct("<2sII")   # sync, payload length, crc32(length bytes + payload)
MAX_RECORD = 1 << 20             # bytes; a longer length field is damage; ours


class RecordError(ValueError):
    """A record that cannot be written (too large)."""


class Damage(Protocol):
    """Where ``read_records`` counts what it dropped (``LoadReport`` of datasets and programs)."""

    dropped_records: int
    dropped_bytes: int
    problems: list[str]


def encode_record(payload: Mapping[str, Any]) -> bytes:
    """One framed record of a MessagePack map."""
    body = msgpack.packb(dict(payload), use_bin_type=True)
    if len(body) > MAX_RECORD:
        raise RecordError(f"record: {len(body)} bytes is over the {MAX_RECORD} byte limit")
    length = struct.pack("<I", len(body))
    return SYNC + length + struct.pack("<I", zlib.crc32(body, zlib.crc32(length))) + body


def _parse_at(data: bytes, pos: int) -> tuple[dict, int] | None:
    """The record at ``pos`` and the offset after it, or None when it is damaged."""
    if pos + _HEAD.size > len(data) or data[pos:pos + 2] != SYNC:
        return None
    _, length, crc = _HEAD.unpack_from(data, pos)
    end = pos + _HEAD.size + length
    if length > MAX_RECORD or end > len(data):
        return None
    body = data[pos + _HEAD.size:end]
    if zlib.crc32(body, zlib.crc32(data[pos + 2:pos + 6])) != crc:
        return None
    try:
        rec = msgpack.unpackb(body, raw=False, strict_map_key=False)
    except Exception:  # msgpack raises several unrelated types for garbage
        return None
    if not isinstance(rec, dict) or not isinstance(rec.get("type"), str):
        return None
    return rec, end


def read_records(data: bytes, report: Damage, magic: bytes, what: str = "dataset") -> tuple[list[dict], int]:
    """All intact records of a file's bytes and the offset just after the last intact one. Damaged spans are
    skipped (resynchronising on the next valid record) and counted in ``report``."""
    if data[:len(magic)] != magic:
        report.problems.append(f"not a {what} file (bad magic)" if len(data) >= len(magic) else
                               "file shorter than its signature")
        report.dropped_bytes += len(data)
        return [], 0
    pos = len(magic)
    good_end = pos
    records = []
    while pos < len(data):
        got = _parse_at(data, pos)
        if got is not None:
            rec, pos = got
            records.append(rec)
            good_end = pos
            continue
        nxt = data.find(SYNC, pos + 1)
        while nxt != -1 and _parse_at(data, nxt) is None:
            nxt = data.find(SYNC, nxt + 1)
        stop = len(data) if nxt == -1 else nxt
        report.dropped_records += 1
        report.dropped_bytes += stop - pos
        where = "torn or corrupted tail" if nxt == -1 else "corrupted record"
        report.problems.append(f"{where}: {stop - pos} bytes at offset {pos} dropped")
        pos = stop
    return records, good_end


def fsync_dir(path: Path) -> None:
    """fsync a directory (a rename is durable only then); errors are ignored (not every file system can)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def stamp_name(now: float) -> str:
    """``YYYYmmdd-HHMMSS-mmm`` (UTC) of a time: dataset, program and trash folder names."""
    ms = int(round((now - math.floor(now)) * 1000)) % 1000
    return time.strftime("%Y%m%d-%H%M%S", time.gmtime(now)) + f"-{ms:03d}"


def move_to_trash(trash_dir: Path, paths: Sequence[Path], now: float) -> str:
    """Move ``paths`` into a new folder ``trash_dir/<stamp>[-k]``; returns the folder's name."""
    trash_dir.mkdir(exist_ok=True)
    base = stamp_name(now)
    folder, k = base, 2
    while (trash_dir / folder).exists():
        folder, k = f"{base}-{k}", k + 1
    dest = trash_dir / folder
    dest.mkdir()
    for p in paths:
        os.replace(p, dest / p.name)
    fsync_dir(dest)
    fsync_dir(trash_dir.parent)
    return folder
