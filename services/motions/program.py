"""Motion programs: the trajectory format, its validation, the edits and keyframe interpolation — pure
(docs/MOTIONS.md §1, §3).

A program is ``{name, kind: effector|joints|keyframes, frame, t, names?, points, created, edits}``: times in s,
strictly increasing from 0; ``points`` one row per time (``effector``: x, y, z in the robot's base frame, m;
``joints`` and ``keyframes``: positions in ``names`` order, rad). ``edits`` lists what made this version from
the recorded one. Every edit returns a new ``Program``; the input is never changed.
"""
from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from common.keys import ID_PATTERN
from common.smoothing import smoothing_spline

KINDS = ("effector", "joints", "keyframes")
MAX_POINTS = 20_000            # a version is one record (≤ 1 MiB, common/records.py): 20 000 × 3 floats fit; ours
MAX_VALUES = 120_000           # times and positions of one version, 8 bytes each: within that record; ours
STEP_M = 0.05                  # translate step (PRESS: 5 cm)
SCALE_UP, SCALE_DOWN = 1.1, 0.9  # bigger / smaller about the centroid (PRESS)
TURN_DEG = 45.0                # roll / pitch / yaw about the centroid's axes (PRESS)
FASTER, SLOWER = 0.8, 1.25     # faster / slower: the duration's factor (PRESS's vocabulary, docs/WIRE.md §10)
RESAMPLE_HZ = 50.0             # resample's default rate; ours
DIRECTIONS = {"forward": (1, 0, 0), "back": (-1, 0, 0), "left": (0, 1, 0), "right": (0, -1, 0),
              "up": (0, 0, 1), "down": (0, 0, -1)}   # REP-103 base frame
AXES = {"roll": 0, "pitch": 1, "yaw": 2}
EDITS = (*DIRECTIONS, "translate", "bigger", "smaller", "scale", *AXES, "faster", "slower", "time_scale",
         "smooth", "resample", "set_keyframe")
SPATIAL = (*DIRECTIONS, "translate", "bigger", "smaller", "scale", *AXES)


