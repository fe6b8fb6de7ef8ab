"""Simulated devices on the bus, indistinguishable on the wire from the real ones.

- ``sbd run device --driver sim-create --robot R [--body create|create2|FILE]``: a Create's body (its wheel
  base, limits and size from ``bodies/``) driven by ``cmd/R`` (drive, stop), publishing ``pose/R`` at 40 Hz (as
  a tracker would) and ``state/R`` at 10 Hz; it stops by itself when commands stop for 0.25 s (the base's
  watchdog, which wakes the loop at the deadline; the body is stopped where it was at the deadline). In
  ``idle`` it refuses ``drive`` (counted in ``refused_idle``) and entering ``idle`` stops it at once
  (docs/SECURITY.md §6); ``stop`` is always obeyed. It "plays" ``action/R`` as the real Create plays a song: as
  events on its state (``action``: the newest played, with its ``t``; ``played``: how many of each).
- ``sbd run device --driver sim-servos --robot R --joints a,b,c,d``: a servo chain driven by ``cmd/R``
  (joints), publishing ``joints/R`` at 40 Hz; limp (holds, takes no command) in ``record`` and ``idle`` and
  when commands stop for 0.25 s in ``play`` or ``imitate``, like the real Dynamixel follower. A command naming a
  joint it does not have is rejected whole and counted (``rejected_joints``), as the Dynamixel chain does.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from bodies import load_body
from common.config import ConfigError, option
from services.devices.base import DeviceOptions, DeviceService
from services.devices.sim.diff_drive_body import DiffDriveBody, DiffDriveBodyConfig
from services.devices.sim.servo_chain import ServoChain

STATE_EVERY = 4  # ticks between state/R messages: 10 Hz at 40 Hz


@dataclass
class SimCreateOptions(DeviceOptions):
    robot: str = option("robot1", "robot id: subscribes cmd/<robot>, publishes pose/<robot> and state/<robot>", id=True)
    body: str = option("create", "the body simulated: a shipped body (create, create2) or a body file",
                       metavar="create|create2|FILE")
    rate: float = option(40.0, "pose rate, Hz (a tracker's rate, seed 000)", gt=0)
    arena: float = option(6.0, "side of the square arena, m, centred on the origin (walls hold)", gt=0)
    x: float = option(0.0, "initial x, m")
    y: float = option(0.0, "initial y, m")
    theta: float = option(0.0, "initial heading, rad")
    odom_noise: float = option(0.0, "relative std of odometry error per wheel (0: exact)")
    seed: int = option(0, "seed of the noise")


class SimCreateService(DeviceService[None]):
    """A simulated iRobot Create: differential drive, wheel and acceleration limits, walls; the base's watchdog
    stops it."""

    Options = SimCreateOptions
    supervised = False  # nothing to connect to

    def __init__(self, options: SimCreateOptions) -> None:
        super().__init__(options)
        try:
            facts = load_body(options.body)
        except ConfigError as exc:
            raise ConfigError(f"option 'body': {exc}") from None
        if facts.kind != "diff_drive":
            raise ConfigError(f"option 'body': {facts.name!r} is a {facts.kind} body, not a diff_drive one")
        half = options.arena / 2
        self.body = DiffDriveBody(DiffDriveBodyConfig.for_body(
            facts, arena=(-half, half, -half, half), initial_pose=(options.x, options.y, options.theta),
            odom_noise=options.odom_noise, seed=options.seed))
        self._lock = threading.Lock()  # the body is stepped by the loop and commanded from Zenoh's thread
        self.commands = 0
        self.last_stopped_at: float | None = None  # wall time the robot was last brought to rest (stop or watchdog)
        self.played: dict[str, int] = {}  # actions played, by name
        self.last_action: dict | None = None  # {t, action}: the newest action played

    def declare(self) -> None:
        robot = self.options.robot
        self.pose_pub = self.publisher("pose", robot)
        self.state_pub = self.publisher("state", robot)
        self.bus.subscribe("cmd", self._on_cmd, robot)
        self.bus.subscribe("action", self._on_action, robot)

    def _on_action(self, key: str, msg: dict) -> None:
        """An action "played" (a simulated Create has no speaker): an event on the next state messages."""
        with self._lock:
            self.played[msg["action"]] = self.played.get(msg["action"], 0) + 1
            self.last_action = {"t": time.time(), "action": msg["action"]}

    def _on_cmd(self, key: str, msg: dict) -> None:
        self.command_at(msg, time.time(), time.monotonic())

    def enter_idle(self) -> None:
        self._on_cmd("", {"t": time.time(), "kind": "stop"})

    def command_at(self, msg: dict, now: float, mono: float) -> None:
        """A ``cmd/<robot>`` message arriving at wall time ``now``, monotonic ``mono`` (the clock passed in, as
        ``tick_at`` takes it)."""
        if msg["kind"] not in ("drive", "stop"):
            return  # a joints command means nothing to a wheeled base
        with self._lock:  # decided under the lock enter_idle's stop takes: a drive cannot land after that stop
            if not self.drive_allowed(msg):
                return
            self._watch(now, mono)  # a watchdog stop the loop has not acted on yet comes before this command
            if msg["kind"] == "drive":
                self.body.command(msg["v"], msg["omega"], mono)
                self.watchdog.feed(mono)
            else:
                if self.body.moving:
                    self.last_stopped_at = now
                self.body.stop(mono)
                self.watchdog.disarm()
            self.commands += 1

    def _watch(self, now: float, mono: float) -> None:
        """If the watchdog's deadline has passed, stop the body where it was at the deadline (it drove up to
        it, not up to this tick) and note when that was in wall time (caller holds the lock)."""
        deadline = self.watchdog.deadline
        if deadline is None or not self.watchdog.expired(mono):
            return
        moving = self.body.moving
        self.body.stop(deadline)
        if moving:
            self.last_stopped_at = now - (mono - deadline)

    def control(self, now: float, mono: float, driver: None) -> None:
        with self._lock:
            self._watch(now, mono)
            self.body.step(mono)
            x, y, theta = self.body.pose
            state = self._state() if self.loop.ticks % STATE_EVERY == 0 else None
        self.pose_pub.put({"t": now, "x": x, "y": y, "theta": theta})
        if state is not None:
            self.state_pub.put({"t": now, **state})

    def _state(self) -> dict:
        """``state/<robot>`` without ``t``: the body's telemetry and whether the watchdog stopped it."""
        events = {"action": dict(self.last_action), "played": dict(self.played)} if self.last_action else {}
        return {**self.body.state(), "watchdog": self.watchdog.tripped, **events}

    def device_status(self) -> dict:
        with self._lock:
            return {"pose": list(self.body.pose), "commands": self.commands, "bump": self.body.bump,
                    "watchdog": self.watchdog.tripped, "last_stopped_at": self.last_stopped_at,
                    "played": dict(self.played)}


