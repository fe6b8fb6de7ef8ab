"""Differential-drive kinematic model (iRobot Create, seed 000; docs/ALGORITHMS.md §2.1).

Seed 000 found that copying the matcher's output onto a Create fails (it cannot move sideways and accelerates
slowly), and split the wanted motion in two, both expressed as robot commands ``(v, omega)``:

* low frequency (localisation): drive along one arc to the world pose the follower should have now, i.e. the
  leader's live pose composed with the target's ``rel`` (`low_frequency_command`);
* high frequency (texture): reproduce the target's ``delta`` over its ``dt`` (`high_frequency_command`);

then blend them, 70% high and 30% low by default (`blend`), and clamp to what the body can do
(`clamp_to_profile`).

How the two are mixed is the profile's ``blend``, a name of ``BLEND`` (profiles.py):

* ``average`` (seed 000, word for word): the weighted average of the two commands. Near its goal the low
  command is small, so the average also scales the texture down to 70%: a weave, a wiggle or a turn toward the
  person comes out at 70% of its size, and a goal that jumps with every patch switch drags the robot about.
* ``correction`` (ours, the seed's intuition made exact: "movements already directed toward the target are
  generally unchanged"): the low command is the texture *plus* a correction toward the goal
  (`localisation_correction`), which fades in beyond ``deadband_m``, and a turn of ``look_gain`` rad/s per rad
  of `look_error` (the leader should appear where the teacher saw it); the blend then gives the texture
  untouched plus 30% of the correction. It keeps the styles much closer to their demonstrations (``sbd bench
  style``; the figures in README.md, "How the Create keeps a style").

`DiffDriveModel` does the whole chain for one robot and remembers its last command for the acceleration limit. Everything here is pure: poses are ``(x, y, theta)`` tuples in metres and radians,
time is passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from common.diff_drive import body_command, clamp_wheels, wheel_speeds
from common.geometry import Pose, compose, relative, wrap_angle

from .profiles import BLEND, DiffDriveProfile

Command = tuple[float, float]

_EPS = 1e-9


class TargetError(ValueError):
    """A planar target is malformed; the message names the field."""


# ------------------------------------------------------------------------------------------- the two halves


def arc_to_point(dx: float, dy: float, horizon_s: float, allow_reverse: bool = True) -> Command:
    """Command that reaches the point ``(dx, dy)`` (robot frame) along one arc in ``horizon_s`` seconds.

    The arc is tangent to the current heading: curvature ``k = 2·dy / (dx² + dy²)``, turn ``θ = 2·atan2(dy, dx)``,
    length ``s = θ / k`` (``dx`` when ``dy = 0``); ``v = s / T``, ``omega = k·v``. Backwards, the same circle is
    driven the other way round (the mirrored arc, turn ``2·atan2(dy, -dx)``); with ``allow_reverse`` the shorter
    of the two is taken, which is the reverse one exactly when the point is behind (``dx < 0``).

    Without reverse, a point behind (``dx < 0``) would need more than half a circle, of a radius that grows
    without bound as the point nears the line straight behind; instead the robot turns on the spot at the arc's
    own turn rate ``θ / T`` (toward the side the point lies on, left when straight behind) until the point is
    beside it, where the arc takes over with the same turn rate.
    """
    if not horizon_s > 0.0:
        raise ValueError(f"horizon_s must be > 0, got {horizon_s!r}")
    d2 = dx * dx + dy * dy
    if d2 < _EPS * _EPS:
        return (0.0, 0.0)
    if dx < 0.0 and not allow_reverse:
        theta = 2.0 * math.atan2(dy, dx) if dy != 0.0 else 2.0 * math.pi
        return (0.0, theta / horizon_s)
    reverse = dx < 0.0
    if abs(dy) < _EPS:
        return (dx / horizon_s, 0.0)
    k = 2.0 * dy / d2
    if reverse:
        theta = 2.0 * math.atan2(dy, -dx)  # turn along the mirrored arc, same sign as dy
        s = -theta / k  # negative: driven backwards
    else:
        theta = 2.0 * math.atan2(dy, dx)
        s = theta / k
    v = s / horizon_s
    return (v, k * v)


def low_frequency_command(
    robot_pose: Sequence[float],
    leader_pose: Sequence[float],
    rel: Sequence[float],
    horizon_s: float,
    allow_reverse: bool = True,
    deadband_m: float = 0.0,
) -> Command:
    """Localisation: arc to where the follower should be now, ``leader_pose ⊕ rel``, seen from the robot; no
    command at all within ``deadband_m`` of it."""
    gx, gy = goal_seen_from(robot_pose, leader_pose, rel)
    if math.hypot(gx, gy) < deadband_m:
        return (0.0, 0.0)
    return arc_to_point(gx, gy, horizon_s, allow_reverse)


def goal_seen_from(robot_pose: Sequence[float], leader_pose: Sequence[float], rel: Sequence[float]) \
        -> tuple[float, float]:
    """Where the follower should be now, ``leader_pose ⊕ rel``, in the robot's frame."""
    gx, gy, _ = relative(robot_pose, compose(leader_pose, rel))
    return gx, gy


