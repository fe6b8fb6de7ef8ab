"""Joint profiles of a Dynamixel chain: which servo is which joint, and how its ticks map to the joint's radians.

A profile is a TOML file (``sbd calibrate dynamixel`` writes one; ``profiles/spine_ax12.toml`` and ``profiles/koch_arm.toml``
ship)::

    model = "AX-12A"          # optional: servo model (control_tables.MODELS); default: the protocol's default
    body = "spine"            # optional: the body (bodies/<name>.toml: a spine, an arm, a humanoid) whose joints
                              # these servos drive; a joint without lower/upper/max_speed takes the body's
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
Every key is checked (``common.config.from_mapping``); a bad one raises ``ProfileError`` (``ConfigError``, a
``ValueError``) naming the file and key (``option 'joints[1].direction' in p.toml: ...``).
"""
from __future__ import annotations

import json
import os
import tempfile
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bodies import ArticulatedBody, SpineBody, load_body
from common.config import ConfigError, check_fields, from_mapping, load_toml, option

from .control_tables import ControlTable, RegisterError, table_for

PROFILE_DIR = Path(__file__).with_name("profiles")

ProfileError = ConfigError  # a bad profile: the message names the file, joint and key


@dataclass(frozen=True)
class DxlJoint:
    """One joint driven by one servo."""

    name: str = option(help="joint name on the wire")
    id: int = option(help="servo id on the bus", ge=0, le=252)
    lower: float = option(help="rad, lowest allowed joint angle")
    upper: float = option(help="rad, highest allowed joint angle")
    offset: float = option(0.0, "rad, servo angle from the model's centre at joint zero (0: centre tick is zero)")
    direction: int = option(1, "sign between servo angle and joint angle", choices=(1, -1))
    max_speed: float | None = option(None, "rad/s of position moves; None: the servo's maximum", gt=0)

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ProfileError(f"option 'name': must be a non-empty string, got {self.name!r}")
        check_fields(self)
        if not self.lower < self.upper:
            raise ProfileError(f"option 'upper': joint {self.name!r}: lower ({self.lower}) must be below upper "
                               f"({self.upper})")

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

    joints: tuple[DxlJoint, ...] = option(help="in wire order")
    model: str | None = option(None, "servo model name; None: DEFAULT_TABLE of the protocol")

    def __post_init__(self) -> None:
        if not self.joints:
            raise ProfileError("option 'joints': a profile needs at least one joint")
        for key, values in (("name", [j.name for j in self.joints]), ("id", [j.id for j in self.joints])):
            for v in values:
                if values.count(v) > 1:
                    raise ProfileError(f"option 'joints': duplicate {key} {v!r}")
        if self.model is not None:
            try:
                table_for(self.model)
            except RegisterError as exc:
                raise ProfileError(f"option 'model': {exc}") from None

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


def parse_profile(data: Mapping[str, Any], source: str = "") -> DxlProfile:
    """A profile from the mapping of a TOML document; ``ProfileError`` names the file, joint and key. A
    ``body`` names the body whose joints these are: a joint without a range or speed takes the body's."""
    data = dict(data)
    if "body" in data:
        rows = data.get("joints")
        if isinstance(rows, list) and all(isinstance(r, dict) for r in rows):
            data["joints"] = _with_body_limits(rows, data["body"], source)
        del data["body"]
    return from_mapping(DxlProfile, data, source)


def _with_body_limits(rows: list[dict], body_name: Any, source: str) -> list[dict]:
    """The joint rows with the range and speed the body gives each joint, where the row itself has none."""
    where = f" in {source}" if source else ""
    if not isinstance(body_name, str):
        raise ProfileError(f"option 'body'{where}: expected a string, got {type(body_name).__name__}")
    try:
        body = load_body(body_name)
    except ConfigError as exc:
        raise ProfileError(f"option 'body'{where}: {exc}") from None
    if not isinstance(body, (SpineBody, ArticulatedBody)):
        raise ProfileError(f"option 'body'{where}: {body_name!r} is a {body.kind} body, not one with servo joints "
                           "(spine, arm, humanoid)")
    out = []
    for k, row in enumerate(rows):
        name = row.get("name")
        if name not in body.names:
            raise ProfileError(f"option 'joints[{k}].name'{where}: {name!r} is not a joint of body "
                               f"{body_name!r} (it has {', '.join(body.names)})")
        joint = body.joint(name)
        out.append({"lower": joint.lower, "upper": joint.upper, "max_speed": joint.max_speed, **row})
    return out


def load_profile(path: str | Path) -> DxlProfile:
    """Read a profile file; a bare name (no ``/``, no ``.toml``) is looked up in ``profiles/``."""
    p = Path(path)
    if p.suffix != ".toml" and "/" not in str(path):
        p = PROFILE_DIR / f"{path}.toml"
    return parse_profile(load_toml(str(p)), str(p))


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
