"""Simulated devices on the bus, indistinguishable on the wire from the real ones.

- ``sbd run device --driver sim-create --robot R``: a Create's body driven by ``cmd/R`` (drive, stop),
  publishing ``pose/R`` at 40 Hz (as a tracker would) and ``state/R`` at 10 Hz.
- ``sbd run device --driver sim-servos --robot R --joints a,b,c,d``: a servo chain driven by ``cmd/R``
  (joints), publishing ``joints/R`` at 40 Hz; limp (holds, takes no command) in ``record`` and ``idle`` and
  when commands stop for 0.25 s in ``play``, like the real Dynamixel follower.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from common.config import ConfigError, option
from common.service import Service
from services.devices.base import DeviceOptions, DeviceService
from services.devices.sim.diff_drive_body import DiffDriveBody, DiffDriveBodyConfig
from services.devices.sim.servo_chain import ServoChain

STATE_EVERY = 4  # ticks between state/R messages: 10 Hz at 40 Hz


@dataclass
class SimCreateOptions(DeviceOptions):
    driver: str = option("sim-create", "device driver")
    robot: str = option("robot1", "robot id: subscribes cmd/<robot>, publishes pose/<robot> and state/<robot>")
    rate: float = option(40.0, "pose rate, Hz (a tracker's rate, seed 000)", gt=0)
    wheel_base: float = option(0.26, "m (Create: 0.26, Create 2: 0.235)", gt=0)
    max_wheel_speed: float = option(0.5, "m/s per wheel (Open Interface limit)", gt=0)
    max_accel: float = option(1.0, "m/s² per wheel (our choice)", gt=0)
    arena: float = option(6.0, "side of the square arena, m, centred on the origin (walls hold)", gt=0)
    x: float = option(0.0, "initial x, m")
    y: float = option(0.0, "initial y, m")
    theta: float = option(0.0, "initial heading, rad")
    odom_noise: float = option(0.0, "relative std of odometry error per wheel (0: exact)")
    seed: int = option(0, "seed of the noise")


class SimCreateService(Service):
    """A simulated iRobot Create: differential drive, wheel and acceleration limits, walls, watchdog."""

    name = "device"
    Options = SimCreateOptions

    def __init__(self, options: SimCreateOptions) -> None:
        self.rate_hz = options.rate
        super().__init__(options)
        half = options.arena / 2
        self.body = DiffDriveBody(DiffDriveBodyConfig(
            wheel_base=options.wheel_base, max_wheel_speed=options.max_wheel_speed, max_accel=options.max_accel,
            arena=(-half, half, -half, half), initial_pose=(options.x, options.y, options.theta),
            odom_noise=options.odom_noise, seed=options.seed))
        self._lock = threading.Lock()  # the body is stepped by the loop and commanded from Zenoh's thread
        self.commands = 0
        self.watchdog_stops = 0
        self.last_stopped_at: float | None = None  # wall time the robot was last brought to rest (stop or watchdog)

    def default_id(self) -> str:
        return self.options.robot

    def setup(self) -> None:
        robot = self.options.robot
        self.pose_pub = self.publisher("pose", robot)
        self.state_pub = self.publisher("state", robot)
        self.bus.subscribe("cmd", self._on_cmd, robot)

    def _on_cmd(self, key: str, msg: dict) -> None:
        now = time.monotonic()
        with self._lock:
            self._step_body(now)  # a watchdog stop since the last tick is noted before a command clears it
            if msg["kind"] == "drive":
                self.body.command(msg["v"], msg["omega"], now)
            elif msg["kind"] == "stop":
                if self.body.moving:
                    self.last_stopped_at = time.time()
                self.body.stop(now)
            else:
                return  # a joints command means nothing to a wheeled base
            self.commands += 1

    def _step_body(self, mono: float) -> None:
        """Integrate the body up to ``mono`` and count a watchdog stop that happened meanwhile (caller holds the
        lock)."""
        tripped = self.body.watchdog_tripped
        self.body.step(mono)
        if self.body.watchdog_tripped and not tripped:  # wall time it stopped (the body's clock is monotonic)
            self.watchdog_stops += 1
            self.last_stopped_at = time.time() - (mono - self.body.last_command_t - self.body.config.watchdog_s)

    def tick(self, now: float) -> None:
        with self._lock:
            self._step_body(time.monotonic())
            x, y, theta = self.body.pose
            state = self.body.state() if self.loop.ticks % STATE_EVERY == 0 else None
        self.pose_pub.put({"t": now, "x": x, "y": y, "theta": theta})
        if state is not None:
            self.state_pub.put({"t": now, **state})

    def status(self) -> dict:
        with self._lock:
            return {"driver": "sim-create", "pose": list(self.body.pose), "commands": self.commands,
                    "bump": self.body.bump, "watchdog": self.body.watchdog_tripped,
                    "watchdog_stops": self.watchdog_stops, "last_stopped_at": self.last_stopped_at}


@dataclass
class SimServosOptions(DeviceOptions):
    driver: str = option("sim-servos", "device driver")
    robot: str = option("robot1", "robot id: subscribes cmd/<robot>, publishes joints/<robot> and state/<robot>")
    joints: list[str] = option(["head_tilt", "body_roll", "body_pan", "body_tilt"], "joint names (seed 001)")
    rate: float = option(40.0, "joints rate, Hz (seed 001)", gt=0)
    limit: float = option(1.5, "joint limit, ±rad, for every joint (our choice; an AX-12A spans ±2.6 rad)", gt=0)
    max_speed: float = option(4.0, "rad/s (our choice; an AX-12A moves about 6 rad/s unloaded)", gt=0)
    watchdog: float = option(0.25, "s without a command in play before going limp (WIRE.md)", gt=0)

    def validate(self) -> None:
        super().validate()
        if not self.joints:
            raise ConfigError("option 'joints': needs at least one joint")


class SimServosService(DeviceService[None]):
    """A simulated servo spine: limits, speed limit, limp unless playing and commanded (the base's watchdog)."""

    Options = SimServosOptions
    driver_name = "sim-servos"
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
            if self.mode != "play":
                self.ignored += 1
                return
            if self.chain.limp:
                self.chain.set_limp(False, now)
            wanted = {n: p for n, p in zip(msg["name"], msg["position"]) if n in self.chain.names}
            speeds = None
            if "velocity" in msg:
                speeds = {n: v for n, v in zip(msg["name"], msg["velocity"]) if n in self.chain.names}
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
            return {"limp": self.chain.limp, "commands": self.commands,
                    "ignored": self.ignored, "position": list(self.chain.positions)}