def localisation_correction(
    robot_pose: Sequence[float],
    leader_pose: Sequence[float],
    rel: Sequence[float],
    horizon_s: float,
    allow_reverse: bool = True,
    deadband_m: float = 0.0,
) -> Command:
    """The ``correction`` blend's pull toward ``leader_pose ⊕ rel``: the arc command to it, scaled by
    ``(e - deadband_m) / e`` for a goal ``e`` metres away, zero within the deadband. It fades in instead of
    switching on: a goal that wanders around the deadband's edge does not jerk the robot."""
    gx, gy = goal_seen_from(robot_pose, leader_pose, rel)
    e = math.hypot(gx, gy)
    if e <= deadband_m:
        return (0.0, 0.0)
    v, omega = arc_to_point(gx, gy, horizon_s, allow_reverse)
    k = (e - deadband_m) / e
    return (v * k, omega * k)


def look_error(robot_pose: Sequence[float], leader_pose: Sequence[float], rel: Sequence[float],
               min_range_m: float = 0.1) -> float:
    """Bearing of the leader seen from the robot minus its bearing seen from the follower at ``rel`` (rad): how
    far the robot must turn (left positive) for the leader to appear where the teacher saw it. 0 when either is
    within ``min_range_m``, where a bearing means nothing. Unlike the goal's position, this holds when the robot
    stands elsewhere than the teacher did: a polite robot 0.5 m off its spot still faces the person."""
    wx, wy, _ = relative(rel, (0.0, 0.0, 0.0))  # the leader in the follower's frame at the matched frame
    hx, hy, _ = relative(robot_pose, leader_pose)  # the leader in the robot's frame now
    if math.hypot(wx, wy) < min_range_m or math.hypot(hx, hy) < min_range_m:
        return 0.0
    return wrap_angle(math.atan2(hy, hx) - math.atan2(wy, wx))


def high_frequency_command(delta: Sequence[float], dt: float) -> Command:
    """Texture: the constant ``(v, omega)`` that best reproduces ``delta = (dx, dy, dθ)`` over ``dt``.

    A unicycle holding ``(v, omega)`` for ``dt`` turns by exactly ``omega·dt`` and moves by ``s·u(φ)``, with
    ``φ = omega·dt``, arc length ``s = v·dt`` and ``u(φ) = (sin φ / φ, (1 - cos φ) / φ)`` (→ ``(1, 0)`` as
    ``φ → 0``). The choice made here: reproduce the turn exactly, ``omega = dθ / dt``, and take the arc length
    that puts the end point nearest ``(dx, dy)`` in the least-squares sense, ``s = (d·u) / (u·u)``; then
    ``v = s / dt``. A delta the robot can really perform (no sideways slip) is reproduced exactly; a sideways
    component, which no command can produce, is dropped.
    """
    if not dt > 0.0:
        raise ValueError(f"dt must be > 0, got {dt!r}")
    dx, dy, dth = delta
    phi = dth
    if abs(phi) < 1e-6:
        ux, uy = 1.0 - phi * phi / 6.0, phi / 2.0
    else:
        ux, uy = math.sin(phi) / phi, (1.0 - math.cos(phi)) / phi
    s = (dx * ux + dy * uy) / (ux * ux + uy * uy)
    return (s / dt, dth / dt)


