"""Per-user example stores: one append-only, crash-safe file per user (docs/TOUCH.md §5).

Seed 002 found that how people touch depends strongly on the person, so every user teaches an interpreter of
their own: ``<dir>/<user>.touch`` is ``MAGIC`` then records (the framing of common/records.py: sync, length,
CRC-32, MessagePack): a ``header`` then one ``example`` per teaching, fsynced before ``append`` returns. A crash
loses at most the example being written; a torn tail is cut off when the file is opened again, so that later
examples follow intact ones.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from common import records
from common.keys import ID_PATTERN
from common.records import fsync_dir

from .interpreter import Context, Example, TouchError, check_pattern

MAGIC = b"SBDTOUC1"   # file signature, format version 1
SUFFIX = ".touch"
FORMAT = 1


@dataclass
class LoadReport:
    user: str
    examples: int = 0
    dropped_records: int = 0
    dropped_bytes: int = 0
    problems: list[str] = field(default_factory=list)


def check_user(user: Any) -> str:
    if not isinstance(user, str) or not ID_PATTERN.fullmatch(user):
        raise TouchError(f"user: expected a name like {ID_PATTERN.pattern}, got {user!r}")
    return user


def to_record(e: Example, names: Sequence[str], now: float, **meta: Any) -> dict:
    c = e.context
    return {"type": "example", "t": float(now), "touch": {s: float(v) for s, v in e.touch.items()},
            "names": list(names), "joints": c.joints.tolist(), "orientation": c.orientation.tolist(),
            "cog_velocity": c.cog_velocity.tolist(), "modification": np.asarray(e.modification, float).tolist(),
            **meta}


def from_record(r: dict, names: Sequence[str]) -> Example:
    """An ``example`` record, its joints put in ``names`` order; TouchError names what does not fit."""
    got = r.get("names")
    if not isinstance(got, list) or sorted(got) != sorted(names):
        raise TouchError(f"names: the example's joints {got!r} are not the body's {list(names)}")
    order = [got.index(n) for n in names]
    joints = np.asarray(r["joints"], float)
    mod = np.asarray(r["modification"], float)
    if joints.shape != (len(got),) or mod.shape != (len(got),):
        raise TouchError("joints/modification: expected one number per joint")
    ctx = Context.of(joints[order], r["orientation"], r["cog_velocity"])
    return Example(check_pattern(r["touch"], "touch"), ctx, mod[order])


class ExampleStore:
    """The examples of ``user`` in ``directory``, for a body with joints ``names``."""

    def __init__(self, directory: str | os.PathLike, user: str, names: Sequence[str]) -> None:
        self.dir = Path(directory)
        self.user = check_user(user)
        self.names = tuple(names)
        self.path = self.dir / f"{user}{SUFFIX}"

    def load(self) -> tuple[list[Example], LoadReport]:
        """Every intact example (damaged records and examples of another body are reported and skipped); a torn
        tail is cut off the file."""
        report = LoadReport(self.user)
        if not self.path.exists():
            return [], report
        data = self.path.read_bytes()
        recs, good_end = records.read_records(data, report, MAGIC, "touch example")
        if recs and good_end < len(data) and data.find(records.SYNC, good_end + 1) == -1:
            with open(self.path, "r+b") as f:   # nothing intact after the tear: appends follow intact records
                f.truncate(good_end)
                os.fsync(f.fileno())
        out = []
        for k, r in enumerate(recs):
            if r["type"] != "example":
                continue
            try:
                out.append(from_record(r, self.names))
            except (TouchError, KeyError, TypeError, ValueError) as exc:
                report.problems.append(f"record {k}: dropped ({exc})")
                report.dropped_records += 1
        report.examples = len(out)
        return out, report

    def append(self, example: Example, now: float, **meta: Any) -> None:
        """Write one example (and the header first in a new file), fsynced before it returns."""
        data = records.encode_record(to_record(example, self.names, now, **meta))
        self.dir.mkdir(parents=True, exist_ok=True)
        fresh = not self.path.exists() or self.path.stat().st_size == 0
        with open(self.path, "ab") as f:
            if fresh:
                data = MAGIC + records.encode_record({"type": "header", "format": FORMAT, "user": self.user,
                                                      "created": float(now)}) + data
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        if fresh:
            fsync_dir(self.dir)


def users(directory: str | os.PathLike) -> list[str]:
    """The users with a store in ``directory``."""
    return sorted(p.name[:-len(SUFFIX)] for p in Path(directory).glob("*" + SUFFIX))