@dataclass
class SimServosOptions(DeviceOptions):
    robot: str = option("robot1", "robot id: subscribes cmd/<robot>, publishes joints/<robot> and state/<robot>", id=True)
    joints: list[str] = option(["head_tilt", "body_roll", "body_pan", "body_tilt"], "joint names (seed 001)")
    rate: float = option(40.0, "joints rate, Hz (seed 001)", gt=0)
    limit: float = option(1.5, "joint limit, ±rad, for every joint (our choice; an AX-12A spans ±2.6 rad)", gt=0)
    max_speed: float = option(4.0, "rad/s (our choice; an AX-12A moves about 6 rad/s unloaded)", gt=0)

    def validate(self) -> None:
        super().validate()
        if not self.joints:
            raise ConfigError("option 'joints': needs at least one joint")


class SimServosService(DeviceService[None]):
    """A simulated servo spine: limits, speed limit, limp unless playing and commanded (the base's watchdog)."""

    Options = SimServosOptions
    supervised = False  # nothing to connect to

    def __init__(self, options: SimServosOptions) -> None:
        super().__init__(options)
        self.chain = ServoChain(options.joints, [(-options.limit, options.limit)] * len(options.joints),
                                options.max_speed, limp=True)
        self._lock = threading.Lock()
        self.commands = 0
        self.ignored = 0

    def declare(self) -> None:
        self.joints_pub = self.publisher("joints", self.options.robot)
        self.state_pub = self.publisher("state", self.options.robot)
        self.bus.subscribe("cmd", self._on_cmd, self.options.robot)

    def _on_cmd(self, key: str, msg: dict) -> None:
        if msg["kind"] == "stop":
            with self._lock:
                self.chain.command(self.chain.positions, time.monotonic())  # hold where it is
            return
        if msg["kind"] != "joints":
            return
        now = time.monotonic()
        with self._lock:
            if self.mode not in ("play", "imitate"):  # imitate: a person puppets it live (docs/WIRE.md §10)
                self.ignored += 1
                return
            if self.unknown_joints(msg["name"], self.chain.names):
                return  # half of a mis-addressed command must not move the robot
            if self.chain.limp:
                self.chain.set_limp(False, now)
            wanted = dict(zip(msg["name"], msg["position"]))
            speeds = dict(zip(msg["name"], msg["velocity"])) if "velocity" in msg else None
            self.chain.command(wanted, now, speeds)
            self.watchdog.feed(now)
            self.commands += 1
        self.wake.set()  # the loop schedules the watchdog's deadline

    def on_mode(self, old: str, new: str) -> None:
        with self._lock:
            self.chain.set_limp(True, time.monotonic())
            self.watchdog.disarm()

    def control(self, now: float, mono: float, driver: None) -> None:
        with self._lock:
            if self.watchdog.expired(mono) and not self.chain.limp:
                self.chain.set_limp(True, mono)
            self.chain.step(mono)
            state = self.chain.state()
            limp = self.chain.limp
        self.joints_pub.put({"t": now, **state})
        if self.loop.ticks % STATE_EVERY == 0:
            self.state_pub.put({"t": now, "ok": True, "limp": limp, "commands": self.commands})

    def move_by_hand(self, positions: dict[str, float]) -> bool:
        with self._lock:
            return self.chain.move_by_hand(positions, time.monotonic())

    def device_status(self) -> dict:
        with self._lock:
            return {"limp": self.chain.limp, "commands": self.commands, "ignored": self.ignored,
                    "rejected_joints": self.rejected_joints, "position": list(self.chain.positions)}
