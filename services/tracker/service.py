"""Simulated trackers on the bus: they publish what a real tracker would see.

- ``--source sim-walker --entity person [--path FILE]``: a person walking in the arena (``pose/person``).
- ``--source sim-demonstrator --style S --entity T --leader L``: a scripted teacher acting out a style with the
  broomstick robot around the live leader (``pose/T``); with ``--features joints`` a teacher moving the
  follower spine in reaction to the puppet (``joints/T``; styles mirror, counter, sway).
- ``--source sim-puppet --entity cat``: a leader puppet dancing to a beat (``joints/cat``).

A planar teacher presses its style's actions (``STYLE_CUES``: ``ui/event`` ``action``, which the matcher records
in ``record``). With ``--robot R`` its presses go to ``ui/event/R`` (that robot's training alone), and in
``imitate`` it puppets R live, seed 001's wizard of oz: ``target/R`` from its own motion every tick, and each
press straight to ``action/R``.

Each steps its simulation by exactly one period per tick, so a run is deterministic for a given ``--seed``
(given the same leader); a skipped tick is a skipped step, never a jump.
"""
from __future__ import annotations

from dataclasses import dataclass

from common.actions import CueDetector
from common.config import ConfigError, option
from common.service import Service
from services.tracker.options import TrackerOptions
from services.tracker.sim_dance_teacher import DANCE_STYLES, SimDanceTeacher, mirror_joints_target
from services.tracker.sim_demonstrator import STYLE_CUES, STYLES, Demonstrator, mirror_target
from services.tracker.sim_puppet import SimPuppet
from services.tracker.sim_walker import SimWalker, make_walker


@dataclass
class SimTrackerOptions(TrackerOptions):
    entity: str = option("person", "entity whose pose (or joints) this tracker publishes", id=True)
    rate: float = option(40.0, "publish rate, Hz (seed 000's motion capture ran at 40 Hz)", gt=0)
    seed: int = option(0, "seed of the simulation (same seed, same run)")


@dataclass
class WalkerOptions(SimTrackerOptions):
    path: str | None = option(None, "scripted path file (CSV t,x,y[,theta] or JSON); default: random waypoints")
    loop: bool = option(False, "repeat the scripted path")
    avoid: str | None = option(None, "entity the walker steps around (e.g. the robot)", id=True)


@dataclass
class DemonstratorOptions(SimTrackerOptions):
    entity: str = option("broom", "the teacher's entity (the broomstick robot, or the follower spine)", id=True)
    leader: str = option("person", "the entity the teacher reacts to", id=True)
    style: str = option("polite", "style: polite, stalker, happy, burglar (planar); mirror, counter, sway (joints)")
    features: str = option("planar", "what the teacher moves", choices=("planar", "joints"))
    robot: str | None = option(None, "the robot it teaches: presses on ui/event/<robot>, and in imitate it "
                                     "puppets the robot live (target/<robot>, action/<robot>)", id=True)

    def validate(self) -> None:
        super().validate()
        styles = STYLES if self.features == "planar" else DANCE_STYLES
        if self.style not in styles:
            raise ConfigError(f"option 'style': unknown {self.features} style {self.style!r}; "
                              f"known: {', '.join(styles)}")


@dataclass
class PuppetOptions(SimTrackerOptions):
    entity: str = option("cat", "the puppet's entity", id=True)


class _SimTracker(Service):
    name = "tracker"

    def __init__(self, options: SimTrackerOptions) -> None:
        self.rate_hz = options.rate
        super().__init__(options)
        self.dt = 1.0 / options.rate
        self.steps = 0

    def default_id(self) -> str:
        return self.options.entity

    def status(self) -> dict:
        return {"source": self.options.source, "entity": self.options.entity, "steps": self.steps}


