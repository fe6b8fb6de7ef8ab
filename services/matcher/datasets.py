"""The dataset store: one append-only, crash-safe file per recording in a data directory (docs/DATASETS.md).

A file is ``MAGIC`` then records ``SYNC | length (u32 LE) | crc32 (u32 LE) | payload``, the payload one
MessagePack map with a ``type``: one ``header``, then one ``frame`` per tick, then a ``footer`` when committed.
While recording the file is ``<name>.sbd.partial``; ``commit()`` writes the footer, syncs and renames it to
``<name>.sbd``. A torn or corrupted record is detected by its length and CRC and dropped on load (and reported);
loading never raises for a damaged file, it returns what is intact. Reinforcement weights are kept beside, in
``<name>.weights``, replaced atomically (temp file, fsync, rename). ``reset`` and ``remove`` move files into
``trash/<stamp>/``; nothing is ever deleted.
"""
from __future__ import annotations

import math
import os
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import msgpack
import numpy as np

from common import records
from common.keys import ID_PATTERN
from common.records import MAX_RECORD, SYNC, fsync_dir, move_to_trash, stamp_name  # noqa: F401 (re-exported)

from .features import KINDS

MAGIC = b"SBDDSET1"              # file signature and format version 1
VERSION = 1
SUFFIX = ".sbd"
PARTIAL = ".sbd.partial"
WEIGHTS = ".weights"
TRASH = "trash"
EXPORT_FORMAT = "sbd-dataset"


class DatasetError(ValueError):
    """Bad dataset input or a store operation that cannot be done; the message names the field or dataset."""


@dataclass
class StoreConfig:
    # a recording is flushed and fsynced at least this often (by the caller's clock); our choice: a crash loses
    # at most the last second
    fsync_s: float = 1.0


@dataclass
class LoadReport:
    """What loading a file found: frames kept, damage dropped."""

    name: str
    path: str
    frames: int = 0
    complete: bool = False                                 # footer present (committed)
    dropped_records: int = 0                               # damaged or invalid spans skipped
    dropped_bytes: int = 0
    problems: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict:
        return {"name": self.name, "path": self.path, "frames": self.frames, "complete": self.complete,
                "dropped_records": self.dropped_records, "dropped_bytes": self.dropped_bytes,
                "problems": list(self.problems)}


@dataclass
class Dataset:
    """One recording in memory: per-frame times and raw states, sparse actions, weights."""

    name: str
    kind: str
    rate: float
    created: float
    t: np.ndarray                                           # (n,) s
    leader: np.ndarray                                      # (n, 3) poses or (n, Jl) joint positions
    follower: np.ndarray                                    # (n, 3) or (n, Jf)
    actions: dict[int, list[str]] = field(default_factory=dict)   # frame -> actions pressed at that tick
    leader_names: list[str] | None = None                   # joint names (joints datasets)
    follower_names: list[str] | None = None
    meta: dict = field(default_factory=dict)
    weights: np.ndarray | None = None                       # reinforcement weights (n,), None = all 1
    complete: bool = True
    report: LoadReport | None = None

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def seconds(self) -> float:
        return float(self.t[-1] - self.t[0]) if len(self) > 1 else 0.0


MIRROR_SUFFIX = "~mirrored"  # name of a recording's mirror image in the search (never stored); ours


def mirrored(ds: Dataset) -> Dataset:
    """The left-right mirror image of a planar recording: every pose ``(x, y, theta)`` becomes ``(x, -y, -theta)``,
    so each one's position and heading relative to the other change side and turns change direction. Named
    ``ds.name + MIRROR_SUFFIX``; actions and weights are the original's (copies)."""
    if ds.kind != "planar":
        raise DatasetError(f"dataset {ds.name}: only planar recordings can be mirrored, not {ds.kind!r}")
    flip = np.array([1.0, -1.0, -1.0])
    return Dataset(name=ds.name + MIRROR_SUFFIX, kind=ds.kind, rate=ds.rate, created=ds.created, t=ds.t.copy(),
                   leader=ds.leader * flip, follower=ds.follower * flip,
                   actions={k: list(v) for k, v in ds.actions.items()}, meta=dict(ds.meta),
                   weights=None if ds.weights is None else ds.weights.copy())


