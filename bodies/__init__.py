"""The robot bodies: one TOML file per body says what it is and what it can do, and every part that needs those
facts reads it (the kinematic model, the device that drives it, the simulator that stands in for it).

``load_body("create")`` finds a shipped body (``bodies/<name>.toml``); a path loads any other file. The file's
``kind`` (``diff_drive``, ``spine``, ``arm``, ``humanoid``) picks the dataclass that reads it, through ``BODY_KINDS``; every key is
checked by ``common.config.from_mapping``, so a bad one is a ``ConfigError`` naming the file and key
(``option 'joints[2].max_speed' in spine.toml: must be > 0, got -1``). A table named after a consumer
(``[kinematics]``: how the kinematic model shapes targets for this body) is kept as it is, for that consumer to
check against its own settings.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Mapping, Union

from common.config import ConfigError, check_fields, from_mapping, load_toml, option
from common.plugins import Registry, UnknownName

BODY_DIR = Path(__file__).parent
CONSUMER_TABLES = ("kinematics",)  # tables of a body file that belong to one consumer, checked there

BODY_KINDS: Registry[type] = Registry("body kind", "sbd.body_kinds")


@dataclass(frozen=True, kw_only=True)
class _BodyBase:
    kind: ClassVar[str]
    name: str = option(help="body name (the file's stem unless given)")
    # per-consumer tables (CONSUMER_TABLES) as read, and the file they came from, for that consumer's errors
    tables: Mapping[str, Mapping[str, Any]] = field(default_factory=dict, init=False, compare=False, repr=False)
    source: str = field(default="", init=False, compare=False, repr=False)

    def table(self, consumer: str) -> Mapping[str, Any]:
        """The body's settings for ``consumer`` (``"kinematics"``), empty when the file has none."""
        return self.tables.get(consumer, {})


@BODY_KINDS.register("diff_drive")
@dataclass(frozen=True, kw_only=True)
class DiffDriveBody(_BodyBase):
    """Two driven wheels on one axle (the iRobot Create family)."""

    kind: ClassVar[str] = "diff_drive"
    wheel_base: float = option(help="m between the wheels' contact points", gt=0)
    max_wheel_speed: float = option(help="m/s per wheel, either sign", gt=0)
    max_accel: float = option(help="m/s² per wheel", gt=0)
    radius: float = option(0.17, "m, the body's footprint as a disc (walls, collisions)", ge=0)

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True)
class Joint:
    """One joint of a servo body: its range and speed."""

    name: str = option(help="joint name as on the wire (joints/<entity>, cmd/<robot> name lists)")
    lower: float = option(help="rad, lowest allowed position")
    upper: float = option(help="rad, highest allowed position")
    max_speed: float = option(help="rad/s, fastest allowed motion", gt=0)

    def __post_init__(self) -> None:
        check_fields(self)
        if not self.lower < self.upper:
            raise ConfigError(f"option 'upper': must be above lower ({self.lower:g}), got {self.upper!r}")


class _JointLookup:
    """``names`` and ``joint(name)`` of a body with ``joints`` (a spine, an arm, a humanoid)."""

    joints: tuple[Joint, ...]

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise KeyError(name)


@BODY_KINDS.register("spine")
@dataclass(frozen=True, kw_only=True)
class SpineBody(_JointLookup, _BodyBase):
    """A chain of servo joints (seed 001's Bioloid spine)."""

    kind: ClassVar[str] = "spine"
    joints: tuple[Joint, ...] = option((), "the joints, in wire order")

    def __post_init__(self) -> None:
        if not self.joints:
            raise ConfigError("option 'joints': a spine needs at least one joint ([[joints]])")
        names = self.names
        for n in names:
            if names.count(n) > 1:
                raise ConfigError(f"option 'joints': duplicate joint name {n!r}")



# the articulated kinds (arm, humanoid) register themselves; their module needs Joint and _BodyBase above
from bodies.articulated import ArmBody, ArticulatedBody, HumanoidBody, Link  # noqa: E402

Body = Union[DiffDriveBody, SpineBody, ArticulatedBody]


def body_path(name_or_path: str | Path) -> Path:
    """The file of a shipped body name (``"create"``), or the path itself when it is one (ends in .toml)."""
    path = Path(name_or_path)
    return path if path.suffix == ".toml" else BODY_DIR / f"{name_or_path}.toml"


def body_from_mapping(data: Mapping[str, Any], name: str, source: str = "") -> Body:
    """A body from a parsed TOML table; ``kind`` picks its type, ``name`` is used when it gives none."""
    where = f" in {source}" if source else ""
    data = {k.replace("-", "_"): v for k, v in data.items()}
    if "kind" not in data:
        raise ConfigError(f"option 'kind'{where}: missing; known: {', '.join(BODY_KINDS.names())}")
    try:
        cls = BODY_KINDS.get(data.pop("kind"))
    except UnknownName as exc:
        raise ConfigError(f"option 'kind'{where}: {exc}") from None
    tables = {}
    for consumer in CONSUMER_TABLES:
        if consumer in data:
            table = data.pop(consumer)
            if not isinstance(table, dict):
                raise ConfigError(f"option {consumer!r}{where}: expected a table, got {type(table).__name__}")
            tables[consumer] = table
    data.setdefault("name", name)
    body = from_mapping(cls, data, source)
    object.__setattr__(body, "tables", tables)  # frozen; set once, as it was read
    object.__setattr__(body, "source", source)
    return body


def load_body(name_or_path: str | Path) -> Body:
    """Load a shipped body by name (``"create"``, ``"create2"``, ``"spine"``) or any body file by path."""
    path = body_path(name_or_path)
    if not path.exists():
        raise ConfigError(f"body {str(name_or_path)!r}: no such body (looked for {path}); "
                          f"shipped: {', '.join(available_bodies())}")
    return body_from_mapping(load_toml(str(path)), path.stem, path.name)


def available_bodies() -> list[str]:
    """Names of the shipped bodies."""
    return sorted(p.stem for p in BODY_DIR.glob("*.toml"))
