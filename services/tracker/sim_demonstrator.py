"""A scripted teacher pushing seed 000's broomstick robot (an iRobot Create) around a walking person in a style.

``Demonstrator(style, config, seed).step(dt, leader_pose) -> robot pose`` reacts to the live leader pose given at
each step. Each style is a small controller (with seeded randomness, so demonstrations are not periodic) that asks
for a forward speed and a turn rate; the Create's body then limits them, as the broomstick does for a person:

- differential drive: no sideways motion; the pose moves along exact arcs;
- each wheel's speed |v ± omega·b/2| <= 0.5 m/s (wheel base b = 0.26 m) and changes by at most 1 m/s² · dt
  (the Create's body, ``bodies/create.toml``);
- the arena: the robot brakes in time (planned at ``brake_decel``) to stop ``wall_clearance`` from a wall, and
  steers away from walls it is heading into.

Styles (seed 000's design critique names them; the figures are our choices):

- ``polite``: follows about 1.0-1.2 m behind the person, slowly (<= 0.28-0.35 m/s), facing them; stops when the
  person stops (gives way if they stop right next to it) and waits a polite beat before following again; backs off
  slowly when the person comes toward it.
- ``stalker``: keeps its distance (aims at 2.8-3.2 m, ends up nearer: the person walks toward it);
  freezes while the person faces it (within 35-50°; slinks back if they come closer than 1.8 m); creeps closer
  (down to 2.1-2.4 m) while the person's back is turned; hesitates now and then.
- ``happy``: comes fast (0.5 m/s), wiggles (a 0.8-1.4 Hz turn-rate oscillation), circles the person at 0.7-0.95 m,
  now and then changing direction or dancing on the spot.
- ``burglar``: attacks: snaps round to aim, charges straight at full speed, stops hard at ~0.5 m, backs off fast
  (0.42-0.5 m/s) to 2.3-3.2 m, freezes 0.6-2 s, repeats; with feints (a charge broken off). Jerky.

Each style also presses the teaching box's action buttons at a situation of the person (``STYLE_CUES``,
``common.actions``): the polite teacher says ``happy`` when the person stops to talk, the stalker ``sad`` when
its prey sets off again, the happy one ``happy`` whenever the person sets off, the burglar ``sad`` when its victim
stands still (nothing left to chase). ``mirror_target`` is the teacher as a live target for a robot that imitates
it (the wizard of oz of seed 001: docs/WIRE.md §10).

``STYLE_RANGES`` holds the ranges of each style's signature (``common.fidelity.summary``) that the tests check; the
measured signatures, and how well the styles are told apart, are in docs/ALGORITHMS.md §4.2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Protocol

import numpy as np

from bodies import DiffDriveBody, load_body
from common.actions import Cue
from common.diff_drive import body_command, wheel_speeds
from common.geometry import integrate_arc, relative, wrap_angle
from services.tracker.sim_walker import Arena, Pose, SimWalker, Walker, check_dt, make_rng

_CREATE = load_body("create")

# Documented signature ranges per style: {summary key: (low, high)}; see the module docstring.
STYLE_RANGES: dict[str, dict[str, tuple[float, float]]] = {
    "polite": {"mean_distance": (1.2, 2.4), "mean_speed": (0.06, 0.22), "still_share": (0.2, 0.75),
               "mean_turn_rate": (0.1, 0.4)},
    "stalker": {"mean_distance": (1.9, 3.3), "mean_speed": (0.09, 0.24), "still_share": (0.1, 0.5),
                "mean_turn_rate": (0.05, 0.3)},
    "happy": {"mean_distance": (1.0, 2.0), "mean_speed": (0.28, 0.45), "still_share": (0.0, 0.25),
              "mean_turn_rate": (0.45, 1.0)},
    "burglar": {"mean_distance": (1.1, 2.4), "mean_speed": (0.28, 0.44), "still_share": (0.04, 0.25),
                "mean_turn_rate": (0.08, 0.4)},
}


class UnknownStyleError(ValueError):
    """The style name is not in the registry; the message lists the known ones."""


class DemonstratorConfigError(ValueError):
    """A demonstrator setting or input is invalid; the message names the field."""


@dataclass(frozen=True)
class DemonstratorConfig:
    """Settings of ``Demonstrator``."""

    arena: Arena = field(default_factory=Arena)  # the floor; 6×6 m, our choice (same as the walker's)
    drive: DiffDriveBody = _CREATE  # the Create's wheels and limits
    robot_radius: float = _CREATE.radius  # m, the Create's disc (bodies/create.toml)
    wall_clearance: float = 0.35  # m from a wall at which the centre must be able to stop; our choice
    wall_turn_band: float = 0.6  # m: heading into a wall closer than clearance + this steers away; our choice
    brake_decel: float = 0.8  # m/s², deceleration braking is planned with (below max_accel); our choice
    leader_speed_tau: float = 0.3  # s, low-pass time constant of the leader-speed estimate; our choice
    leader_still_speed: float = 0.12  # m/s; a slower leader counts as stopped; our choice
    start: Pose | None = None  # robot start pose; None: seeded, start_distance from the first leader pose
    start_distance: tuple[float, float] = (1.5, 3.0)  # m, range of the random start distance; our choice

    def __post_init__(self) -> None:
        for name in ("robot_radius", "brake_decel", "leader_speed_tau", "leader_still_speed"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise DemonstratorConfigError(f"{name}: expected a positive number, got {v!r}")
        for name in ("wall_clearance", "wall_turn_band"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise DemonstratorConfigError(f"{name}: expected a number >= 0, got {v!r}")
        lo, hi = self.start_distance
        if not (0 < lo <= hi):
            raise DemonstratorConfigError(f"start_distance: expected 0 < low <= high, got {self.start_distance!r}")
        if self.start is not None:
            _check_pose("start", self.start)


def _check_pose(name: str, pose: object) -> Pose:
    try:
        x, y, th = (float(v) for v in pose)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise DemonstratorConfigError(f"{name}: expected (x, y, theta), got {pose!r}") from None
    if not all(math.isfinite(v) for v in (x, y, th)):
        raise DemonstratorConfigError(f"{name}: non-finite value in {pose!r}")
    return (x, y, th)


@dataclass(frozen=True)
class Observation:
    """What a style controller sees at one step."""

    t: float  # s since the demonstration started
    dt: float  # s, this step
    robot: Pose  # robot pose (world)
    leader: Pose  # leader pose (world)
    distance: float  # m, robot to leader
    bearing: float  # rad, leader direction in the robot frame, (-pi, pi]
    facing: float  # cos of the angle between the leader's heading and the leader->robot direction
    leader_speed: float  # m/s, low-passed
    leader_still: bool  # leader_speed below the config's leader_still_speed
    speed: float  # m/s, the robot's current forward speed
    omega: float  # rad/s, the robot's current turn rate


class StyleController(Protocol):
    """One style: turns an observation into a wanted (forward speed m/s, turn rate rad/s)."""

    def command(self, obs: Observation) -> tuple[float, float]: ...


def _clip(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else hi if v > hi else v


class _OU:
    """A slowly wandering random value (Ornstein-Uhlenbeck), for non-periodic style parameters."""

    def __init__(self, rng: np.random.Generator, mean: float, sigma: float, tau: float) -> None:
        self.rng, self.mean, self.sigma, self.tau = rng, mean, sigma, tau
        self.value = mean

    def step(self, dt: float) -> float:
        if dt > 0:
            a = math.exp(-dt / self.tau)
            self.value = self.mean + a * (self.value - self.mean) + self.sigma * math.sqrt(1 - a * a) * float(
                self.rng.standard_normal())
        return self.value


class Polite:
    """Follows ~1.2 m behind, slowly; stops when the person stops."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.follow = _OU(rng, float(rng.uniform(0.95, 1.15)), 0.08, 4.0)  # m, wanted distance
        self.vmax = float(rng.uniform(0.28, 0.35))  # m/s, its top speed
        self.wait = 0.0  # s left before moving after the person starts again
        self.was_still = False

    def command(self, o: Observation) -> tuple[float, float]:
        follow = self.follow.step(o.dt)
        face = _clip(1.5 * o.bearing, -0.8, 0.8)
        if o.leader_still:
            self.was_still = True
            v = -0.08 if o.distance < 0.75 else 0.0  # gives way if the person stopped right next to it
            w = _clip(0.8 * o.bearing, -0.5, 0.5) if abs(o.bearing) > 0.35 else 0.0
            return v, w
        if self.was_still:  # the person walks on: a polite beat before following
            self.was_still = False
            self.wait = float(self.rng.uniform(0.3, 1.0))
        if self.wait > 0:
            self.wait -= o.dt
            return 0.0, face
        err = o.distance - follow
        if err < -0.35:  # the person comes toward it: make room, slowly
            return max(0.5 * (err + 0.35), -0.12), face
        ahead = max(math.cos(o.bearing), 0.0) ** 2
        return _clip(0.8 * err, 0.0, self.vmax) * ahead, face