# -- records (the framing is common/records.py) ------------------------------------------------------------
def encode_record(payload: Mapping[str, Any]) -> bytes:
    try:
        return records.encode_record(payload)
    except records.RecordError as exc:
        raise DatasetError(str(exc)) from None


def read_records(data: bytes, report: LoadReport) -> tuple[list[dict], int]:
    """All intact records of a dataset file's bytes and the offset after the last intact one."""
    return records.read_records(data, report, MAGIC, "dataset")


# -- validation -------------------------------------------------------------------------------------------------
def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise DatasetError(f"{name}: expected a finite number, got {value!r}")
    return float(value)


def _vector(name: str, value: Any, size: int | None) -> list[float]:
    if not isinstance(value, (list, tuple)):
        raise DatasetError(f"{name}: expected an array of numbers, got {type(value).__name__}")
    out = [_finite(f"{name}[{k}]", v) for k, v in enumerate(value)]
    if size is not None and len(out) != size:
        raise DatasetError(f"{name}: expected {size} numbers, got {len(out)}")
    return out


def _names(name: str, value: Any) -> list[str]:
    if not isinstance(value, (list, tuple)) or any(not isinstance(v, str) for v in value):
        raise DatasetError(f"{name}: expected an array of strings")
    if len(set(value)) != len(value):
        raise DatasetError(f"{name}: duplicate name")
    return list(value)


def _actions(name: str, value: Any) -> list[str]:
    if value is None:
        return []
    if not isinstance(value, (list, tuple)) or any(not isinstance(v, str) or not v for v in value):
        raise DatasetError(f"{name}: expected an array of non-empty strings")
    return list(value)


def check_name(name: Any) -> str:
    if not isinstance(name, str) or not ID_PATTERN.fullmatch(name):
        raise DatasetError(f"name: {name!r} is not a dataset name ([a-z0-9][a-z0-9_-]{{0,62}})")
    return name


def state_vector(kind: str, name: str, state: Any, names: Sequence[str] | None) -> tuple[list[float], list[str] | None]:
    """A recorded state as a plain list (planar: x, y, theta; joints: positions in ``names`` order, the names
    taken from the state when ``names`` is None)."""
    if kind == "planar":
        if isinstance(state, np.ndarray):
            state = state.tolist()
        return _vector(name, list(state) if isinstance(state, tuple) else state, 3), None
    if not isinstance(state, Mapping) or "name" not in state or "position" not in state:
        raise DatasetError(f"{name}: expected {{name: [...], position: [...]}}")
    jn = _names(f"{name}.name", list(state["name"]))
    pos = _vector(f"{name}.position", list(np.asarray(state["position"], dtype=float).tolist())
                  if isinstance(state["position"], np.ndarray) else state["position"], len(jn))
    if names is None:
        return pos, jn
    if jn != list(names):
        where = {j: k for k, j in enumerate(jn)}
        missing = [j for j in names if j not in where]
        if missing or len(jn) != len(names):
            raise DatasetError(f"{name}.name: joints {jn} differ from the dataset's {list(names)}")
        pos = [pos[where[j]] for j in names]
    return pos, list(names)


