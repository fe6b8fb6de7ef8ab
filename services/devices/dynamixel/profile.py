"""Joint profiles of a Dynamixel chain: which servo is which joint, and how its ticks map to the joint's radians.

A profile is a TOML file (``sbd calibrate dynamixel`` writes one; ``profiles/spine_ax12.toml`` ships)::

    model = "AX-12A"          # optional: servo model (control_tables.MODELS); default: the protocol's default
    body = "spine"            # optional: the body (bodies/<name>.toml) whose joints these servos drive; a
                              # joint without lower/upper/max_speed takes the body's
    [[joints]]                # one table per joint, in wire order
    name = "head_tilt"        # joint name on the wire (joints/<robot>, cmd/<robot>)
    id = 1                    # servo id on the bus
    offset = 0.0              # rad: servo angle (from the model's centre tick) at joint zero
    direction = 1             # +1: the joint angle grows with the servo's ticks; -1: it shrinks
    lower = -0.8              # rad: lowest joint angle allowed (commands are clamped to it, readings too)
    upper = 0.8               # rad: highest joint angle allowed
    max_speed = 4.0           # optional, rad/s: speed of position moves (default: the servo's maximum)

The mapping is ``joint = direction · (servo − offset)`` with ``servo = table.ticks_to_rad(ticks)``, and back
``ticks = table.rad_to_ticks(offset + direction · joint)``. Pure logic: no I/O besides reading/writing the file.
Every key is checked; a bad one raises ``ProfileError`` (a ``ValueError``) naming the joint and key.
"""
from __future__ import annotations

import json
import math
import os
import tempfile
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bodies import SpineBody, load_body
from common.config import ConfigError

from .control_tables import ControlTable, RegisterError, table_for

PROFILE_DIR = Path(__file__).with_name("profiles")
_JOINT_KEYS = {"name", "id", "offset", "direction", "lower", "upper", "max_speed"}
_TOP_KEYS = {"model", "joints", "body"}


class ProfileError(ValueError):
    """A profile file or value is invalid; the message names the joint and key at fault."""


@dataclass(frozen=True)
class DxlJoint:
    """One joint driven by one servo."""

    name: str  # joint name on the wire
    id: int  # servo id on the bus
    lower: float  # rad, lowest allowed joint angle
    upper: float  # rad, highest allowed joint angle
    offset: float = 0.0  # rad, servo angle from the model's centre at joint zero (0: centre tick is zero)
    direction: int = 1  # +1 or -1: sign between servo angle and joint angle
    max_speed: float | None = None  # rad/s of position moves; None: the servo's maximum

    def __post_init__(self) -> None:
        where = f"joint {self.name!r}"
        if not isinstance(self.name, str) or not self.name:
            raise ProfileError(f"joint name {self.name!r}: must be a non-empty string")
        if isinstance(self.id, bool) or not isinstance(self.id, int) or not 0 <= self.id <= 252:
            raise ProfileError(f"{where}: id {self.id!r} must be an integer 0..252")
        if self.direction not in (1, -1) or isinstance(self.direction, bool):
            raise ProfileError(f"{where}: direction {self.direction!r} must be 1 or -1")
        for key in ("lower", "upper", "offset"):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ProfileError(f"{where}: {key} {value!r} must be a finite number (rad)")
        if not self.lower < self.upper:
            raise ProfileError(f"{where}: lower ({self.lower}) must be below upper ({self.upper})")
        if self.max_speed is not None and (isinstance(self.max_speed, bool)
                                           or not isinstance(self.max_speed, (int, float))
                                           or not math.isfinite(self.max_speed) or self.max_speed <= 0):
            raise ProfileError(f"{where}: max_speed {self.max_speed!r} must be a number > 0 (rad/s)")

    def clamp(self, rad: float) -> float:
        """The joint angle limited to ``[lower, upper]``."""
        return min(max(rad, self.lower), self.upper)

    def to_rad(self, table: ControlTable, ticks: int | float) -> float:
        """Servo position in ticks → joint angle in rad (not clamped)."""
        return self.direction * (table.ticks_to_rad(ticks) - self.offset)

    def to_ticks(self, table: ControlTable, rad: float) -> int:
        """Joint angle in rad → servo goal in ticks, clamped to the joint's limits and to the servo's range."""
        return table.rad_to_ticks(self.offset + self.direction * self.clamp(rad), clamp=True)


@dataclass(frozen=True)
class DxlProfile:
    """The joints of one chain, in wire order."""

    joints: tuple[DxlJoint, ...]  # in wire order
    model: str | None = None  # servo model name; None: DEFAULT_TABLE of the protocol

    def __post_init__(self) -> None:
        if not self.joints:
            raise ProfileError("joints: a profile needs at least one joint")
        for key, values in (("name", [j.name for j in self.joints]), ("id", [j.id for j in self.joints])):
            for v in values:
                if values.count(v) > 1:
                    raise ProfileError(f"joints: duplicate {key} {v!r}")
        if self.model is not None:
            try:
                table_for(self.model)
            except RegisterError as exc:
                raise ProfileError(f"model: {exc}") from None

    @property
    def names(self) -> list[str]:
        return [j.name for j in self.joints]

    @property
    def ids(self) -> list[int]:
        return [j.id for j in self.joints]

    def select(self, names: Sequence[str]) -> DxlProfile:
        """The profile restricted to ``names``, in that order; ``ProfileError`` for a name it does not have."""
        by_name = {j.name: j for j in self.joints}
        missing = [n for n in names if n not in by_name]
        if missing:
            raise ProfileError(f"joints: {', '.join(map(repr, missing))} not in the profile "
                               f"(it has {', '.join(self.names)})")
        return DxlProfile(tuple(by_name[n] for n in names), self.model)