class Stalker:
    """Keeps ~2.5 m; freezes when faced; creeps closer behind the person's back."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.keep = float(rng.uniform(2.8, 3.2))  # m, usual distance
        self.closest = float(rng.uniform(2.1, 2.4))  # m, closest creep
        self.face_cos = math.cos(math.radians(float(rng.uniform(35.0, 50.0))))  # faced within this angle: freeze
        self.creep = float(rng.uniform(0.12, 0.18))  # m/s, creeping speed
        self.chase = float(rng.uniform(0.3, 0.4))  # m/s, when falling far behind
        self.target = self.keep
        self.hesitate = 0.0

    def command(self, o: Observation) -> tuple[float, float]:
        if o.facing > self.face_cos:  # seen: freeze (slink back if the person comes too close), then keep off
            self.target = self.keep
            return (-0.25 if o.distance < 1.8 else 0.0), 0.0
        if self.hesitate > 0:
            self.hesitate -= o.dt
            return 0.0, 0.0
        if float(self.rng.uniform()) < 0.15 * o.dt:  # ~ every 7 s
            self.hesitate = float(self.rng.uniform(0.5, 1.5))
        back_turned = o.facing < -0.3
        if back_turned:
            self.target = max(self.closest, self.target - 0.15 * o.dt)
        else:
            self.target = min(self.keep, self.target + 0.1 * o.dt)
        err = o.distance - self.target
        if err > 0:
            v = min(0.6 * err, self.creep if (back_turned and err < 0.6) else self.chase)
            v *= max(math.cos(o.bearing), 0.0)
        else:
            v = max(0.5 * err, -0.25)
        return v, _clip(1.2 * o.bearing, -0.7, 0.7)


class Happy:
    """Comes fast, wiggles, circles the person."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.radius = float(rng.uniform(0.7, 0.95))  # m, circling radius
        self.orbit_speed = float(rng.uniform(0.35, 0.45))  # m/s
        self.wig_f = float(rng.uniform(0.8, 1.4))  # Hz, wiggle frequency
        self.wig_a = float(rng.uniform(0.8, 1.3))  # rad/s, wiggle amplitude
        self.wig_phase = float(rng.uniform(0, 2 * math.pi))
        self.state = "approach"
        self.left = 0.0
        self.dir = 1.0

    def _wiggle(self, t: float) -> float:
        return self.wig_a * math.sin(2 * math.pi * self.wig_f * t + self.wig_phase)

    def _start_orbit(self) -> None:
        self.state = "orbit"
        self.dir = 1.0 if float(self.rng.uniform()) < 0.5 else -1.0
        self.left = float(self.rng.uniform(3.0, 8.0))

    def command(self, o: Observation) -> tuple[float, float]:
        wig = self._wiggle(o.t)
        if self.state != "approach" and o.distance > self.radius + 1.0:
            self.state = "approach"
        if self.state == "approach":
            if o.distance < self.radius + 0.25:
                self._start_orbit()
            else:
                return 0.5 * max(math.cos(o.bearing), 0.2), _clip(3.0 * o.bearing, -2.5, 2.5) + wig
        self.left -= o.dt
        if self.state == "orbit":
            if self.left <= 0:
                if float(self.rng.uniform()) < 0.5:
                    self.state, self.left = "dance", float(self.rng.uniform(1.0, 2.5))
                else:
                    self._start_orbit()
            lx, ly, _ = o.leader
            rx, ry, rth = o.robot
            phi = math.atan2(ry - ly, rx - lx)
            inward = _clip(1.2 * (o.distance - self.radius), -0.8, 0.8)
            want = phi + self.dir * (math.pi / 2 + inward)
            w = _clip(3.0 * float(wrap_angle(want - rth)), -2.5, 2.5) + 0.6 * wig
            return self.orbit_speed, w
        # dance on the spot, facing the person
        if self.left <= 0:
            self._start_orbit()
        return 0.08 + 0.08 * math.sin(2 * math.pi * 1.1 * o.t), _clip(2.0 * o.bearing, -1.0, 1.0) + 1.6 * wig