# -- writing ----------------------------------------------------------------------------------------------------
class DatasetWriter:
    """Appends one recording to ``<name>.sbd.partial``; ``commit()`` completes it."""

    def __init__(self, directory: Path, name: str, kind: str, rate: float, created: float,
                 meta: Mapping[str, Any] | None = None, fsync_s: float = 1.0) -> None:
        if kind not in KINDS:
            raise DatasetError(f"features: unknown kind {kind!r}")
        self.directory = directory
        self.name = check_name(name)
        self.kind = kind
        self.rate = _finite("rate", rate)
        self.created = _finite("created", created)
        self.meta = dict(meta or {})
        self.fsync_s = fsync_s
        self.path = directory / (name + PARTIAL)
        self.final_path = directory / (name + SUFFIX)
        self.frames = 0
        self.leader_names: list[str] | None = None
        self.follower_names: list[str] | None = None
        self._last_sync: float | None = None
        self._file = open(self.path, "xb")
        self._file.write(MAGIC)
        self.closed = False

    def append(self, t: float, leader: Any, follower: Any, actions: Iterable[str] = ()) -> None:
        """One frame (validated); the header goes first, with the joint names of the first frame."""
        if self.closed:
            raise DatasetError(f"dataset {self.name}: already committed")
        t = _finite("t", t)
        lv, ln = state_vector(self.kind, "leader", leader, self.leader_names)
        fv, fn = state_vector(self.kind, "follower", follower, self.follower_names)
        acts = _actions("actions", list(actions))
        if self.frames == 0:
            self.leader_names, self.follower_names = ln, fn
            self._file.write(encode_record({
                "type": "header", "version": VERSION, "name": self.name, "features": self.kind,
                "rate": self.rate, "created": self.created, "leader_names": ln, "follower_names": fn,
                "meta": self.meta}))
            if self._last_sync is None:
                self._last_sync = t
        self._file.write(encode_record({"type": "frame", "t": t, "leader": lv, "follower": fv,
                                        "actions": acts}))
        self.frames += 1

    def flush(self) -> None:
        """Flush to the OS and fsync now."""
        if self.closed:
            return
        self._file.flush()
        os.fsync(self._file.fileno())

    def maybe_flush(self, now: float) -> bool:
        """Flush and fsync when ``fsync_s`` passed since the last time (by the caller's clock)."""
        if self._last_sync is None:
            self._last_sync = now
        if now - self._last_sync >= self.fsync_s or now < self._last_sync:
            self.flush()
            self._last_sync = now
            return True
        return False

    def commit(self, now: float) -> str | None:
        """Footer, fsync, rename to ``<name>.sbd``. Returns the name, or None for a recording without a single
        frame (its empty file is removed: there is nothing in it)."""
        if self.closed:
            return self.name if self.final_path.exists() else None
        if self.frames == 0:
            self._file.close()
            self.closed = True
            self.path.unlink(missing_ok=True)
            return None
        self._file.write(encode_record({"type": "footer", "frames": self.frames, "committed": float(now)}))
        self.flush()
        self._file.close()
        self.closed = True
        os.replace(self.path, self.final_path)
        fsync_dir(self.directory)
        return self.name

    def close(self) -> None:
        """Flush and close without committing (the file stays ``.partial``, recoverable)."""
        if not self.closed:
            self.flush()
            self._file.close()
            self.closed = True


