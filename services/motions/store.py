"""The program store: one append-only, crash-safe file per program, every version kept (docs/MOTIONS.md §2).

``<data-dir>/<name>.motion`` is ``MAGIC`` then records (framing: common/records.py): a ``header``, then
``version`` (a whole program, its number and its parent), ``cursor`` (undo, redo and select move the current
version), ``rec`` + ``sample``s (a recording as it happens, flushed every second), ``played`` and
``performed`` (what a play did). A recording that a crash interrupted — samples not followed by a ``version``
— is loaded as a version of its own (``recovered``). A torn tail loads up to the tear. ``delete`` moves the
file to ``trash/<stamp>/``; nothing is ever unlinked.
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from common import records
from common.records import fsync_dir, move_to_trash, stamp_name

from .library import Movement
from .program import Program, ProgramError, check_name, from_csv, max_points, parse_program, to_csv

MAGIC = b"SBDMOTN1"      # file signature, format version 1
SUFFIX = ".motion"
TRASH = "trash"
LIBRARY = "library.lib"
LIB_MAGIC = b"SBDMLIB1"  # the movement library's file, format version 1
FORMAT = 1


@dataclass
class LoadReport:
    name: str
    versions: int = 0
    recovered: bool = False                       # a crash-interrupted recording was loaded as a version
    dropped_records: int = 0
    dropped_bytes: int = 0
    problems: list[str] = field(default_factory=list)


@dataclass
class History:
    """Every version of one program, the current one, and what was played."""

    name: str
    created: float
    versions: dict[int, Program] = field(default_factory=dict)
    parents: dict[int, int | None] = field(default_factory=dict)
    current: int = 0
    played: dict[int, list[dict]] = field(default_factory=dict)      # version -> plays {on, complete, ...}
    performed: dict[int, list[dict]] = field(default_factory=dict)   # version -> evolutions {on, t, points}
    report: LoadReport | None = None

    @property
    def program(self) -> Program:
        return self.versions[self.current]

    def played_through(self, version: int, on: str) -> bool:
        return any(p.get("on") == on and p.get("complete") for p in self.played.get(version, ()))

    def summary(self) -> dict:
        p = self.program
        return {"name": self.name, "kind": p.kind, "version": self.current, "versions": len(self.versions),
                "points": len(p), "duration": p.duration, "sim_played": self.played_through(self.current, "sim")}


class Recording:
    """A recording appended to its program's file as it happens; ``finish`` makes it a version."""

    def __init__(self, store: "ProgramStore", name: str, kind: str, frame: str, names: list[str] | None,
                 now: float, fsync_s: float) -> None:
        self.store, self.name, self.kind, self.frame, self.names = store, name, kind, frame, names
        self.created = now
        self.fsync_s = fsync_s
        self.t: list[float] = []
        self.points: list[list[float]] = []
        self._last_sync = now
        self._file = store._open(name, now)
        self._file.write(records.encode_record({"type": "rec", "kind": kind, "frame": frame, "names": names,
                                                "created": now}))
        self.flush()

    @property
    def full(self) -> bool:
        """It holds as many samples as a version may (``program.max_points``): the recording must end."""
        return bool(self.t) and len(self.t) >= max_points(len(self.points[0]))

    def append(self, t: float, point: Iterable[float], now: float) -> bool:
        """One sample at its source's time ``t`` (s); a time not after the last is dropped (returns False), and
        so is every sample once the recording is ``full``."""
        if self.t and (t <= self.t[-1] or self.full):
            return False
        row = [float(v) for v in point]
        self.t.append(float(t))
        self.points.append(row)
        self._file.write(records.encode_record({"type": "sample", "t": float(t), "p": row}))
        if now - self._last_sync >= self.fsync_s or now < self._last_sync:
            self.flush()
            self._last_sync = now
        return True

    def flush(self) -> None:
        self._file.flush()
        os.fsync(self._file.fileno())

    def finish(self, now: float) -> History | None:
        """The recording as a new version (None, and nothing more written, when it holds no sample)."""
        self._file.close()
        if not self.t:
            return None
        prog = _recorded(self.name, self.kind, self.frame, self.names, self.created, self.t, self.points)
        return self.store._append_version(self.name, prog, now)