class WalkerTracker(_SimTracker):
    """A simulated person (sim-walker)."""

    Options = WalkerOptions

    def __init__(self, options: WalkerOptions) -> None:
        super().__init__(options)
        try:
            self.walker = make_walker(options.path, seed=options.seed, loop=options.loop)
        except (OSError, ValueError) as exc:
            raise ConfigError(f"option 'path': {exc}") from None

    def setup(self) -> None:
        self.pub = self.publisher("pose", self.options.entity)
        self.obstacle = self.bus.latest("pose", self.options.avoid) if self.options.avoid else None

    def tick(self, now: float) -> None:
        avoid = None
        if self.obstacle is not None and (o := self.obstacle.fresh(0.25)) is not None:
            avoid = (o["x"], o["y"], o["theta"])
        if isinstance(self.walker, SimWalker):
            x, y, theta = self.walker.step(self.dt, avoid=avoid)
        else:  # a scripted path goes where it was written
            x, y, theta = self.walker.step(self.dt)
        self.steps += 1
        self.pub.put({"t": now, "x": x, "y": y, "theta": theta})


class DemonstratorTracker(_SimTracker):
    """A scripted teacher: the broomstick robot in a style (planar), or the follower spine (joints)."""

    Options = DemonstratorOptions

    def __init__(self, options: DemonstratorOptions) -> None:
        super().__init__(options)
        if options.features == "planar":
            self.teacher = Demonstrator(options.style, seed=options.seed)
            self.cues = CueDetector(STYLE_CUES[options.style])
        else:
            self.teacher = SimDanceTeacher(options.style, seed=options.seed)
            self.cues = None
        self.waiting = 0  # ticks without a fresh leader (the teacher then holds still)
        self.presses = 0  # actions pressed
        self.mirrored = 0  # targets sent in imitate
        self._before: tuple | None = None  # the teacher's state at the previous tick (imitate's delta)

    def setup(self) -> None:
        o = self.options
        channel = "pose" if o.features == "planar" else "joints"
        self.pub = self.publisher(channel, o.entity)
        self.leader = self.bus.latest(channel, o.leader)
        self.event_pub = self.publisher("ui/event", *((o.robot,) if o.robot else ()))
        if o.robot:
            self.target_pub = self.publisher("target", o.robot)
            self.action_pub = self.publisher("action", o.robot)

    def tick(self, now: float) -> None:
        leader = self.leader.fresh(0.25)
        if leader is None:
            self.waiting += 1
            return
        self.steps += 1
        o = self.options
        imitating = o.robot is not None and self.mode == "imitate"
        if o.features == "planar":
            lead = (leader["x"], leader["y"], leader["theta"])
            x, y, theta = self.teacher.step(self.dt, lead)
            self.pub.put({"t": now, "x": x, "y": y, "theta": theta})
            if imitating and self._before is not None:
                self.target_pub.put(mirror_target(o.leader, lead, self._before, (x, y, theta), self.dt, self.steps,
                                                  now))
                self.mirrored += 1
            self._before = (x, y, theta)
            for action in self.cues.step(now, leader["x"], leader["y"]):
                self.presses += 1
                self.event_pub.put({"t": now, "event": "action", "action": action})
                if imitating:
                    self.action_pub.put({"t": now, "action": action})
        else:
            names, positions = self.teacher.step(self.dt, dict(zip(leader["name"], leader["position"])))
            self.pub.put({"t": now, "name": list(names), "position": [float(p) for p in positions]})
            if imitating and self._before is not None:
                self.target_pub.put(mirror_joints_target(names, self._before, positions, self.dt, self.steps, now))
                self.mirrored += 1
            self._before = tuple(positions)

    def status(self) -> dict:
        return {**super().status(), "style": self.options.style, "waiting": self.waiting, "presses": self.presses,
                "mirrored": self.mirrored, "robot": self.options.robot}


class PuppetTracker(_SimTracker):
    """A leader puppet dancing to a beat (sim-puppet)."""

    Options = PuppetOptions

    def __init__(self, options: PuppetOptions) -> None:
        super().__init__(options)
        self.puppet = SimPuppet(seed=options.seed)

    def setup(self) -> None:
        self.pub = self.publisher("joints", self.options.entity)

    def tick(self, now: float) -> None:
        names, positions = self.puppet.step(self.dt)
        self.steps += 1
        self.pub.put({"t": now, "name": list(names), "position": [float(p) for p in positions]})