# -- parsing ----------------------------------------------------------------------------------------------------
def _dataset_from_records(name: str, records: list[dict], report: LoadReport) -> Dataset | None:
    if not records or records[0].get("type") != "header":
        report.problems.append("no header record")
        return None
    head = records[0]
    try:
        kind = head.get("features")
        if kind not in KINDS:
            raise DatasetError(f"header.features: unknown {kind!r}")
        rate = _finite("header.rate", head.get("rate"))
        created = _finite("header.created", head.get("created"))
        ln = _names("header.leader_names", head["leader_names"]) if head.get("leader_names") is not None else None
        fn = _names("header.follower_names", head["follower_names"]) \
            if head.get("follower_names") is not None else None
        if kind == "joints" and (ln is None or fn is None):
            raise DatasetError("header: joints dataset without joint names")
    except (DatasetError, KeyError) as exc:
        report.problems.append(f"bad header: {exc}")
        return None
    ls = 3 if kind == "planar" else len(ln or ())
    fs = 3 if kind == "planar" else len(fn or ())
    t, lead, fol, actions = [], [], [], {}
    complete = False
    for k, rec in enumerate(records[1:], start=1):
        typ = rec["type"]
        if typ == "frame":
            if complete:
                report.problems.append(f"record {k}: frame after the footer ignored")
                report.dropped_records += 1
                continue
            try:
                tk = _finite("t", rec.get("t"))
                lv = _vector("leader", rec.get("leader"), ls)
                fv = _vector("follower", rec.get("follower"), fs)
                acts = _actions("actions", rec.get("actions"))
            except DatasetError as exc:
                report.problems.append(f"record {k}: invalid frame dropped ({exc})")
                report.dropped_records += 1
                continue
            if acts:
                actions[len(t)] = acts
            t.append(tk)
            lead.append(lv)
            fol.append(fv)
        elif typ == "footer":
            complete = True
        else:
            report.problems.append(f"record {k}: unknown type {typ!r} ignored")
    report.frames = len(t)
    report.complete = complete
    return Dataset(name=name, kind=kind, rate=rate, created=created, t=np.array(t, dtype=np.float64),
                   leader=np.array(lead, dtype=np.float64).reshape(len(t), ls),
                   follower=np.array(fol, dtype=np.float64).reshape(len(t), fs), actions=actions,
                   leader_names=ln, follower_names=fn, meta=dict(head.get("meta") or {}), complete=complete,
                   report=report)