def _recorded(name: str, kind: str, frame: str, names: list[str] | None, created: float, t: list[float],
              points: list[list[float]], recovered: bool = False) -> Program:
    ts = np.array(t, dtype=np.float64)
    step: dict[str, Any] = {"edit": "record", "start": float(ts[0])}
    if recovered:
        step["recovered"] = True
    return Program(name, kind, frame, ts - ts[0], np.array(points, dtype=np.float64), tuple(names) if names else None,
                   created, (step,))


class ProgramStore:
    """The programs of one robot in ``data_dir`` (trash in ``data_dir/trash/<stamp>/``)."""

    def __init__(self, data_dir: str | os.PathLike, fsync_s: float = 1.0) -> None:
        self.dir = Path(data_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.trash_dir = self.dir / TRASH
        self.fsync_s = fsync_s
        self.programs: dict[str, History] = {}
        self._files: dict[str, Any] = {}

    # -- files ------------------------------------------------------------------------------------------------
    def path(self, name: str) -> Path:
        return self.dir / (check_name(name) + SUFFIX)

    def _open(self, name: str, now: float):
        """The program's file for appending (created with its header when new)."""
        path = self.path(name)
        fresh = not path.exists()
        f = open(path, "ab")
        if fresh:
            f.write(MAGIC + records.encode_record({"type": "header", "format": FORMAT, "name": name,
                                                   "created": float(now)}))
            f.flush()
            os.fsync(f.fileno())
            fsync_dir(self.dir)
        return f

    def _append(self, name: str, recs: list[dict], now: float) -> None:
        data = b"".join(records.encode_record(r) for r in recs)  # encoded first: a record too large writes nothing
        with self._open(name, now) as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())

    def _append_version(self, name: str, prog: Program, now: float, parent: int | None = None) -> History:
        h = self.programs.get(name)
        v = max(h.versions) + 1 if h else 1
        if h is not None and parent is None:
            parent = h.current
        self._append(name, [{"type": "version", "v": v, "parent": parent, "made": float(now),
                             "program": to_disk(prog)}], now)
        if h is None:
            h = self.programs[name] = History(name, prog.created)
        h.versions[v], h.parents[v], h.current = prog, parent, v
        return h

    # -- loading ----------------------------------------------------------------------------------------------
    def load_all(self) -> list[LoadReport]:
        """Every program of the directory (a damaged one loads what is intact; one without a readable version
        is reported and skipped)."""
        self.programs.clear()
        reports = []
        for path in sorted(self.dir.glob("*" + SUFFIX)):
            name = path.name[:-len(SUFFIX)]
            h = load_file(path, name)
            reports.append(h.report if isinstance(h, History) else h)
            if isinstance(h, History):
                self.programs[name] = h
                if h.report.recovered:  # written down, so that later records follow a version, not the samples
                    v = h.current
                    self._append(name, [{"type": "version", "v": v, "parent": h.parents[v], "made": 0.0,
                                         "program": to_disk(h.program)}], 0.0)
        return reports

    # -- operations (each one record, fsynced before it returns) ----------------------------------------------
    def get(self, name: str) -> History:
        try:
            return self.programs[check_name(name)]
        except KeyError:
            raise ProgramError(f"name: no program {name!r}") from None

    def names(self) -> list[str]:
        return sorted(self.programs)

    def new_name(self, now: float, prefix: str = "") -> str:
        base = prefix + stamp_name(now)
        name, k = base, 2
        while name in self.programs or self.path(name).exists():
            name, k = f"{base}-{k}", k + 1
        return name

    def put(self, data: Any, now: float, name: str | None = None) -> History:
        """A validated program as a new program, or as a new version of the one of that name."""
        prog = parse_program(data, name)
        return self._append_version(prog.name, replace(prog, created=prog.created or now), now)

    def commit_edit(self, name: str, prog: Program, now: float) -> History:
        return self._append_version(name, prog, now)

    def _cursor(self, h: History, v: int, now: float) -> History:
        self._append(h.name, [{"type": "cursor", "v": v}], now)
        h.current = v
        return h

    def undo(self, name: str, now: float) -> History:
        h = self.get(name)
        parent = h.parents.get(h.current)
        if parent is None:
            raise ProgramError(f"undo: {name} is at its first version")
        return self._cursor(h, parent, now)

    def redo(self, name: str, now: float) -> History:
        h = self.get(name)
        children = [v for v, p in h.parents.items() if p == h.current]
        if not children:
            raise ProgramError(f"redo: nothing to redo in {name}")
        return self._cursor(h, max(children), now)   # the newest branch: the one undone last

    def select(self, name: str, version: int | None, now: float) -> History:
        h = self.get(name)
        if version is None:
            return h
        if version not in h.versions:
            raise ProgramError(f"version: {name} has no version {version!r}")
        return self._cursor(h, version, now)

    def record_play(self, name: str, version: int, play: dict, performed: dict | None, now: float) -> None:
        h = self.get(name)
        recs = [{"type": "played", "v": version, **play}]
        if performed is not None:
            recs.append({"type": "performed", "v": version, **performed})
        self._append(name, recs, now)
        h.played.setdefault(version, []).append(dict(play))
        if performed is not None:
            h.performed.setdefault(version, []).append(dict(performed))

    def start_recording(self, kind: str, frame: str, names: list[str] | None, now: float,
                        name: str | None = None) -> Recording:
        name = check_name(name) if name is not None else self.new_name(now, "rec-")
        return Recording(self, name, kind, frame, names, now, self.fsync_s)

    # -- trash ------------------------------------------------------------------------------------------------
    def delete(self, name: str, now: float) -> str:
        h = self.get(name)
        folder = move_to_trash(self.trash_dir, [self.path(h.name)], now)
        del self.programs[h.name]
        return folder

    def trash(self) -> list[dict]:
        if not self.trash_dir.is_dir():
            return []
        return [{"folder": d.name, "names": sorted(p.name[:-len(SUFFIX)] for p in d.glob("*" + SUFFIX))}
                for d in sorted((d for d in self.trash_dir.iterdir() if d.is_dir()), key=lambda d: d.name,
                                reverse=True)]

    def restore(self, name: str, folder: str | None = None) -> History:
        check_name(name)
        if name in self.programs or self.path(name).exists():
            raise ProgramError(f"name: program {name!r} exists; delete it first")
        for entry in self.trash():
            if (folder is None or entry["folder"] == folder) and name in entry["names"]:
                src = self.trash_dir / entry["folder"] / (name + SUFFIX)
                os.replace(src, self.path(name))
                fsync_dir(self.dir)
                h = load_file(self.path(name), name)
                if not isinstance(h, History):
                    raise ProgramError(f"restore: {name} is unreadable ({'; '.join(h.problems)})")
                self.programs[name] = h
                return h
        raise ProgramError(f"name: {name!r} is not in the trash" + (f" folder {folder!r}" if folder else ""))

    # -- the movement library (library.py): one append-only file, the last record of a name wins --------------
    def save_movement(self, mv: Movement) -> None:
        path = self.dir / LIBRARY
        data = records.encode_record({"type": "movement", "name": mv.name, "points": mv.points.tolist(),
                                      "count": mv.count})
        with open(path, "ab") as f:
            if f.tell() == 0:
                f.write(LIB_MAGIC)
            f.write(data)
            f.flush()
            os.fsync(f.fileno())

    def load_library(self) -> tuple[list[Movement], LoadReport]:
        path = self.dir / LIBRARY
        report = LoadReport(name="library")
        if not path.is_file():
            return [], report
        recs, _ = records.read_records(path.read_bytes(), report, LIB_MAGIC, "library")
        out: dict[str, Movement] = {}
        for r in recs:
            try:
                pts = np.array(r["points"], dtype=np.float64).reshape(-1, 3)
                out[check_name(r["name"])] = Movement(r["name"], pts, int(r["count"]))
            except (KeyError, TypeError, ValueError) as exc:
                report.problems.append(f"movement dropped ({exc})")
        return list(out.values()), report

    # -- exchange ---------------------------------------------------------------------------------------------
    def export(self, name: str, fmt: str = "json") -> str:
        """The current version as JSON (the ``get`` format) or CSV (``program.to_csv``)."""
        prog = self.get(name).program
        if fmt == "csv":
            return to_csv(prog)
        if fmt != "json":
            raise ProgramError(f"format: expected json or csv, got {fmt!r}")
        return json.dumps(prog.as_dict())

    def import_(self, text: str, now: float, fmt: str = "json", name: str | None = None) -> History:
        """A program exported elsewhere, stored as a new program (a taken name gets ``-2``, ``-3``…)."""
        if fmt == "csv":
            prog = from_csv(text, name)
        elif fmt == "json":
            try:
                data = json.loads(text)
            except ValueError as exc:
                raise ProgramError(f"<json>: {exc}") from None
            prog = parse_program(data, name)
        else:
            raise ProgramError(f"format: expected json or csv, got {fmt!r}")
        base, k, nm = prog.name, 2, prog.name
        while nm in self.programs or self.path(nm).exists():
            nm, k = f"{base}-{k}"[:63], k + 1
        return self._append_version(nm, replace(prog, name=nm, created=prog.created or now), now)


