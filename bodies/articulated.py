"""Articulated bodies (kinds ``arm`` and ``humanoid``): a tree of links, each a rigid box with at most one hinge
joint to its parent, read from one TOML file and turned into a MuJoCo model by ``bodies.mjcf``.

A file lists its links in tree order (``[[links]]``, each parent before its children; the first is the root,
``parent = ""``). Joint order on the wire is that order. ``pos`` is in metres in the parent's frame, ``quat``
is ``w x y z`` (normalised on load), the hinge ``axis`` is in the link's own frame, ranges in radians (the
MuJoCo conventions). ``size`` gives the half-sizes of the link's box (its collision geometry, its mass
distribution and its six touch faces); a link without one is a point mass. The servo model (``[servo]``:
position gain, damping, force limit) applies to every joint. The format: docs/BODIES.md §2.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from typing import ClassVar

from bodies import BODY_KINDS, Joint, _BodyBase, _JointLookup
from common.config import ConfigError, check_fields, option

FACES = ("front", "back", "left", "right", "top", "bottom")  # +x -x +y -y +z -z of the link's frame (REP-103)
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")  # link and joint names: MJCF names and "<link>/<face>" sensors


def _vector(name: str, value: tuple[float, ...], n: int) -> None:
    if len(value) != n:
        raise ConfigError(f"option {name!r}: expected {n} numbers, got {len(value)}")


@dataclass(frozen=True, kw_only=True)
class Servo:
    """The position servo of every joint, as MuJoCo models it: ``kp`` (N·m/rad), ``kv`` (N·m·s/rad),
    ``forcerange`` (±N·m), and the joint's ``damping``, ``frictionloss`` and ``armature``."""

    kp: float = option(help="N·m/rad, position gain", gt=0)
    kv: float = option(0.0, "N·m·s/rad, velocity gain of the actuator", ge=0)
    forcerange: float = option(help="N·m, the actuator's torque limit (either sign)", gt=0)
    damping: float = option(0.0, "N·m·s/rad, joint damping", ge=0)
    frictionloss: float = option(0.0, "N·m, joint dry friction", ge=0)
    armature: float = option(0.0, "kg·m², rotor inertia reflected at the joint", ge=0)

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True, kw_only=True)
class Link:
    """One rigid link: where it sits on its parent, its hinge (if any), its mass and its box."""

    name: str = option(help="link name (MJCF body; touch sensors are '<link>/<face>')")
    parent: str = option("", "parent link, '' for the root")
    pos: tuple[float, ...] = option((0.0, 0.0, 0.0), "m, origin in the parent's frame")
    quat: tuple[float, ...] = option((1.0, 0.0, 0.0, 0.0), "w x y z, orientation in the parent's frame")
    joint: str | None = option(None, "name of the hinge to the parent (none: the link is welded to it)")
    axis: tuple[float, ...] = option((0.0, 0.0, 1.0), "hinge axis in the link's frame")
    lower: float = option(0.0, "rad, the joint's lowest position")
    upper: float = option(0.0, "rad, the joint's highest position")
    max_speed: float = option(1.0, "rad/s, the joint's fastest allowed motion", gt=0)
    rest: float = option(0.0, "rad, the joint's position in the neutral pose")
    mass: float = option(help="kg", gt=0)
    size: tuple[float, ...] | None = option(None, "m, half-sizes x y z of the link's box (none: no box)", gt=0)
    geom_pos: tuple[float, ...] = option((0.0, 0.0, 0.0), "m, centre of the box in the link's frame")
    spec: Joint | None = field(default=None, init=False, compare=False, repr=False)

    def __post_init__(self) -> None:
        check_fields(self)
        if not _NAME.match(self.name):
            raise ConfigError(f"option 'name': expected letters, digits and _, got {self.name!r}")
        _vector("pos", self.pos, 3)
        _vector("quat", self.quat, 4)
        _vector("axis", self.axis, 3)
        _vector("geom_pos", self.geom_pos, 3)
        if self.size is not None:
            _vector("size", self.size, 3)
        norm = math.sqrt(sum(q * q for q in self.quat))
        if norm < 1e-9:
            raise ConfigError(f"option 'quat': must not be zero, got {list(self.quat)}")
        object.__setattr__(self, "quat", tuple(q / norm for q in self.quat))
        if math.sqrt(sum(a * a for a in self.axis)) < 1e-9:
            raise ConfigError(f"option 'axis': must not be zero, got {list(self.axis)}")
        if self.joint is not None:
            if not _NAME.match(self.joint):
                raise ConfigError(f"option 'joint': expected letters, digits and _, got {self.joint!r}")
            object.__setattr__(self, "spec", Joint(self.joint, self.lower, self.upper, self.max_speed))
            if not self.lower <= self.rest <= self.upper:
                raise ConfigError(f"option 'rest': must be within [{self.lower:g}, {self.upper:g}], "
                                  f"got {self.rest!r}")


