"""Robot profiles for the kinematic models, loaded from TOML.

A profile says what a robot's body can do (wheel base, speed and acceleration limits, joint ranges) and how the
kinematic model shapes a matcher target for it (blend ratio, horizon, 80/150 weights). Shipped profiles live in
``services/kinematics/profiles/<name>.toml``; ``load_profile("create")`` finds them by name, and a path loads
any other file. Every key is checked: an unknown key or a value of the wrong type raises ``ProfileError`` (a
``ValueError``) whose message names the key.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping, Union

PROFILE_DIR = Path(__file__).with_name("profiles")
BLENDS = ("average", "correction")  # how a differential drive mixes texture and localisation (diff_drive.py)


class ProfileError(ValueError):
    """A profile file or mapping is invalid; the message names the key at fault."""


@dataclass(frozen=True)
class DiffDriveProfile:
    """A differential-drive robot (iRobot Create family, seed 000)."""

    name: str = "create"  # profile name (file stem); our choice
    wheel_base: float = 0.26  # m between the wheels; Create 260 mm, Create 2 235 mm (DEVICES.md, OI spec)
    max_wheel_speed: float = 0.5  # m/s per wheel, either sign; Create OI limit ±500 mm/s (seed 000, DEVICES.md)
    max_accel: float = 1.0  # m/s² per wheel; seed 000 only says "accelerates slowly": our choice
    blend_high: float = 0.7  # share of the high-frequency (texture) command in the blend; seed 000's 70/30
    horizon_s: float = 1.0  # s to reach the low-frequency goal along one arc; our choice (ALGORITHMS.md §2)
    allow_reverse: bool = True  # may drive backwards to reach a goal behind; ALGORITHMS.md §2 (reverse allowed)
    deadband_m: float = 1.0  # m; closer than this to its goal the robot is not steered there; our choice: the
    #                          matcher's goal wanders ~0.7 m (median) around the robot, a pull toward each wobble
    #                          costs style (sbd bench style)
    blend: str = "correction"  # "correction" (ours): the texture kept whole plus the low-frequency share of a
    #                            correction toward the goal; "average": seed 000's weighted average of the two
    #                            commands (diff_drive.py)
    look_gain: float = 2.0  # rad/s per rad; the correction blend also turns the robot so that the leader appears
    #                         where the teacher saw it in the matched frame (0: off); ours (sbd bench style)

    def __post_init__(self) -> None:
        _positive(self, "wheel_base", "max_wheel_speed", "max_accel", "horizon_s")
        for name in ("deadband_m", "look_gain"):
            if not getattr(self, name) >= 0.0:
                raise ProfileError(f"{name} must be >= 0, got {getattr(self, name)!r}")
        if self.blend not in BLENDS:
            raise ProfileError(f"blend: expected one of {', '.join(BLENDS)}, got {self.blend!r}")
        if not 0.0 <= self.blend_high <= 1.0:
            raise ProfileError(f"blend_high must be within [0, 1], got {self.blend_high!r}")


@dataclass(frozen=True)
class JointProfile:
    """One joint of a servo spine: its range and speed."""

    name: str  # joint name as on the wire (`joints/<entity>` and `cmd/<robot>` name lists)
    lower: float  # rad, lowest allowed position
    upper: float  # rad, highest allowed position
    max_speed: float  # rad/s, fastest allowed motion

    def __post_init__(self) -> None:
        if self.lower >= self.upper:
            raise ProfileError(f"joint {self.name!r}: lower ({self.lower}) must be below upper ({self.upper})")
        if not self.max_speed > 0.0:
            raise ProfileError(f"joint {self.name!r}: max_speed must be > 0, got {self.max_speed!r}")


@dataclass(frozen=True)
class SpineProfile:
    """A servo spine (seed 001's 4-DOF Bioloid spine)."""

    name: str = "spine"  # profile name (file stem); our choice
    joints: tuple[JointProfile, ...] = field(default_factory=tuple)  # the joints, in wire order
    damp_away: float = 0.8  # weight of a delta moving away from the target position; seed 001 (80%)
    amplify_toward: float = 1.5  # weight of a delta moving toward it; seed 001 ("amplified by 50%")

    def __post_init__(self) -> None:
        if not self.joints:
            raise ProfileError("joints: a spine profile needs at least one joint")
        names = [j.name for j in self.joints]
        for n in names:
            if names.count(n) > 1:
                raise ProfileError(f"joints: duplicate joint name {n!r}")
        _positive(self, "damp_away", "amplify_toward")

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def joint(self, name: str) -> JointProfile:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)


