"""Simulated arms and humanoids on the bus: a ``BodySim`` (MuJoCo) stepped in real time, on the wire like a servo
device (docs/DEVICES.md §6).

- ``sbd run device --driver sim-arm --robot arm1 [--body so101]``
- ``sbd run device --driver sim-humanoid --robot op3 [--body op3] [--fixed-base]``

Both step the model at its timestep, ``--speed`` simulated seconds per wall second, publish ``joints/<robot>``
every tick (50 Hz), ``state/<robot>`` at 10 Hz (``effector`` for a body with a TCP, ``orientation`` and
``cog_velocity`` for a floating one) and ``touch/<robot>`` edges. ``cmd`` ``joints`` sets goals (clamped to
range, ramped at the joints' speed limits, in any mode); a command naming a joint the body lacks is rejected
whole and counted (``rejected_joints``, the base's ``unknown_joints``); ``stop`` and the base's watchdog hold
where the joints are; ``limp`` zeroes the gains of the named joints (all without names) until a joints command
names them again. ``srv/device/<robot>/poke`` presses a touch face for a while.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass

from bodies import load_body
from bodies.articulated import ArticulatedBody
from common.config import ConfigError, option
from services.devices.base import DeviceOptions, DeviceService
from services.devices.sim.mujoco_sim import BodySim, UnknownJoints

STATE_PERIOD_S = 0.1  # s between state/<robot> messages (by the clock: commands wake the loop between ticks too)
RTF_WINDOW_S = 2.0    # wall s over which realtime_factor is measured
MAX_LAG_S = 0.25      # wall s of simulation a late tick catches up at most (a stalled process does not then run
                      # flat out to make up for it: the simulation falls behind instead, realtime_factor says so)


ROBOT_HELP = "robot id: subscribes cmd/<robot>, publishes joints/, state/ and touch/<robot>"


@dataclass
class BodyDeviceOptions(DeviceOptions):
    body: str = option("", "the body simulated: a shipped body name or a body file (docs/BODIES.md)",
                       metavar="NAME|FILE")
    speed: float = option(1.0, "simulated seconds per wall second", gt=0)
    rate: float = option(50.0, "joints rate, Hz (every tick)", gt=0)
    limp_in_record: bool = option(False, "go limp when the mode becomes record")


class BodyDevice(DeviceService[None]):
    """A simulated articulated body (``BodySim``) as a device; subclasses pick the body kind and defaults."""

    Options = BodyDeviceOptions
    supervised = False   # nothing to connect to
    body_kind = "arm"

    def __init__(self, options: BodyDeviceOptions) -> None:
        super().__init__(options)
        try:
            body = load_body(options.body)
        except (ConfigError, OSError) as exc:
            raise ConfigError(f"option 'body': {exc}") from None
        if not isinstance(body, ArticulatedBody) or body.kind != self.body_kind:
            raise ConfigError(f"option 'body': {body.name!r} is a {body.kind} body; --driver "
                              f"{self.options.driver} simulates a body of kind {self.body_kind!r}")
        self.sim = BodySim(body, fixed_base=getattr(options, "fixed_base", False))
        self.legged = body.floating  # a trunk that can fall (even while hung): state has its orientation
        self._lock = threading.Lock()  # the simulation is stepped by the loop, commanded from Zenoh's threads
        self.commands = 0
        self.clamped = 0      # joints commands with a goal outside a joint's range (clamped, obeyed)
        self.stops = 0
        self.limps = 0
        self.pokes = 0
        self._last_mono: float | None = None
        self._next_state = -float("inf")
        self._samples: deque[tuple[float, float]] = deque()  # (mono, sim time) for realtime_factor
        self._pressed: dict[str, bool] = {s: False for s in self.sim.sensors}

    def describe(self) -> str:
        return f"{self.driver_name} ({self.sim.body.name})"

    def declare(self) -> None:
        robot = self.options.robot
        self.joints_pub = self.publisher("joints", robot)
        self.state_pub = self.publisher("state", robot)
        self.touch_pub = self.publisher("touch", robot)
        self.bus.subscribe("cmd", self._on_cmd, robot)
        self.bus.queryable(self.bus.keys.srv(self.name, self.id, "poke"), self._on_poke)

    # -------------------------------------------------------------------------------------------- inputs
    def _on_cmd(self, key: str, msg: dict) -> None:
        kind, mono = msg["kind"], time.monotonic()
        with self._lock:
            if kind == "joints":
                if self.unknown_joints(msg["name"], self.sim.names):
                    return  # half of a mis-addressed command must not move the robot
                speeds = dict(zip(msg["name"], msg["velocity"])) if "velocity" in msg else None
                if self.sim.command(dict(zip(msg["name"], msg["position"])), speeds):
                    self.clamped += 1
                self.watchdog.feed(mono)
                self.commands += 1
            elif kind == "stop":
                self.sim.hold()
                self.watchdog.disarm()
                self.stops += 1
            elif kind == "limp":
                names = msg.get("name")
                if names is not None and self.unknown_joints(names, self.sim.names):
                    return
                self.sim.limp(names)
                self.watchdog.disarm()  # nothing is held: the watchdog has nothing to stop
                self.limps += 1
            else:
                return  # a drive command means nothing to an articulated body
        self.wake.set()  # the loop schedules the watchdog's deadline

    def _on_poke(self, request: dict) -> dict:
        sensor, seconds = request.get("sensor"), request.get("seconds", 0.5)
        if not isinstance(sensor, str):
            raise ValueError(f"poke: 'sensor' must be a touch face '<link>/<face>', got {sensor!r}")
        if isinstance(seconds, bool) or not isinstance(seconds, (int, float)):
            raise ValueError(f"poke: 'seconds' must be a number, got {seconds!r}")
        with self._lock:
            self.sim.poke(sensor, float(seconds))  # UnknownSensor names it: an error reply
            self.pokes += 1
        self.wake.set()  # the edge goes out now, not a tick later
        return {"ok": True}

    def on_mode(self, old: str, new: str) -> None:
        if not self.options.limp_in_record:
            return
        with self._lock:
            if new == "record":
                self.sim.limp()
                self.watchdog.disarm()
            elif old == "record":
                self.sim.engage()  # torque on where the hands left it

    # -------------------------------------------------------------------------------------------- the loop
    def control(self, now: float, mono: float, driver: None) -> None:
        with self._lock:
            if self.watchdog.expired(mono):
                self.sim.hold()
            if self._last_mono is not None:
                self.sim.step(min(mono - self._last_mono, MAX_LAG_S) * self.options.speed)
            self._last_mono = mono
            self._samples.append((mono, self.sim.time))
            while self._samples[0][0] < mono - RTF_WINDOW_S:
                self._samples.popleft()
            joints = {"name": list(self.sim.names), "position": self.sim.positions().tolist(),
                      "velocity": self.sim.velocities().tolist()}
            edges = self._edges()
            state = None
            if mono >= self._next_state:
                state = self._state()
                late = mono - self._next_state >= STATE_PERIOD_S  # the first, or a loop that fell behind
                self._next_state = mono + STATE_PERIOD_S if late else self._next_state + STATE_PERIOD_S
        self.joints_pub.put({"t": now, **joints})
        for sensor, pressed in edges:
            self.touch_pub.put({"t": now, "sensor": sensor, "pressed": pressed})
        if state is not None:
            self.state_pub.put({"t": now, **state})

    def _edges(self) -> list[tuple[str, bool]]:
        """The touch faces that changed since the last tick (caller holds the lock)."""
        changed = [(s, p) for s, p in self.sim.touches().items() if p != self._pressed[s]]
        for s, p in changed:
            self._pressed[s] = p
        return changed

    def _state(self) -> dict:
        """``state/<robot>`` without ``t`` (caller holds the lock)."""
        state: dict = {"ok": True, "limp": bool(self.sim.limp_joints), "watchdog": self.watchdog.tripped,
                       "sim_time": self.sim.time}
        effector = self.sim.effector()
        if effector is not None:
            state["effector"] = list(effector)
        if self.legged:
            state["orientation"] = list(self.sim.orientation())
            state["cog_velocity"] = list(self.sim.cog_velocity())
        return state

    def realtime_factor(self) -> float | None:
        """Simulated seconds per wall second over the last ``RTF_WINDOW_S`` (None before two ticks)."""
        if len(self._samples) < 2:
            return None
        (m0, s0), (m1, s1) = self._samples[0], self._samples[-1]
        return (s1 - s0) / (m1 - m0) if m1 > m0 else None

    def device_status(self) -> dict:
        with self._lock:
            return {**self._state(), "body": self.sim.body.name, "realtime_factor": self.realtime_factor(),
                    "speed": self.options.speed, "limp": list(self.sim.limp_joints), "commands": self.commands,
                    "clamped": self.clamped, "stops": self.stops, "limps": self.limps, "pokes": self.pokes,
                    "rejected_joints": self.rejected_joints, "position": self.sim.positions().tolist(),
                    "goal": self.sim.goal.tolist(), "pressed": [s for s, p in self._pressed.items() if p]}


@dataclass
class SimArmOptions(BodyDeviceOptions):
    robot: str = option("arm1", ROBOT_HELP, id=True)
    body: str = option("so101", "the arm simulated: a shipped arm (so101) or an arm body file (docs/BODIES.md)",
                       metavar="NAME|FILE")
    limp_in_record: bool = option(False, "go limp when the mode becomes record (off: an arm programmed by "
                                         "demonstration keeps moving while a recording runs)")


class SimArmService(BodyDevice):
    """A simulated arm (``--body``, an ``arm`` body): its base is fixed, its TCP is ``state``'s ``effector``."""

    Options = SimArmOptions
    body_kind = "arm"


@dataclass
class SimHumanoidOptions(BodyDeviceOptions):
    robot: str = option("op3", ROBOT_HELP, id=True)
    body: str = option("op3", "the humanoid simulated: a shipped humanoid (op3) or a humanoid body file",
                       metavar="NAME|FILE")
    fixed_base: bool = option(False, "hang the trunk where it starts (a robot on a rubber band or a stand)")
    limp_in_record: bool = option(True, "go limp when the mode becomes record (on: a humanoid's motions are "
                                        "taught by posing it by hand, so it must give way while recording)")


class SimHumanoidService(BodyDevice):
    """A simulated humanoid (``--body``, a ``humanoid`` body) standing on the floor, or hung (``--fixed-base``);
    ``state`` has the trunk's ``orientation`` and the body's ``cog_velocity``."""

    Options = SimHumanoidOptions
    body_kind = "humanoid"