def blend(high: Sequence[float], low: Sequence[float], ratio_high: float) -> Command:
    """Weighted average in ``(v, omega)`` (not in turning radius: a straight line has an infinite one)."""
    if not 0.0 <= ratio_high <= 1.0:
        raise ValueError(f"ratio_high must be within [0, 1], got {ratio_high!r}")
    r = ratio_high
    return (r * high[0] + (1.0 - r) * low[0], r * high[1] + (1.0 - r) * low[1])


# ------------------------------------------------------------------------------------------------- clamping


def clamp_to_profile(
    v: float,
    omega: float,
    profile: DiffDriveProfile,
    prev_cmd: Sequence[float] | None = None,
    dt: float = 0.0,
) -> Command:
    """Make a command the robot can perform.

    1. Without ``allow_reverse`` a negative ``v`` becomes 0 (turning on the spot stays allowed).
    2. Wheel speeds within ``±max_wheel_speed``, scaling ``v`` and ``omega`` together (curvature preserved).
    3. With ``prev_cmd``: no wheel changes speed by more than ``max_accel·dt``; the change of both wheels is
       scaled by one factor, so the command moves straight (in wheel space) from the previous one toward the
       wanted one. ``dt <= 0`` allows no change at all.
    """
    if not (math.isfinite(v) and math.isfinite(omega)):
        raise ValueError(f"command must be finite, got v={v!r}, omega={omega!r}")
    b = profile.wheel_base
    if not profile.allow_reverse and v < 0.0:
        v = 0.0
    v, omega = clamp_wheels(v, omega, b, profile.max_wheel_speed)
    if prev_cmd is None:
        return (v, omega)
    pv, pw = clamp_wheels(float(prev_cmd[0]), float(prev_cmd[1]), b, profile.max_wheel_speed)
    pl, pr = wheel_speeds(pv, pw, b)
    left, right = wheel_speeds(v, omega, b)
    dl, dr = left - pl, right - pr
    step = profile.max_accel * max(dt, 0.0)
    peak = max(abs(dl), abs(dr))
    if peak > step:
        scale = step / peak
        left, right = pl + dl * scale, pr + dr * scale
    return body_command((left, right), b)


# ---------------------------------------------------------------------------------------------------- model


@dataclass(frozen=True)
class PlanarTarget:
    """The parts of a planar `target/<robot>` message the model uses (docs/WIRE.md §4.1)."""

    rel: Pose  # where the follower stood relative to the leader, in the leader's frame
    delta: Pose  # how the follower moved during the next tick, in its own frame at the start of the tick
    dt: float  # s the delta took

    @classmethod
    def of_message(cls, msg: dict) -> PlanarTarget:
        """A ``target/<robot>`` map that its schema validated (``common.messages``: ``rel`` and ``delta`` three
        finite floats, ``dt`` a finite float > 0), taken without checking it again (once per command)."""
        return cls(rel=tuple(msg["rel"]), delta=tuple(msg["delta"]), dt=msg["dt"])  # type: ignore[arg-type]

    @classmethod
    def coerce(cls, target: Any) -> PlanarTarget:
        """Accept a `PlanarTarget`, a decoded message mapping, or any object with ``rel``/``delta``/``dt``."""
        if isinstance(target, PlanarTarget):
            return target

        def get(name: str) -> Any:
            if isinstance(target, dict) or hasattr(target, "keys"):
                if name not in target:
                    raise TargetError(f"{name}: missing")
                return target[name]
            if not hasattr(target, name):
                raise TargetError(f"{name}: missing")
            return getattr(target, name)

        def triple(name: str) -> Pose:
            value = get(name)
            try:
                vals = tuple(float(x) for x in value)
            except (TypeError, ValueError):
                raise TargetError(f"{name}: expected 3 numbers") from None
            if len(vals) != 3:
                raise TargetError(f"{name}: expected 3 numbers, got {len(vals)}")
            if not all(math.isfinite(x) for x in vals):
                raise TargetError(f"{name}: must be finite")
            return vals  # type: ignore[return-value]

        rel, delta = triple("rel"), triple("delta")
        try:
            dt = float(get("dt"))
        except (TypeError, ValueError):
            raise TargetError("dt: expected a number") from None
        if not (math.isfinite(dt) and dt > 0.0):
            raise TargetError(f"dt: must be finite and > 0, got {dt!r}")
        return cls(rel=rel, delta=delta, dt=dt)