def to_disk(p: Program) -> dict:
    """A version as stored: times and points as little-endian float64 bytes (exact, and read without parsing
    numbers one by one: 1 000 programs load in well under a second)."""
    d = p.as_dict()
    d["t"] = p.t.astype("<f8").tobytes()
    d["points"] = p.points.astype("<f8").tobytes()
    d["dim"] = int(p.points.shape[1])
    return d


def from_disk(d: dict) -> dict:
    if isinstance(d.get("t"), bytes):
        dim = int(d["dim"])
        d = {**d, "t": np.frombuffer(d["t"], "<f8").astype(np.float64),
             "points": np.frombuffer(d["points"], "<f8").astype(np.float64).reshape(-1, dim)}
    return d


def load_file(path: Path, name: str) -> History | LoadReport:
    """One program file: its history, or the report of why nothing could be loaded."""
    report = LoadReport(name=name)
    try:
        data = path.read_bytes()
    except OSError as exc:
        report.problems.append(f"unreadable: {exc}")
        return report
    recs, _ = records.read_records(data, report, MAGIC, "program")
    if not recs or recs[0].get("type") != "header":
        report.problems.append("no header record")
        return report
    h = History(name, float(recs[0].get("created", 0.0)), report=report)
    rec: dict | None = None        # the recording in progress at this point of the file
    samples: tuple[list[float], list[list[float]]] = ([], [])

    def close_recording(recovered: bool) -> None:
        nonlocal rec
        if rec is not None and samples[0] and recovered:
            most = max_points(len(samples[1][0]))   # what a version holds (files before the limit held more)
            prog = _recorded(name, rec["kind"], rec["frame"], rec.get("names"), float(rec.get("created", 0.0)),
                             samples[0][:most], samples[1][:most], recovered=True)
            v = max(h.versions, default=0) + 1
            h.versions[v], h.parents[v], h.current = prog, (h.current or None), v
            report.recovered = True
        rec = None
        samples[0].clear()
        samples[1].clear()

    for k, r in enumerate(recs[1:], start=1):
        typ = r["type"]
        try:
            if typ == "version":
                close_recording(False)
                prog = parse_program(from_disk(r["program"]), name)   # the file's name is the program's
                v = int(r["v"])
                h.versions[v], h.parents[v], h.current = prog, r.get("parent"), v
            elif typ == "cursor":
                if int(r["v"]) in h.versions:
                    h.current = int(r["v"])
            elif typ == "rec":
                close_recording(True)
                rec = r
            elif typ == "sample" and rec is not None:
                samples[0].append(float(r["t"]))
                samples[1].append([float(x) for x in r["p"]])
            elif typ == "played":
                h.played.setdefault(int(r["v"]), []).append({k2: v2 for k2, v2 in r.items() if k2 not in ("type", "v")})
            elif typ == "performed":
                h.performed.setdefault(int(r["v"]), []).append({k2: v2 for k2, v2 in r.items()
                                                                if k2 not in ("type", "v")})
        except (ProgramError, KeyError, TypeError, ValueError) as exc:
            report.problems.append(f"record {k} ({typ}): dropped ({exc})")
            report.dropped_records += 1
    close_recording(True)
    if not h.versions:
        report.problems.append("no version")
        return report
    report.versions = len(h.versions)
    return h