Profile = Union[DiffDriveProfile, SpineProfile]


def _positive(obj: Any, *names: str) -> None:
    for n in names:
        value = getattr(obj, n)
        if not value > 0.0:
            raise ProfileError(f"{n} must be > 0, got {value!r}")


def _check_value(key: str, value: Any, kind: type) -> Any:
    """Type-check one value; ints are accepted for floats, bools are never numbers."""
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ProfileError(f"{key}: expected a number, got {type(value).__name__}")
        if not math.isfinite(value):
            raise ProfileError(f"{key}: must be finite, got {value!r}")
        return float(value)
    if kind is bool:
        if not isinstance(value, bool):
            raise ProfileError(f"{key}: expected true or false, got {type(value).__name__}")
        return value
    if kind is str:
        if not isinstance(value, str):
            raise ProfileError(f"{key}: expected a string, got {type(value).__name__}")
        return value
    raise TypeError(kind)  # pragma: no cover - programming error


_TYPES = {"float": float, "bool": bool, "str": str}


def _scalar_fields(cls: type, data: Mapping[str, Any], prefix: str, skip: tuple[str, ...] = ()) -> dict:
    known = {f.name: f for f in fields(cls) if f.name not in skip}
    out: dict[str, Any] = {}
    for key, value in data.items():
        full = f"{prefix}{key}"
        if key in skip:
            continue
        if key not in known:
            raise ProfileError(f"{full}: unknown key (known: {', '.join(sorted(known))})")
        out[key] = _check_value(full, value, _TYPES[str(known[key].type)])
    return out


def profile_from_dict(data: Mapping[str, Any], name: str | None = None) -> Profile:
    """Build a profile from a mapping such as a parsed TOML file; `kind` picks the profile type."""
    if "kind" not in data:
        raise ProfileError("kind: missing (expected 'diff_drive' or 'spine')")
    kind = data["kind"]
    body = {k: v for k, v in data.items() if k != "kind"}
    if name is not None and "name" not in body:
        body["name"] = name
    if kind == "diff_drive":
        return DiffDriveProfile(**_scalar_fields(DiffDriveProfile, body, ""))
    if kind == "spine":
        raw_joints = body.get("joints")
        if not isinstance(raw_joints, list) or not all(isinstance(j, Mapping) for j in raw_joints):
            raise ProfileError("joints: expected an array of tables ([[joints]])")
        joints = []
        for i, raw in enumerate(raw_joints):
            prefix = f"joints[{i}]."
            values = _scalar_fields(JointProfile, raw, prefix)
            for required in ("name", "lower", "upper", "max_speed"):
                if required not in values:
                    raise ProfileError(f"{prefix}{required}: missing")
            joints.append(JointProfile(**values))
        rest = _scalar_fields(SpineProfile, body, "", skip=("joints",))
        return SpineProfile(joints=tuple(joints), **rest)
    raise ProfileError(f"kind: unknown profile kind {kind!r} (expected 'diff_drive' or 'spine')")


def load_profile(name_or_path: str | Path) -> Profile:
    """Load a shipped profile by name (``"create"``) or any TOML file by path."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = PROFILE_DIR / f"{name_or_path}.toml"
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ProfileError(f"profile: no such profile {str(name_or_path)!r} (looked for {path})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProfileError(f"{path.name}: not valid TOML: {exc}") from None
    try:
        return profile_from_dict(data, name=path.stem)
    except ProfileError as exc:
        raise ProfileError(f"{path.name}: {exc}") from None


def load_diff_drive_profile(name_or_path: str | Path = "create") -> DiffDriveProfile:
    """Load a profile and insist that it is a differential drive."""
    profile = load_profile(name_or_path)
    if not isinstance(profile, DiffDriveProfile):
        raise ProfileError(f"kind: profile {str(name_or_path)!r} is not 'diff_drive'")
    return profile


def load_spine_profile(name_or_path: str | Path = "spine") -> SpineProfile:
    """Load a profile and insist that it is a servo spine."""
    profile = load_profile(name_or_path)
    if not isinstance(profile, SpineProfile):
        raise ProfileError(f"kind: profile {str(name_or_path)!r} is not 'spine'")
    return profile


def available_profiles() -> list[str]:
    """Names of the shipped profiles."""
    return sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))