#: The low-frequency half of a blend: (texture command, robot pose, leader pose, target rel, profile) -> command
#: the body can perform. ``BLEND`` (profiles.py) names them.
LowCommand = Callable[[Command, Sequence[float], Sequence[float], Sequence[float], DiffDriveProfile], Command]


def average_low(high: Command, robot_pose: Sequence[float], leader_pose: Sequence[float], rel: Sequence[float],
                p: DiffDriveProfile) -> Command:
    """Seed 000's blend: the arc to the goal, averaged with the texture."""
    return clamp_wheels(*low_frequency_command(robot_pose, leader_pose, rel, p.horizon_s, p.allow_reverse,
                                               p.deadband_m), p.wheel_base, p.max_wheel_speed)


def correction_low(high: Command, robot_pose: Sequence[float], leader_pose: Sequence[float], rel: Sequence[float],
                   p: DiffDriveProfile) -> Command:
    """Ours: the texture plus a correction toward the goal and a turn toward where the leader should appear."""
    cv, cw = localisation_correction(robot_pose, leader_pose, rel, p.horizon_s, p.allow_reverse, p.deadband_m)
    cw += p.look_gain * look_error(robot_pose, leader_pose, rel)
    return clamp_wheels(high[0] + cv, high[1] + cw, p.wheel_base, p.max_wheel_speed)


class DiffDriveModel:
    """Turns planar targets into drive commands for one robot, seed 000's blend.

    ``command`` keeps the last command it returned and the time it did, for the acceleration limit. After a gap
    of ``stale_after_s`` or more (default 0.25 s, the device watchdog: the robot has stopped by then) the previous
    command is taken as zero. Call `reset` when the robot was stopped by other means (mode change, stop command).
    """

    Profile = DiffDriveProfile

    def __init__(
        self, profile: DiffDriveProfile, ratio_high: float | None = None, stale_after_s: float = 0.25
    ) -> None:
        self.profile = profile
        self.ratio_high = profile.blend_high if ratio_high is None else float(ratio_high)
        if not 0.0 <= self.ratio_high <= 1.0:
            raise ValueError(f"ratio_high must be within [0, 1], got {ratio_high!r}")
        self.stale_after_s = stale_after_s  # s; the device watchdog of docs/WIRE.md §4.2
        self._last_cmd: Command = (0.0, 0.0)
        self._last_t: float | None = None
        self.last_low: Command = (0.0, 0.0)  # last localisation command, for telemetry
        self.last_high: Command = (0.0, 0.0)  # last texture command, for telemetry
        self._low: LowCommand = BLEND.get(profile.blend)

    @property
    def last_command(self) -> Command:
        return self._last_cmd

    def reset(self) -> None:
        """Forget the last command: the robot is standing still."""
        self._last_cmd = (0.0, 0.0)
        self._last_t = None

    def command(
        self, target: Any, robot_pose: Sequence[float], leader_pose: Sequence[float], now: float
    ) -> Command:
        """The drive command ``(v, omega)`` for this tick."""
        tgt = PlanarTarget.coerce(target)
        p = self.profile
        # each command is first made one the body can perform (curvature kept), so that the blend mixes two
        # feasible motions: unclamped, a far-away goal gives a low-frequency speed of metres per second that
        # swamps the texture whatever the ratio
        high = clamp_wheels(*high_frequency_command(tgt.delta, tgt.dt), p.wheel_base, p.max_wheel_speed)
        low = self._low(high, robot_pose, leader_pose, tgt.rel, p)
        self.last_high, self.last_low = high, low
        v, omega = blend(high, low, self.ratio_high)
        if self._last_t is None or now - self._last_t >= self.stale_after_s:
            prev: Command = (0.0, 0.0)
            dt = tgt.dt
        else:
            prev = self._last_cmd
            dt = now - self._last_t
        cmd = clamp_to_profile(v, omega, p, prev, dt)
        self._last_cmd = cmd
        self._last_t = now
        return cmd