# -- the store --------------------------------------------------------------------------------------------------
class DatasetStore:
    """The datasets of one matcher in ``data_dir``; trash in ``data_dir/trash/<stamp>/``."""

    def __init__(self, data_dir: str | os.PathLike, config: StoreConfig | None = None) -> None:
        self.config = config or StoreConfig()
        self.dir = Path(data_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.trash_dir = self.dir / TRASH

    # -- names ------------------------------------------------------------------------------------------------
    def _taken(self, name: str) -> bool:
        return any((self.dir / (name + s)).exists() for s in (SUFFIX, PARTIAL, WEIGHTS))

    def new_name(self, now: float) -> str:
        """A fresh dataset name from the time: ``YYYYmmdd-HHMMSS-mmm`` (+ ``-2``, ``-3``... when taken)."""
        base = stamp_name(now)
        name, k = base, 2
        while self._taken(name):
            name, k = f"{base}-{k}", k + 1
        return name

    def list(self) -> list[str]:
        """Names of the committed datasets, oldest first (names sort by time)."""
        return sorted(p.name[:-len(SUFFIX)] for p in self.dir.glob("*" + SUFFIX) if p.is_file())

    def partials(self) -> list[str]:
        """Recordings that were never committed (a crash or a running recording)."""
        return sorted(p.name[:-len(PARTIAL)] for p in self.dir.glob("*" + PARTIAL) if p.is_file())

    # -- recording --------------------------------------------------------------------------------------------
    def create(self, now: float, kind: str, rate: float, meta: Mapping[str, Any] | None = None,
               name: str | None = None) -> DatasetWriter:
        """A writer for a new recording."""
        name = check_name(name) if name is not None else self.new_name(now)
        if self._taken(name):
            raise DatasetError(f"name: dataset {name!r} exists")
        return DatasetWriter(self.dir, name, kind, rate, now, meta, self.config.fsync_s)

    # -- loading ----------------------------------------------------------------------------------------------
    def _path(self, name: str) -> Path:
        check_name(name)
        for suffix in (SUFFIX, PARTIAL):
            p = self.dir / (name + suffix)
            if p.is_file():
                return p
        raise DatasetError(f"dataset: unknown {name!r}")

    def load(self, name: str) -> Dataset:
        """A dataset with its weights; a damaged file loads what is intact (see ``Dataset.report``). Raises
        ``DatasetError`` only for an unknown name or a file without a readable header."""
        path = self._path(name)
        report = LoadReport(name=name, path=str(path))
        records, _ = read_records(path.read_bytes(), report)
        ds = _dataset_from_records(name, records, report)
        if ds is None:
            raise DatasetError(f"dataset {name}: unreadable ({'; '.join(report.problems)})")
        ds.weights = self.load_weights(name, len(ds), report)
        return ds

    def load_all(self) -> tuple[list[Dataset], list[LoadReport]]:
        """Every committed dataset (unreadable ones are reported and skipped)."""
        out, reports = [], []
        for name in self.list():
            try:
                ds = self.load(name)
            except DatasetError as exc:
                reports.append(LoadReport(name=name, path=str(self.dir / (name + SUFFIX)), problems=[str(exc)]))
                continue
            out.append(ds)
            reports.append(ds.report)
        return out, reports

    def recover(self, now: float, exclude: Iterable[str] = ()) -> list[LoadReport]:
        """Commit what a crash left: each ``.partial`` file (but those named in ``exclude``: recordings in
        progress) is cut after its last intact record, given a footer and renamed; one without a single frame
        is moved to the trash. Call at start-up."""
        reports = []
        skip = set(exclude)
        for name in self.partials():
            if name in skip:
                continue
            path = self.dir / (name + PARTIAL)
            report = LoadReport(name=name, path=str(path))
            data = path.read_bytes()
            records, good_end = read_records(data, report)
            ds = _dataset_from_records(name, records, report)
            if ds is None or len(ds) == 0:
                report.problems.append("nothing to recover; moved to the trash")
                self._move_to_trash([path], now)
                reports.append(report)
                continue
            with open(path, "r+b") as f:
                f.truncate(good_end)
                f.seek(good_end)
                if not ds.complete:
                    f.write(encode_record({"type": "footer", "frames": len(ds), "committed": float(now),
                                           "recovered": True}))
                f.flush()
                os.fsync(f.fileno())
            os.replace(path, self.dir / (name + SUFFIX))
            fsync_dir(self.dir)
            report.complete = True
            reports.append(report)
        return reports

    # -- weights ----------------------------------------------------------------------------------------------
    def save_weights(self, name: str, weights: np.ndarray) -> None:
        """Replace ``<name>.weights`` atomically."""
        check_name(name)
        w = np.asarray(weights, dtype="<f8").reshape(-1)
        if not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise DatasetError(f"weights of {name}: must be finite and > 0")
        body = msgpack.packb({"format": "sbd-weights", "version": VERSION, "name": name, "n": int(w.shape[0]),
                              "weights": w.tobytes(), "crc": zlib.crc32(w.tobytes())}, use_bin_type=True)
        final = self.dir / (name + WEIGHTS)
        tmp = self.dir / f".{name}{WEIGHTS}.tmp"
        with open(tmp, "wb") as f:
            f.write(body)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, final)
        fsync_dir(self.dir)

    def load_weights(self, name: str, n: int, report: LoadReport | None = None) -> np.ndarray | None:
        """The saved weights of ``name`` when they fit ``n`` frames, else None (a problem is reported)."""
        path = self.dir / (name + WEIGHTS)
        if not path.is_file():
            return None
        try:
            rec = msgpack.unpackb(path.read_bytes(), raw=False)
            raw = rec["weights"]
            w = np.frombuffer(raw, dtype="<f8").astype(np.float64)
            if zlib.crc32(raw) != rec.get("crc") or w.shape[0] != rec.get("n"):
                raise ValueError("checksum or length mismatch")
        except Exception as exc:  # a damaged weights file must not stop the load
            if report is not None:
                report.problems.append(f"weights unreadable ({type(exc).__name__}: {exc}); using 1")
            return None
        if w.shape[0] != n or not np.all(np.isfinite(w)) or np.any(w <= 0):
            if report is not None:
                report.problems.append(f"weights for {w.shape[0]} frames do not fit {n}; using 1")
            return None
        return w

    # -- trash ------------------------------------------------------------------------------------------------
    def _move_to_trash(self, paths: Sequence[Path], now: float) -> str:
        return move_to_trash(self.trash_dir, paths, now)

    def _files_of(self, name: str) -> list[Path]:
        return [p for p in (self.dir / (name + s) for s in (SUFFIX, PARTIAL, WEIGHTS)) if p.is_file()]

    def reset(self, now: float) -> str | None:
        """Move every dataset (and weights, and unfinished recordings) into a new trash folder; returns its
        name (None when there was nothing)."""
        paths = [p for p in self.dir.iterdir() if p.is_file() and
                 (p.name.endswith(SUFFIX) or p.name.endswith(PARTIAL) or p.name.endswith(WEIGHTS))]
        return self._move_to_trash(paths, now) if paths else None

    def remove(self, name: str, now: float) -> str:
        """Move one dataset into a new trash folder; returns the folder."""
        check_name(name)
        paths = self._files_of(name)
        if not any(p.name.endswith((SUFFIX, PARTIAL)) for p in paths):
            raise DatasetError(f"dataset: unknown {name!r}")
        return self._move_to_trash(paths, now)

    def trash(self) -> list[dict]:
        """Trash folders, newest first: ``[{folder, names}]``."""
        if not self.trash_dir.is_dir():
            return []
        out = []
        for d in sorted((p for p in self.trash_dir.iterdir() if p.is_dir()), key=lambda p: p.name, reverse=True):
            names = sorted({p.name[:-len(SUFFIX)] if p.name.endswith(SUFFIX) else p.name[:-len(PARTIAL)]
                            for p in d.iterdir() if p.name.endswith((SUFFIX, PARTIAL))})
            out.append({"folder": d.name, "names": names})
        return out

    def restore(self, name: str, folder: str | None = None) -> str:
        """Bring ``name`` back from the trash (the newest folder holding it, or ``folder``)."""
        check_name(name)
        if self._taken(name):
            raise DatasetError(f"name: dataset {name!r} exists; remove it first")
        for entry in self.trash():
            if folder is not None and entry["folder"] != folder:
                continue
            if name in entry["names"]:
                src = self.trash_dir / entry["folder"]
                for suffix in (SUFFIX, PARTIAL, WEIGHTS):
                    p = src / (name + suffix)
                    if p.is_file():
                        os.replace(p, self.dir / p.name)
                fsync_dir(self.dir)
                return name
        raise DatasetError(f"dataset: {name!r} is not in the trash" + (f" folder {folder!r}" if folder else ""))

    # -- exchange ---------------------------------------------------------------------------------------------
    def export(self, name: str) -> dict:
        """One MessagePack-able map holding the dataset (see docs/DATASETS.md)."""
        return export_dataset(self.load(name))

    def import_(self, data: Mapping[str, Any], now: float) -> str:
        """Validate an exported map and store it under a new name; returns the name."""
        ds = parse_export(data)
        writer = self.create(now, ds.kind, ds.rate, {**ds.meta, "imported_from": ds.name,
                                                     "imported_created": ds.created})
        try:
            for k in range(len(ds)):
                lead: Any = ds.leader[k].tolist()
                fol: Any = ds.follower[k].tolist()
                if ds.kind == "joints":
                    lead = {"name": ds.leader_names, "position": lead}
                    fol = {"name": ds.follower_names, "position": fol}
                writer.append(float(ds.t[k]), lead, fol, ds.actions.get(k, ()))
            name = writer.commit(now)
        except BaseException:
            writer.close()
            raise
        if name is None:
            raise DatasetError("frames: an imported dataset needs at least one frame")
        if ds.weights is not None:
            self.save_weights(name, ds.weights)
        return name

    def save(self, ds: Dataset, now: float) -> str:
        """Store an in-memory dataset under a new name (through the export format)."""
        return self.import_(export_dataset(ds), now)