def default_profile(ids: Sequence[int], names: Sequence[str], table: ControlTable) -> DxlProfile:
    """No calibration: centre tick is zero, direction +1, limits the servo's whole range."""
    if len(ids) != len(names):
        raise ProfileError(f"joints: {len(names)} names for {len(ids)} ids")
    lower, upper = table.ticks_to_rad(0), table.ticks_to_rad(table.ticks_max)
    return DxlProfile(tuple(DxlJoint(name=n, id=i, lower=lower, upper=upper) for i, n in zip(ids, names)),
                      table.model)


def parse_profile(data: Mapping[str, Any], source: str = "profile") -> DxlProfile:
    """A profile from the mapping of a TOML document; ``ProfileError`` names the file, joint and key."""
    unknown = set(data) - _TOP_KEYS
    if unknown:
        raise ProfileError(f"{source}: unknown key(s) {', '.join(sorted(unknown))}; known: model, joints")
    model = data.get("model")
    if model is not None and not isinstance(model, str):
        raise ProfileError(f"{source}: model must be a string, got {type(model).__name__}")
    rows = data.get("joints")
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise ProfileError(f"{source}: joints must be an array of tables ([[joints]])")
    if "body" in data:
        rows = _with_body_limits(rows, data["body"], source)
    joints = []
    for k, row in enumerate(rows):
        label = f"{source}: joints[{k}]" + (f" ({row['name']!r})" if isinstance(row.get("name"), str) else "")
        unknown = set(row) - _JOINT_KEYS
        if unknown:
            raise ProfileError(f"{label}: unknown key(s) {', '.join(sorted(unknown))}; "
                               f"known: {', '.join(sorted(_JOINT_KEYS))}")
        for key in ("name", "id", "lower", "upper"):
            if key not in row:
                raise ProfileError(f"{label}: {key} is missing")
        try:
            joints.append(DxlJoint(name=row["name"], id=row["id"], lower=float(_num(row, "lower", label)),
                                   upper=float(_num(row, "upper", label)),
                                   offset=float(_num(row, "offset", label, 0.0)),
                                   direction=row.get("direction", 1),
                                   max_speed=(float(_num(row, "max_speed", label)) if "max_speed" in row else None)))
        except ProfileError as exc:
            raise ProfileError(f"{source}: {exc}") from None
    try:
        return DxlProfile(tuple(joints), model)
    except ProfileError as exc:
        raise ProfileError(f"{source}: {exc}") from None


def _with_body_limits(rows: list[dict], body_name: Any, source: str) -> list[dict]:
    """The joint rows with the range and speed the body gives each joint, where the row itself has none."""
    if not isinstance(body_name, str):
        raise ProfileError(f"{source}: body must be a string, got {type(body_name).__name__}")
    try:
        body = load_body(body_name)
    except ConfigError as exc:
        raise ProfileError(f"{source}: body: {exc}") from None
    if not isinstance(body, SpineBody):
        raise ProfileError(f"{source}: body {body_name!r} is a {body.kind} body, not a spine")
    out = []
    for k, row in enumerate(rows):
        name = row.get("name")
        if name not in body.names:
            raise ProfileError(f"{source}: joints[{k}]: {name!r} is not a joint of body {body_name!r} "
                               f"(it has {', '.join(body.names)})")
        joint = body.joint(name)
        out.append({"lower": joint.lower, "upper": joint.upper, "max_speed": joint.max_speed, **row})
    return out


def _num(row: Mapping[str, Any], key: str, label: str, default: float | None = None) -> float:
    value = row.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ProfileError(f"{label}: {key} {value!r} must be a finite number")
    return value


def load_profile(path: str | Path) -> DxlProfile:
    """Read a profile file; a bare name (no ``/``, no ``.toml``) is looked up in ``profiles/``."""
    p = Path(path)
    if p.suffix != ".toml" and "/" not in str(path):
        p = PROFILE_DIR / f"{path}.toml"
    try:
        with open(p, "rb") as fh:
            data = tomllib.load(fh)
    except FileNotFoundError:
        raise ProfileError(f"profile {str(p)!r} not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"profile {str(p)!r}: {exc}") from None
    return parse_profile(data, f"profile {str(p)!r}")


def dumps_profile(profile: DxlProfile, header: Sequence[str] = (), notes: Mapping[str, str] | None = None) -> str:
    """The TOML text of a profile; ``header`` lines become leading comments, ``notes[name]`` a comment per joint."""
    out = [f"# {line}" if line else "#" for line in header]
    if profile.model is not None:
        out.append(f"model = {json.dumps(profile.model)}  # servo model (control table)")
    for j in profile.joints:
        out += ["", "[[joints]]", f"name = {json.dumps(j.name)}", f"id = {j.id}",
                f"offset = {_fmt(j.offset)}  # rad: servo angle from the model's centre tick at joint zero",
                f"direction = {j.direction}  # +1: joint angle grows with the servo's ticks; -1: it shrinks",
                f"lower = {_fmt(j.lower)}  # rad", f"upper = {_fmt(j.upper)}  # rad"]
        if j.max_speed is not None:
            out.append(f"max_speed = {_fmt(j.max_speed)}  # rad/s")
        if notes and j.name in notes:
            out.append(f"# {notes[j.name]}")
    return "\n".join(out) + "\n"


def _fmt(x: float) -> str:
    return repr(round(float(x), 6))


def save_profile(profile: DxlProfile, path: str | Path, header: Sequence[str] = (),
                 notes: Mapping[str, str] | None = None) -> None:
    """Write the profile atomically (a temporary file renamed over ``path``)."""
    p = Path(path)
    text = dumps_profile(profile, header, notes)
    parse_profile(tomllib.loads(text))  # what we write must read back
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", dir=p.parent)
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, p)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