def max_points(dim: int) -> int:
    """The most points a version of ``dim`` values per point holds (a humanoid's 20 joints: 5 714)."""
    return min(MAX_POINTS, MAX_VALUES // (dim + 1))


class ProgramError(ValueError):
    """A malformed program or edit; the message names the field at fault."""


@dataclass(frozen=True)
class Program:
    name: str
    kind: str
    frame: str
    t: np.ndarray                      # (n,) s, strictly increasing from 0
    points: np.ndarray                 # (n, d)
    names: tuple[str, ...] | None = None
    created: float = 0.0
    edits: tuple[dict, ...] = field(default_factory=tuple)

    def __len__(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        return float(self.t[-1]) if len(self) else 0.0

    def centroid(self) -> np.ndarray:
        return self.points.mean(axis=0)

    def as_dict(self) -> dict:
        out = {"name": self.name, "kind": self.kind, "frame": self.frame, "t": self.t.tolist(),
               "points": self.points.tolist(), "created": self.created, "edits": [dict(e) for e in self.edits]}
        if self.names is not None:
            out["names"] = list(self.names)
        return out

    def same(self, other: "Program") -> bool:
        """Bit-exact equality (undo restores exactly)."""
        return (self.as_dict() == other.as_dict() and self.t.tobytes() == other.t.tobytes()
                and self.points.tobytes() == other.points.tobytes())


# -- validation -------------------------------------------------------------------------------------------------
def _finite(name: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ProgramError(f"{name}: expected a finite number, got {value!r}")
    return float(value)


def _numbers(name: str, raw: Sequence[Any]) -> np.ndarray:
    """A finite float array; the slow path (per item) only to name the item at fault."""
    try:
        a = np.array(raw, dtype=np.float64)
        if a.ndim == 1 and np.all(np.isfinite(a)) and not any(isinstance(v, (bool, str)) for v in raw[:1]):
            return a
    except (TypeError, ValueError):
        pass
    return np.array([_finite(f"{name}[{k}]", v) for k, v in enumerate(raw)], dtype=np.float64)


def _rows(name: str, raw: Sequence[Any], dim: int) -> np.ndarray:
    try:
        a = np.array(raw, dtype=np.float64)
        if a.shape == (len(raw), dim) and np.all(np.isfinite(a)):
            return a
    except (TypeError, ValueError):
        pass
    rows = []
    for k, row in enumerate(raw):
        if not isinstance(row, (list, tuple)) or len(row) != dim:
            raise ProgramError(f"{name}[{k}]: expected {dim} numbers")
        rows.append([_finite(f"{name}[{k}][{j}]", v) for j, v in enumerate(row)])
    return np.array(rows, dtype=np.float64).reshape(len(raw), dim)


def check_name(name: Any, what: str = "name") -> str:
    if not isinstance(name, str) or not ID_PATTERN.fullmatch(name):
        raise ProgramError(f"{what}: {name!r} is not a program name ([a-z0-9][a-z0-9_-]{{0,62}})")
    return name


def check_times(t: np.ndarray, what: str = "t") -> None:
    if t.shape[0] == 0:
        raise ProgramError(f"{what}: a program needs at least one point")
    if t[0] != 0.0:
        raise ProgramError(f"{what}[0]: must be 0, got {t[0]!r}")
    bad = np.nonzero(np.diff(t) <= 0)[0]
    if bad.size:
        k = int(bad[0]) + 1
        raise ProgramError(f"{what}[{k}]: times must increase strictly ({t[k - 1]!r} then {t[k]!r})")


def parse_program(data: Any, name: str | None = None) -> Program:
    """Validate a program map (``get``/``put``/export format); ``name`` overrides the map's."""
    if not isinstance(data, Mapping):
        raise ProgramError(f"<program>: expected a map, got {type(data).__name__}")
    nm = check_name(name if name is not None else data.get("name"))
    kind = data.get("kind")
    if kind not in KINDS:
        raise ProgramError(f"kind: expected one of {', '.join(KINDS)}, got {kind!r}")
    frame = data.get("frame", "base")
    if not isinstance(frame, str) or not frame:
        raise ProgramError(f"frame: expected a non-empty string, got {frame!r}")
    names = data.get("names")
    if kind == "effector":
        if names is not None:
            raise ProgramError("names: an effector program has no joint names")
        dim = 3
    else:
        if not isinstance(names, (list, tuple)) or not names or any(not isinstance(n, str) or not n for n in names):
            raise ProgramError(f"names: a {kind} program needs a non-empty array of joint names")
        if len(set(names)) != len(names):
            raise ProgramError("names: duplicate joint name")
        names = tuple(names)
        dim = len(names)
    raw_t = data.get("t")
    if not isinstance(raw_t, (list, tuple, np.ndarray)):
        raise ProgramError(f"t: expected an array of numbers, got {type(raw_t).__name__}")
    if len(raw_t) > max_points(dim):
        raise ProgramError(f"t: {len(raw_t)} points is over the limit of {max_points(dim)} for {dim} values a point")
    t = _numbers("t", raw_t)
    check_times(t)
    raw_p = data.get("points")
    if not isinstance(raw_p, (list, tuple, np.ndarray)) or len(raw_p) != len(t):
        raise ProgramError(f"points: expected {len(t)} rows (one per time)")
    pts = _rows("points", raw_p, dim)
    created = _finite("created", data.get("created", 0.0))
    edits = data.get("edits") or []
    if not isinstance(edits, (list, tuple)) or any(not isinstance(e, Mapping) for e in edits):
        raise ProgramError("edits: expected an array of maps")
    return Program(nm, kind, frame, t, pts, names, created,
                   tuple(dict(e) for e in edits))


# -- CSV --------------------------------------------------------------------------------------------------------
def to_csv(p: Program) -> str:
    """One row per point: ``t`` then the columns (x, y, z or the joint names); the first line names kind and
    frame (``# sbd-motion kind=… frame=… name=…``). Numbers are ``repr`` (round trip exact)."""
    out = io.StringIO()
    out.write(f"# sbd-motion kind={p.kind} frame={p.frame} name={p.name} created={p.created!r}\n")
    w = csv.writer(out, lineterminator="\n")
    w.writerow(["t", *(("x", "y", "z") if p.kind == "effector" else p.names)])
    for tk, row in zip(p.t.tolist(), p.points.tolist()):
        w.writerow([repr(tk), *map(repr, row)])
    return out.getvalue()


def from_csv(text: str, name: str | None = None) -> Program:
    """The inverse of ``to_csv`` (the comment line may be missing: then kind is told by the header)."""
    lines = text.splitlines()
    meta: dict[str, str] = {}
    if lines and lines[0].startswith("#"):
        meta = dict(item.split("=", 1) for item in lines[0][1:].split() if "=" in item)
        lines = lines[1:]
    rows = list(csv.reader(lines))
    if not rows or not rows[0] or rows[0][0] != "t":
        raise ProgramError("csv header: expected the first column to be 't'")
    cols = rows[0][1:]
    kind = meta.get("kind") or ("effector" if cols == ["x", "y", "z"] else "joints")
    try:
        t = [float(r[0]) for r in rows[1:]]
        pts = [[float(v) for v in r[1:]] for r in rows[1:]]
    except (ValueError, IndexError) as exc:
        raise ProgramError(f"csv rows: {exc}") from None
    data = {"name": name or meta.get("name") or "imported", "kind": kind, "frame": meta.get("frame", "base"), "t": t,
            "points": pts, "created": float(meta.get("created", 0.0))}
    if kind != "effector":
        data["names"] = cols
    return parse_program(data)


# -- interpolation ----------------------------------------------------------------------------------------------
def min_jerk(s: np.ndarray) -> np.ndarray:
    """The 0..1 ease of a servo board's move between two keys: zero velocity and acceleration at both ends."""
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


def sample(p: Program, times: np.ndarray | float) -> np.ndarray:
    """Points at ``times`` (clamped to the program): keyframes eased key to key (``min_jerk``), trajectories
    linearly between their samples."""
    q = np.clip(np.atleast_1d(np.asarray(times, dtype=np.float64)), 0.0, p.duration)
    if len(p) == 1:
        return np.repeat(p.points, q.shape[0], axis=0)
    k = np.clip(np.searchsorted(p.t, q, side="right") - 1, 0, len(p) - 2)
    s = (q - p.t[k]) / (p.t[k + 1] - p.t[k])
    if p.kind == "keyframes":
        s = min_jerk(s)
    return p.points[k] + s[:, None] * (p.points[k + 1] - p.points[k])


# -- edits ------------------------------------------------------------------------------------------------------
def _arg_number(args: Any, default: float, what: str) -> float:
    """An edit's optional number: a number, a one-item list (``ui/command`` args are strings), or None."""
    if args is None or args == [] or args == ():
        return default
    if isinstance(args, (list, tuple)):
        args = args[0]
    if isinstance(args, str):
        try:
            args = float(args)
        except ValueError:
            raise ProgramError(f"args: {what} expects a number, got {args!r}") from None
    return _finite("args", args)


def rotation(axis: int, angle: float) -> np.ndarray:
    """Right-handed rotation about x (0), y (1) or z (2) by ``angle`` rad."""
    c, s = math.cos(angle), math.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


def _about_centroid(p: Program, m: np.ndarray) -> np.ndarray:
    c = p.centroid()
    out = (p.points - c) @ m.T
    # shift so that the centroid is kept to the last bit the mean of the result allows
    return out + (c - out.mean(axis=0))


def _smooth(p: Program) -> np.ndarray:
    if len(p) < 5:
        raise ProgramError(f"edit: smooth needs at least 5 points, the program has {len(p)}")
    # per axis, over time: cross-validation's strength, held to the noise the path itself shows
    return smoothing_spline(p.t, p.points)


def _set_keyframe(p: Program, args: Any) -> Program:
    if not isinstance(args, Mapping):
        raise ProgramError("args: set_keyframe expects {t, position[, name]}")
    tk = _finite("args.t", args.get("t"))
    if tk < 0:
        raise ProgramError("args.t: must be >= 0")
    pos = args.get("position")
    if not isinstance(pos, (list, tuple)):
        raise ProgramError("args.position: expected an array of numbers")
    pos = [_finite(f"args.position[{k}]", v) for k, v in enumerate(pos)]
    if p.kind == "effector":
        names, dim = ("x", "y", "z"), 3
    else:
        names, dim = p.names, len(p.names)
    given = args.get("name")
    if given is None:
        if len(pos) != dim:
            raise ProgramError(f"args.position: expected {dim} numbers")
        row = np.array(pos)
    else:
        if not isinstance(given, (list, tuple)) or len(given) != len(pos):
            raise ProgramError("args.name: expected one name per position")
        unknown = [n for n in given if n not in names]
        if unknown:
            raise ProgramError(f"args.name: {unknown} not in the program's names {list(names)}")
        row = sample(p, tk)[0]  # joints not named keep their posture at that time
        for n, v in zip(given, pos):
            row[list(names).index(n)] = v
    hit = np.nonzero(np.abs(p.t - tk) < 1e-9)[0]
    t, pts = p.t.copy(), p.points.copy()
    if hit.size:
        pts[hit[0]] = row
    else:
        k = int(np.searchsorted(t, tk))
        t, pts = np.insert(t, k, tk), np.insert(pts, k, row, axis=0)
    return replace(p, t=t, points=pts, kind="keyframes" if p.kind == "joints" else p.kind)


def apply_edit(p: Program, edit: str, args: Any = None) -> Program:
    """A new version of ``p`` with ``edit`` applied (docs/MOTIONS.md §3); ``ProgramError`` names a bad edit or
    argument, and ``p`` is never changed."""
    if edit not in EDITS:
        raise ProgramError(f"edit: unknown {edit!r} (one of {', '.join(EDITS)})")
    if edit in SPATIAL and p.kind != "effector":
        raise ProgramError(f"edit: {edit} moves points in space; a {p.kind} program has joint positions")
    if edit in DIRECTIONS:
        step = _arg_number(args, STEP_M, edit)
        out = replace(p, points=p.points + step * np.array(DIRECTIONS[edit], dtype=np.float64))
    elif edit == "translate":
        if not isinstance(args, (list, tuple)) or len(args) != 3:
            raise ProgramError("args: translate expects [dx, dy, dz]")
        d = np.array([_finite(f"args[{k}]", float(v) if isinstance(v, str) else v) for k, v in enumerate(args)])
        out = replace(p, points=p.points + d)
    elif edit in ("bigger", "smaller", "scale"):
        f = _arg_number(args, {"bigger": SCALE_UP, "smaller": SCALE_DOWN}.get(edit, 1.0), edit)
        if f <= 0:
            raise ProgramError("args: a scale factor must be > 0")
        out = replace(p, points=_about_centroid(p, np.eye(3) * f))
    elif edit in AXES:
        deg = _arg_number(args, TURN_DEG, edit)
        out = replace(p, points=_about_centroid(p, rotation(AXES[edit], math.radians(deg))))
    elif edit in ("faster", "slower", "time_scale"):
        f = _arg_number(args, {"faster": FASTER, "slower": SLOWER}.get(edit, 1.0), edit)
        if f <= 0:
            raise ProgramError("args: a duration factor must be > 0")
        out = replace(p, t=p.t * f)
    elif edit == "smooth":
        out = replace(p, points=_smooth(p))
    elif edit == "resample":
        hz = _arg_number(args, RESAMPLE_HZ, edit)
        if hz <= 0:
            raise ProgramError("args: a resample rate must be > 0 Hz")
        n = int(math.floor(p.duration * hz + 1e-9)) + 1
        if n > max_points(p.points.shape[1]):
            raise ProgramError(f"args: {n} points at {hz} Hz is over the limit of {max_points(p.points.shape[1])}")
        t = np.arange(n) / hz
        if p.duration - t[-1] > 1e-9:
            t = np.append(t, p.duration)   # the end is kept
        out = replace(p, t=t, points=sample(p, t), kind="joints" if p.kind == "keyframes" else p.kind)
    else:
        out = _set_keyframe(p, args)
    check_times(out.t)
    if len(out) > max_points(out.points.shape[1]):
        raise ProgramError(f"edit: {edit} would make {len(out)} points, over the limit of "
                           f"{max_points(out.points.shape[1])}")
    step = {"edit": edit}
    if args is not None:
        step["args"] = args if not isinstance(args, tuple) else list(args)
    return replace(out, edits=(*p.edits, step))