def export_dataset(ds: Dataset) -> dict:
    """A ``Dataset`` as one MessagePack-able map."""
    return {
        "format": EXPORT_FORMAT, "version": VERSION, "name": ds.name, "features": ds.kind, "rate": ds.rate,
        "created": ds.created, "leader_names": ds.leader_names, "follower_names": ds.follower_names,
        "meta": dict(ds.meta),
        "frames": {"t": ds.t.tolist(), "leader": ds.leader.tolist(), "follower": ds.follower.tolist(),
                   "actions": [[int(k), list(v)] for k, v in sorted(ds.actions.items())]},
        "weights": ds.weights.tolist() if ds.weights is not None else None,
    }


def parse_export(data: Any) -> Dataset:
    """Validate an exported map (``DatasetError`` names the field at fault)."""
    if not isinstance(data, Mapping):
        raise DatasetError(f"<export>: expected a map, got {type(data).__name__}")
    if data.get("format") != EXPORT_FORMAT:
        raise DatasetError(f"format: expected {EXPORT_FORMAT!r}, got {data.get('format')!r}")
    if data.get("version") != VERSION:
        raise DatasetError(f"version: unsupported {data.get('version')!r}")
    kind = data.get("features")
    if kind not in KINDS:
        raise DatasetError(f"features: unknown {kind!r}")
    rate = _finite("rate", data.get("rate"))
    if rate <= 0:
        raise DatasetError("rate: must be > 0")
    created = _finite("created", data.get("created"))
    name = data.get("name") if isinstance(data.get("name"), str) else "imported"
    ln = fn = None
    if kind == "joints":
        ln = _names("leader_names", data.get("leader_names"))
        fn = _names("follower_names", data.get("follower_names"))
    meta = data.get("meta") or {}
    if not isinstance(meta, Mapping):
        raise DatasetError("meta: expected a map")
    frames = data.get("frames")
    if not isinstance(frames, Mapping):
        raise DatasetError("frames: expected a map")
    t = _vector("frames.t", frames.get("t"), None)
    n = len(t)
    if n == 0:
        raise DatasetError("frames.t: no frames")
    ls = 3 if kind == "planar" else len(ln or ())
    fs = 3 if kind == "planar" else len(fn or ())
    cols = {}
    for key, size in (("leader", ls), ("follower", fs)):
        rows = frames.get(key)
        if not isinstance(rows, (list, tuple)) or len(rows) != n:
            raise DatasetError(f"frames.{key}: expected {n} rows")
        cols[key] = np.array([_vector(f"frames.{key}[{k}]", r, size) for k, r in enumerate(rows)],
                             dtype=np.float64).reshape(n, size)
    actions: dict[int, list[str]] = {}
    raw_actions = frames.get("actions") or []
    if not isinstance(raw_actions, (list, tuple)):
        raise DatasetError("frames.actions: expected an array of [frame, [action...]]")
    for k, item in enumerate(raw_actions):
        if not isinstance(item, (list, tuple)) or len(item) != 2 or isinstance(item[0], bool) \
                or not isinstance(item[0], int) or not 0 <= item[0] < n:
            raise DatasetError(f"frames.actions[{k}]: expected [frame in 0..{n - 1}, [action...]]")
        acts = _actions(f"frames.actions[{k}][1]", item[1])
        if acts:
            actions.setdefault(int(item[0]), []).extend(acts)
    weights = data.get("weights")
    w = None
    if weights is not None:
        w = np.array(_vector("weights", weights, n), dtype=np.float64)
        if np.any(w <= 0):
            raise DatasetError("weights: must be > 0")
    return Dataset(name=name, kind=kind, rate=rate, created=created, t=np.array(t, dtype=np.float64),
                   leader=cols["leader"], follower=cols["follower"], actions=actions, leader_names=ln,
                   follower_names=fn, meta=dict(meta), weights=w)