class Burglar:
    """Attacks: aim, charge straight, stop hard, back off fast, freeze, repeat; with feints."""

    def __init__(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.state = "aim"
        self.left = 1.5
        self.strike = 0.65
        self.back_to = 2.0
        self.back_speed = 0.45

    def _go(self, state: str, left: float) -> None:
        self.state, self.left = state, left

    def command(self, o: Observation) -> tuple[float, float]:
        r = self.rng
        self.left -= o.dt
        if self.state == "aim":
            if abs(o.bearing) < 0.15 or self.left <= 0:
                self.strike = float(r.uniform(0.45, 0.6))
                self._go("charge", 5.0)
            else:
                return 0.0, _clip(5.0 * o.bearing, -3.5, 3.5)
        if self.state == "charge":
            if o.distance < self.strike:
                self._go("hit", float(r.uniform(0.2, 0.6)))
            elif self.left <= 0 or float(r.uniform()) < 0.3 * o.dt:  # gave up, or a feint
                self._go("pause", float(r.uniform(0.25, 0.6)))
            else:
                return 0.5, _clip(2.5 * o.bearing, -1.5, 1.5)
        if self.state == "hit":
            if self.left <= 0:
                self.back_to = float(r.uniform(2.3, 3.2))
                self.back_speed = float(r.uniform(0.42, 0.5))
                self._go("retreat", 4.0)
            else:
                return 0.0, 0.0
        if self.state == "retreat":
            if o.distance > self.back_to or self.left <= 0:
                self._go("pause", float(r.uniform(0.6, 2.0)))
            else:
                return -self.back_speed, _clip(2.0 * o.bearing, -1.5, 1.5)
        # pause: frozen
        if self.left <= 0:
            self._go("aim", 1.5)
        return 0.0, 0.0


STYLES: dict[str, Callable[[np.random.Generator], StyleController]] = {
    "polite": Polite,
    "stalker": Stalker,
    "happy": Happy,
    "burglar": Burglar,
}


# When each style presses an action (our choices; see the module docstring).
STYLE_CUES: dict[str, tuple[Cue, ...]] = {
    "polite": (Cue("happy", "stops"),),
    "stalker": (Cue("sad", "starts"),),
    "happy": (Cue("happy", "starts"),),
    "burglar": (Cue("sad", "stops"),),
}


def mirror_target(leader_id: str, leader: Pose, before: Pose, after: Pose, dt: float, frame: int,
                  now: float) -> dict:
    """A planar target (docs/WIRE.md §4.1) that puts a robot where the teacher is now: ``rel`` the teacher
    relative to the leader, ``delta`` its motion over the last ``dt`` (``before`` → ``after``) in its frame at
    ``before`` — what the matcher would take from a recording, taken live."""
    return {"t": now, "kind": "planar", "leader": leader_id, "rel": list(relative(leader, after)),
            "delta": list(relative(before, after)), "dt": dt, "dataset": "imitate", "frame": frame, "cost": 0.0}


def make_style(name: str, rng: np.random.Generator) -> StyleController:
    """The controller for style ``name``; ``UnknownStyleError`` lists the known styles otherwise."""
    try:
        factory = STYLES[name]
    except (KeyError, TypeError):
        raise UnknownStyleError(f"style: unknown style {name!r} (known: {', '.join(sorted(STYLES))})") from None
    return factory(rng)


class Demonstrator:
    """A teacher pushing the broomstick robot in ``style``; ``step(dt, leader_pose)`` returns the robot's pose
    after ``dt`` seconds. ``last_command`` is the (v m/s, omega rad/s) the robot drove during the last step."""

    def __init__(self, style: str, config: DemonstratorConfig | None = None,
                 seed: int | np.random.Generator | np.random.SeedSequence | None = 0) -> None:
        self.config = config or DemonstratorConfig()
        self._rng = make_rng(seed)
        self.style = style
        self.controller = make_style(style, self._rng)
        self._pose: Pose | None = _check_pose("start", self.config.start) if self.config.start is not None else None
        self._wl = 0.0
        self._wr = 0.0
        self._t = 0.0
        self._prev_leader: Pose | None = None
        self._leader_speed = 0.0
        self.last_command: tuple[float, float] = (0.0, 0.0)

    @property
    def t(self) -> float:
        return self._t

    @property
    def pose(self) -> Pose | None:
        """The robot pose, or None before the first step when no start pose was configured."""
        return self._pose

    @property
    def wheel_speeds(self) -> tuple[float, float]:
        """(left, right) wheel speeds in m/s during the last step."""
        return (self._wl, self._wr)

    def _initial_pose(self, leader: Pose) -> Pose:
        c = self.config
        lo, hi = c.start_distance
        margin = c.wall_clearance + 0.1
        for _ in range(100):
            d = float(self._rng.uniform(lo, hi))
            a = float(self._rng.uniform(-math.pi, math.pi))
            x, y = leader[0] + d * math.cos(a), leader[1] + d * math.sin(a)
            if c.arena.contains(x, y, margin):
                return (x, y, float(wrap_angle(a + math.pi)))
        ar = c.arena
        x, y = 0.5 * (ar.x_min + ar.x_max), 0.5 * (ar.y_min + ar.y_max)
        return (x, y, math.atan2(leader[1] - y, leader[0] - x))

    def _observe(self, dt: float, leader: Pose) -> Observation:
        c = self.config
        if self._prev_leader is not None and dt > 0:
            raw = math.hypot(leader[0] - self._prev_leader[0], leader[1] - self._prev_leader[1]) / dt
            self._leader_speed += dt / (c.leader_speed_tau + dt) * (raw - self._leader_speed)
        self._prev_leader = leader
        assert self._pose is not None
        x, y, th = self._pose
        dx, dy = leader[0] - x, leader[1] - y
        dist = math.hypot(dx, dy)
        bearing = float(wrap_angle(math.atan2(dy, dx) - th))
        facing = (-dx * math.cos(leader[2]) - dy * math.sin(leader[2])) / dist if dist > 1e-9 else 0.0
        v, w = body_command((self._wl, self._wr), c.drive.wheel_base)
        return Observation(t=self._t, dt=dt, robot=self._pose, leader=leader, distance=dist, bearing=bearing,
                           facing=facing, leader_speed=self._leader_speed,
                           leader_still=self._leader_speed < c.leader_still_speed,
                           speed=v, omega=w)

    def _limit(self, v: float, w: float, dt: float) -> tuple[float, float]:
        """Apply the walls and the Create's wheel limits; returns the new (left, right) wheel speeds."""
        c, d = self.config, self.config.drive
        assert self._pose is not None
        x, y, th = self._pose
        b, vmax, acc = d.wheel_base, d.max_wheel_speed, d.max_accel
        v = float(v) if math.isfinite(v) else 0.0
        w = float(w) if math.isfinite(w) else 0.0
        ar = c.arena
        df = ar.ray_distance(x, y, th, c.wall_clearance)
        db = ar.ray_distance(x, y, th + math.pi, c.wall_clearance)
        band = c.wall_turn_band
        if band > 0:  # steer away from a wall ahead (or behind, when reversing)
            centre = math.atan2(0.5 * (ar.y_min + ar.y_max) - y, 0.5 * (ar.x_min + ar.x_max) - x)
            if v > 0 and df < band:
                w += 2.0 * (1.0 - df / band) * math.copysign(1.0, float(wrap_angle(centre - th)))
            elif v < 0 and db < band:
                w += 2.0 * (1.0 - db / band) * math.copysign(1.0, float(wrap_angle(centre - th - math.pi)))
        vl, vr = wheel_speeds(v, w, b)
        s = max(abs(vl), abs(vr)) / vmax
        if s > 1.0:  # keep the curvature, slow down
            vl, vr = vl / s, vr / s
        v, w = body_command((vl, vr), b)
        v = _clip(v, -math.sqrt(2 * c.brake_decel * db), math.sqrt(2 * c.brake_decel * df))
        vl, vr = wheel_speeds(v, w, b)
        step = acc * dt
        wl = self._wl + _clip(vl - self._wl, -step, step)
        wr = self._wr + _clip(vr - self._wr, -step, step)
        return (_clip(wl, -vmax, vmax), _clip(wr, -vmax, vmax))

    def step(self, dt: float, leader_pose: Pose) -> Pose:
        """React to ``leader_pose`` (the person's pose now) and drive for ``dt`` seconds; returns the new pose."""
        dt = check_dt(dt)
        leader = _check_pose("leader_pose", leader_pose)
        if self._pose is None:
            self._pose = self._initial_pose(leader)
        obs = self._observe(dt, leader)
        if dt == 0:
            return self._pose
        v_want, w_want = self.controller.command(obs)
        self._wl, self._wr = self._limit(v_want, w_want, dt)
        v, w = body_command((self._wl, self._wr), self.config.drive.wheel_base)
        self.last_command = (v, w)
        self._pose = integrate_arc(self._pose, v, w, dt)
        self._t += dt
        return self._pose


def run_demonstration(style: str, duration: float = 60.0, rate: float = 40.0, seed: int = 0,
                      walker: Walker | None = None,
                      config: DemonstratorConfig | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Simulate a whole demonstration without real time: the walker (default: a ``SimWalker`` seeded from ``seed``)
    and the demonstrator step together at ``rate`` Hz for ``duration`` s. A ``SimWalker`` walks around the robot
    (``avoid`` = the robot's last pose).

    Returns ``(t, leader, robot)``: times (N,) in s after the start and N×3 poses, N = round(duration·rate).
    """
    if not (isinstance(rate, (int, float)) and math.isfinite(rate) and rate > 0):
        raise DemonstratorConfigError(f"rate: expected a positive number of Hz, got {rate!r}")
    if not (isinstance(duration, (int, float)) and math.isfinite(duration) and duration > 0):
        raise DemonstratorConfigError(f"duration: expected a positive number of seconds, got {duration!r}")
    walker_seed, demo_seed = np.random.SeedSequence(seed).spawn(2)
    person = walker if walker is not None else SimWalker(seed=walker_seed)
    demo = Demonstrator(style, config, seed=demo_seed)
    n = int(round(duration * rate))
    dt = 1.0 / rate
    t = np.arange(1, n + 1) * dt
    leader = np.empty((n, 3))
    robot = np.empty((n, 3))
    avoids = isinstance(person, SimWalker)
    for k in range(n):
        lp = person.step(dt, demo.pose) if avoids else person.step(dt)
        leader[k] = lp
        robot[k] = demo.step(dt, lp)
    return t, leader, robot
