"""Servo-spine kinematic model (Puppet Dancer, seed 001; docs/ALGORITHMS.md §2.2).

Per joint, independently: the training delta is applied to the joint's *current* position, so a movement taught
at one place is performed at the current place; a delta that moves away from the target position is damped to
80%, one that moves toward it amplified to 150%, so the joint drifts back to the taught pose while it keeps the
taught motion. The result is clamped to the joint's speed (``max_speed · dt``) and range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

from .profiles import JointProfile, SpineProfile

#: Smallest velocity limit put in a command, rad/s. Zero would read as "no limit" on an AX-12A (moving speed 0
#: means maximum speed), so a joint that should hold still gets a tiny limit instead; our choice.
MIN_VELOCITY = 0.01


class JointTargetError(ValueError):
    """A joints target is malformed; the message names the field."""


@dataclass(frozen=True)
class JointsTarget:
    """The parts of a joints `target/<robot>` message the model uses (docs/WIRE.md §4.1)."""

    name: tuple[str, ...]  # joint names
    position: tuple[float, ...]  # rad, the follower's joint positions at the matched moment
    delta: tuple[float, ...]  # rad, their change over the next tick
    dt: float  # s the delta took

    @classmethod
    def coerce(cls, target: Any) -> JointsTarget:
        """Accept a `JointsTarget`, a decoded message mapping, or an object with the same fields."""
        if isinstance(target, JointsTarget):
            return target

        def get(key: str) -> Any:
            if hasattr(target, "keys"):
                if key not in target:
                    raise JointTargetError(f"{key}: missing")
                return target[key]
            if not hasattr(target, key):
                raise JointTargetError(f"{key}: missing")
            return getattr(target, key)

        names = get("name")
        if isinstance(names, str) or not all(isinstance(n, str) for n in names):
            raise JointTargetError("name: expected a list of strings")
        names = tuple(names)

        def numbers(key: str) -> tuple[float, ...]:
            try:
                vals = tuple(float(x) for x in get(key))
            except (TypeError, ValueError):
                raise JointTargetError(f"{key}: expected a list of numbers") from None
            if len(vals) != len(names):
                raise JointTargetError(f"{key}: {len(vals)} values for {len(names)} names")
            if not all(math.isfinite(x) for x in vals):
                raise JointTargetError(f"{key}: must be finite")
            return vals

        position, delta = numbers("position"), numbers("delta")
        try:
            dt = float(get("dt"))
        except (TypeError, ValueError):
            raise JointTargetError("dt: expected a number") from None
        if not (math.isfinite(dt) and dt > 0.0):
            raise JointTargetError(f"dt: must be finite and > 0, got {dt!r}")
        return cls(name=names, position=position, delta=delta, dt=dt)


@dataclass(frozen=True)
class JointsCommand:
    """A joints command; field names are those of `cmd/<robot>` (docs/WIRE.md §4.2)."""

    name: tuple[str, ...]  # joint names, in the profile's order
    position: tuple[float, ...]  # rad, goal positions
    velocity: tuple[float, ...]  # rad/s, speed limits to reach them within the tick (>= MIN_VELOCITY)


def weight_delta(delta: float, current: float, target: float, damp_away: float, amplify_toward: float) -> float:
    """Seed 001's rule: ``delta`` toward ``target`` (from ``current``) × ``amplify_toward``, away × ``damp_away``.

    At the target itself every motion moves away from it, so it is damped.
    """
    if delta == 0.0:
        return 0.0
    toward = (target - current) * delta > 0.0
    return delta * (amplify_toward if toward else damp_away)


def clamp_joint(current: float, wanted: float, joint: JointProfile, dt: float) -> float:
    """Goal for one joint: ``wanted`` within the joint's range, reached from ``current`` at ``max_speed`` or less.

    The range is applied first, then the speed, so a joint found outside its range (moved by hand) comes back
    into it no faster than its speed allows.
    """
    goal = min(max(wanted, joint.lower), joint.upper)
    step = joint.max_speed * max(dt, 0.0)
    return min(max(goal, current - step), current + step)


class SpineModel:
    """Turns joints targets into joints commands for one spine (seed 001)."""

    Profile = SpineProfile

    def __init__(self, profile: SpineProfile) -> None:
        self.profile = profile

    def command(
        self,
        target: Any,
        current: Mapping[str, float] | Sequence[float],
        now: float | None = None,
    ) -> JointsCommand:
        """Goal positions for this tick.

        ``current``: the joints' present positions, by name or as a sequence in the profile's order. Joints of
        the profile that the target does not name hold their current position (clamped into range); names the
        profile does not know are ignored. The tick length is the target's ``dt`` (the delta is one tick's
        motion). ``now`` is accepted for symmetry with the other models and not needed.
        """
        tgt = JointsTarget.coerce(target)
        p = self.profile
        if isinstance(current, Mapping):
            missing = [n for n in p.names if n not in current]
            if missing:
                raise JointTargetError(f"current: no position for joint {missing[0]!r}")
            cur = [float(current[n]) for n in p.names]
        else:
            cur = [float(x) for x in current]
            if len(cur) != len(p.joints):
                raise JointTargetError(f"current: {len(cur)} positions for {len(p.joints)} joints")
        index = {n: i for i, n in enumerate(tgt.name)}
        dt = tgt.dt
        goals: list[float] = []
        speeds: list[float] = []
        for joint, c in zip(p.joints, cur):
            i = index.get(joint.name)
            if i is None:
                wanted = c
            else:
                wanted = c + weight_delta(tgt.delta[i], c, tgt.position[i], p.damp_away, p.amplify_toward)
            g = clamp_joint(c, wanted, joint, dt)
            goals.append(g)
            speeds.append(min(max(abs(g - c) / dt, MIN_VELOCITY), joint.max_speed))
        return JointsCommand(name=p.names, position=tuple(goals), velocity=tuple(speeds))