@dataclass(frozen=True, kw_only=True)
class ArticulatedBody(_JointLookup, _BodyBase):
    """A tree of links with hinge joints and position servos (an arm, a humanoid)."""

    kind: ClassVar[str] = "articulated"
    links: tuple[Link, ...] = option((), "the links in tree order, root first ([[links]])")
    servo: Servo = option(help="the servo model of every joint ([servo])")
    tcp_link: str = option("", "link that carries the tool centre point ('' for none)")
    tcp_pos: tuple[float, ...] = option((0.0, 0.0, 0.0), "m, the tool centre point in tcp_link's frame")
    floating: bool = option(False, "the root moves freely (a humanoid's trunk) instead of being fixed")
    start_height: float = option(0.0, "m, the root's height above the floor at the start")
    timestep: float = option(0.002, "s, the simulation's step", gt=0)
    self_collision: bool = option(True, "links collide with each other (parent and child never do)")
    exclude: tuple[tuple[str, ...], ...] = option((), "pairs of links that never collide")

    def __post_init__(self) -> None:
        check_fields(self)
        if not self.links:
            raise ConfigError("option 'links': a body needs at least one link ([[links]])")
        seen: set[str] = set()
        joints: set[str] = set()
        for i, link in enumerate(self.links):
            if link.name in seen:
                raise ConfigError(f"option 'links[{i}].name': duplicate link name {link.name!r}")
            if i == 0 and link.parent:
                raise ConfigError(f"option 'links[0].parent': the first link is the root, parent must be '', "
                                  f"got {link.parent!r}")
            if i > 0 and link.parent not in seen:
                raise ConfigError(f"option 'links[{i}].parent': unknown parent {link.parent!r} (a parent must be "
                                  f"an earlier link; earlier: {', '.join(sorted(seen))})")
            if link.joint is not None and link.joint in joints:
                raise ConfigError(f"option 'links[{i}].joint': duplicate joint name {link.joint!r}")
            if i == 0 and link.joint is not None:
                raise ConfigError("option 'links[0].joint': the root has no hinge (set floating for a free root)")
            seen.add(link.name)
            if link.joint is not None:
                joints.add(link.joint)
        if self.tcp_link and self.tcp_link not in seen:
            raise ConfigError(f"option 'tcp_link': no link named {self.tcp_link!r}")
        _vector("tcp_pos", self.tcp_pos, 3)
        for i, pair in enumerate(self.exclude):
            if len(pair) != 2:
                raise ConfigError(f"option 'exclude': entry {i} must name two links, got {list(pair)}")
            for name in pair:
                if name not in seen:
                    raise ConfigError(f"option 'exclude': no link named {name!r}")

    @property
    def joints(self) -> tuple[Joint, ...]:
        """The joints in wire order (the links' tree order)."""
        return tuple(link.spec for link in self.links if link.spec is not None)

    def link(self, name: str) -> Link:
        for link in self.links:
            if link.name == name:
                return link
        raise KeyError(name)

    @property
    def tcp(self) -> tuple[str, tuple[float, float, float]] | None:
        """(link, position in its frame) of the tool centre point, or None."""
        if not self.tcp_link:
            return None
        x, y, z = self.tcp_pos
        return self.tcp_link, (x, y, z)

    @property
    def rest(self) -> dict[str, float]:
        """The neutral pose: joint name → rad."""
        return {link.joint: link.rest for link in self.links if link.joint is not None}

    def touch_faces(self) -> list[str]:
        """Every touch sensor, ``<link>/<face>``, six per link box, in link order."""
        return [f"{link.name}/{face}" for link in self.links if link.size is not None for face in FACES]


@BODY_KINDS.register("arm")
@dataclass(frozen=True, kw_only=True)
class ArmBody(ArticulatedBody):
    """A serial arm on a fixed base (the SO-101)."""

    kind: ClassVar[str] = "arm"


@BODY_KINDS.register("humanoid")
@dataclass(frozen=True, kw_only=True)
class HumanoidBody(ArticulatedBody):
    """A legged body whose trunk floats on the floor (the OP3)."""

    kind: ClassVar[str] = "humanoid"
    floating: bool = option(True, "the trunk moves freely (false: welded in place)")
