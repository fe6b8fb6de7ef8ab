"""Robot profiles for the kinematic models: a body (``bodies/<name>.toml``, what the robot is and can do) and
how the model shapes a matcher target for it (blend ratio, horizon, 80/150 weights).

``load_profile("create")`` loads the shipped body of that name, a path any other body file. The body's ``kind``
picks the model through ``MODELS`` (``diff_drive``: `DiffDriveModel`, ``spine``: `SpineModel`, ``arm``:
`ArmModel`, ``humanoid``: `HumanoidModel`); the model's
settings are its profile's fields, whose defaults a body file may override in its ``[kinematics]`` table. Every
key is checked by ``common.config``: a bad one is a ``ConfigError`` naming the file and key.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, ClassVar, Mapping, Union

from bodies import Body, DiffDriveBody, Joint, SpineBody, available_bodies, body_from_mapping, load_body
from common.config import ConfigError, check_fields, from_mapping, option
from common.plugins import Registry

ProfileError = ConfigError  # the name the kinematics' callers catch

#: Kinematic models by body kind; each model class has ``Profile``, the dataclass of its settings.
MODELS: Registry[type] = Registry("kinematic model", "sbd.kinematic_models")
MODELS.add("diff_drive", "services.kinematics.diff_drive:DiffDriveModel")
MODELS.add("spine", "services.kinematics.spine:SpineModel")
MODELS.add("arm", "services.kinematics.arm:ArmModel")
MODELS.add("humanoid", "services.kinematics.arm:HumanoidModel")

#: How a differential drive mixes texture and localisation (diff_drive.py): name -> low-frequency command.
BLEND: Registry[Any] = Registry("blend", "sbd.blends")
BLEND.add("average", "services.kinematics.diff_drive:average_low")
BLEND.add("correction", "services.kinematics.diff_drive:correction_low")
BLENDS = tuple(BLEND.names())

_CREATE = load_body("create")
_SPINE = load_body("spine")
JointProfile = Joint


@dataclass(frozen=True)
class _Profile:
    """A body and the model's settings for it."""

    kind: ClassVar[str]
    body: Body  # what the robot is and can do (bodies/)

    @property
    def name(self) -> str:
        return self.body.name

    @classmethod
    def from_body(cls, body: Body) -> _Profile:
        """The profile of ``body``: the defaults, overridden by the body file's ``[kinematics]`` table."""
        settings = from_mapping(cls, dict(body.table("kinematics")), body.source, prefix="kinematics.")
        return replace(settings, body=body)


@dataclass(frozen=True)
class DiffDriveProfile(_Profile):
    """A differential-drive robot (iRobot Create family, seed 000)."""

    kind: ClassVar[str] = "diff_drive"
    body: DiffDriveBody = _CREATE  # the Create of seed 000
    blend_high: float = option(0.7, "share of the high-frequency (texture) command in the blend; seed 000's 70/30",
                               ge=0, le=1)
    horizon_s: float = option(1.0, "s to reach the low-frequency goal along one arc; our choice "
                                   "(docs/ALGORITHMS.md §2.1)", gt=0)
    allow_reverse: bool = option(True, "may drive backwards to reach a goal behind; docs/ALGORITHMS.md §2.1")
    # closer than deadband_m to its goal the robot is not steered there; our choice: the matcher's goal wobbles
    # as patches switch, and a pull toward each wobble costs style (README.md, "How the Create keeps a style")
    deadband_m: float = option(1.0, "m within which the goal does not steer", ge=0)
    # "correction" (ours): the texture kept whole plus the low-frequency share of a correction toward the goal;
    # "average": seed 000's weighted average of the two commands (diff_drive.py); one of BLEND's names
    blend: str = option("correction", "how texture and localisation are mixed")
    # the correction blend also turns the robot so that the leader appears where the teacher saw it in the
    # matched frame (0: off); ours (sbd bench style)
    look_gain: float = option(2.0, "rad/s per rad of look error", ge=0)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.blend not in BLEND:
            raise ConfigError(f"option 'blend': expected one of {', '.join(BLEND.names())}, got {self.blend!r}")

    # the body's facts, read where the model needs them
    @property
    def wheel_base(self) -> float:
        return self.body.wheel_base

    @property
    def max_wheel_speed(self) -> float:
        return self.body.max_wheel_speed

    @property
    def max_accel(self) -> float:
        return self.body.max_accel


@dataclass(frozen=True)
class SpineProfile(_Profile):
    """A servo spine (seed 001's 4-DOF Bioloid spine)."""

    kind: ClassVar[str] = "spine"
    body: SpineBody = _SPINE
    damp_away: float = option(0.8, "weight of a delta moving away from the target position; seed 001 (80%)",
                              gt=0)
    amplify_toward: float = option(1.5, "weight of a delta moving toward it; seed 001 (\"amplified by 50%\")",
                                   gt=0)

    def __post_init__(self) -> None:
        check_fields(self)

    @property
    def joints(self) -> tuple[Joint, ...]:
        return self.body.joints

    @property
    def names(self) -> tuple[str, ...]:
        return self.body.names

    def joint(self, name: str) -> Joint:
        return self.body.joint(name)


Profile = Union[DiffDriveProfile, SpineProfile]


def profile_for(body: Body) -> Profile:
    """The profile of the model ``body``'s kind picks."""
    return MODELS.get(body.kind).Profile.from_body(body)


def profile_from_dict(data: Mapping[str, Any], name: str = "body") -> Profile:
    """Build a profile from a body mapping such as a parsed TOML file; ``kind`` picks the model."""
    return profile_for(body_from_mapping(data, name))


def load_profile(name_or_path: str | Path) -> Profile:
    """Load a shipped body by name (``"create"``) or any body file by path, with its model's profile."""
    return profile_for(load_body(name_or_path))


def _load_kind(name_or_path: str | Path, cls: type) -> Any:
    profile = load_profile(name_or_path)
    if not isinstance(profile, cls):
        raise ConfigError(f"option 'kind': body {str(name_or_path)!r} is a {profile.kind!r}, not {cls.kind!r}")
    return profile


def load_diff_drive_profile(name_or_path: str | Path = "create") -> DiffDriveProfile:
    """Load a profile and insist that it is a differential drive."""
    return _load_kind(name_or_path, DiffDriveProfile)


def load_spine_profile(name_or_path: str | Path = "spine") -> SpineProfile:
    """Load a profile and insist that it is a servo spine."""
    return _load_kind(name_or_path, SpineProfile)


def available_profiles() -> list[str]:
    """Names of the shipped bodies a profile can be loaded for."""
    return available_bodies()
