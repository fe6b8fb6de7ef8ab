"""``sbd run kinematics --robot R --model create|joints|arm|humanoid [--leader L] [--body NAME|FILE]``.

Subscribes ``target/R``, the robot's own state (``pose/R`` or ``joints/R``) and, for planar targets, the
leader's pose; publishes ``cmd/R`` on every target, computed in the subscriber callback so that a target
becomes a command without waiting for a tick. Only in ``play``. When an input goes stale (older than
0.25 s), one ``stop`` is sent, then nothing until the inputs are fresh again.

An arm or a humanoid (``--model arm|humanoid``, docs/ALGORITHMS.md §2.3) takes a target as a goal that holds
until the next one: every tick (40 Hz) in ``play`` or ``imitate`` one ``joints`` command steps toward it within
the body's limits, so one ``effector`` target is reached over as many ticks as the joints' speeds need.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from common.bus import Latest
from common.config import CommonOptions, ConfigError, option
from common.service import Service
from services.kinematics.arm import ArmTargetError, ServoBodyModel
from services.kinematics.diff_drive import DiffDriveModel, PlanarTarget
from services.kinematics.profiles import MODELS, load_profile

#: The public ``--model`` names: the body kind each drives and the body it defaults to.
MODEL_KINDS = {"create": ("diff_drive", "create"), "joints": ("spine", "spine"), "arm": ("arm", "so101"),
               "humanoid": ("humanoid", "op3")}
#: Modes in which a robot follows its targets (imitate: it mirrors a demonstrator live, docs/WIRE.md §10).
BODY_MODES = ("play", "imitate")
#: An arm also follows in record: PRESS (seed 003) records the path the effector took while it followed the hand
#: (docs/HANDS.md §4, docs/MOTIONS.md §5).
ARM_MODES = (*BODY_MODES, "record")


@dataclass
class KinematicsOptions(CommonOptions):
    robot: str = option("robot1", "robot id: subscribes target/<robot>, publishes cmd/<robot>", id=True)
    model: str = option("create", "body model", choices=tuple(MODEL_KINDS))
    leader: str | None = option(None, "leader entity (default: the target's 'leader' field)", id=True)
    body: str | None = option(None, "robot body: a shipped name (create, create2, spine, so101, op3) or a body "
                                    "TOML file (default: create, spine, so101, op3 for --model create, joints, "
                                    "arm, humanoid)")
    profile: str | None = option(None, "the older name of --body")
    stale: float = option(0.2, "s after which a pose is too old to steer by (under the devices' 0.25 s "
                               "watchdog, docs/WIRE.md §4.2, so the robot has stopped by then)", gt=0)
    target_timeout: float = option(0.1, "s without a target (the matcher stopped) before the robot is stopped",
                                   gt=0)


class KinematicsService(Service):
    """Targets in, commands the body can perform out (docs/ALGORITHMS.md §2)."""

    name = "kinematics"
    Options = KinematicsOptions
    rate_hz = 40.0  # watches for stale inputs; commands are made on arrival

    def __init__(self, options: KinematicsOptions) -> None:
        super().__init__(options)
        kind, default_body = MODEL_KINDS[options.model]
        if options.body and options.profile and options.body != options.profile:
            raise ConfigError(f"option 'body': --body {options.body} and --profile {options.profile} differ "
                              f"(--profile is the older name of --body: give one)")
        flag = "body" if options.body else "profile"
        try:
            profile = load_profile(options.body or options.profile or default_body)
        except ConfigError as exc:
            raise ConfigError(f"option {flag!r}: {exc}") from None
        if profile.kind != kind:
            raise ConfigError(f"option {flag!r}: {profile.name!r} is a {profile.kind} body, but --model "
                              f"{options.model} drives a {kind}")
        self.model = MODELS.get(kind)(profile)  # the body's kind picks the model
        self.follow_modes = ARM_MODES if kind == "arm" else BODY_MODES
        self._lock = threading.Lock()
        self._leaders: dict[str, Latest] = {}
        self._commanding = False   # a motion command went out since the last stop
        self._last_target = -float("inf")
        self._leader_for_ticks: Latest | None = None  # the leader of the last planar target
        self._goal: tuple[object, dict] | None = None  # an arm's or humanoid's goal: (parsed, the target)
        self.counts = {"targets": 0, "commands": 0, "stops": 0, "gated": 0, "stale": 0, "unusable": 0}

    def default_id(self) -> str:
        return self.options.robot

    def setup(self) -> None:
        o = self.options
        self.cmd_pub = self.publisher("cmd", o.robot)
        self.own = self.bus.latest("pose" if o.model == "create" else "joints", o.robot)
        if o.model == "create":
            if o.leader:
                self._leaders[o.leader] = self.bus.latest("pose", o.leader)
            else:
                self.bus.subscribe("pose", self._on_any_pose, "*")
        self.bus.subscribe("target", self._on_target, o.robot)

    def _on_any_pose(self, key: str, msg: dict) -> None:
        entity = key.rsplit("/", 1)[1]
        holder = self._leaders.get(entity)
        if holder is None:
            holder = self._leaders.setdefault(entity, Latest())
        holder.update(key, msg)

    def _on_target(self, key: str, target: dict) -> None:
        if isinstance(self.model, ServoBodyModel):
            self._on_goal(key, target)
            return
        with self._lock:
            self.counts["targets"] += 1
            if self.mode not in BODY_MODES:
                self.counts["gated"] += 1
                return
            self._last_target = time.monotonic()
            wanted = "planar" if self.options.model == "create" else "joints"
            if target["kind"] != wanted:
                self.counts["unusable"] += 1
                self.bus.reject(key, f"a {target['kind']} target for a {self.options.model} model")
                return
            own = self.own.fresh(self.options.stale)
            leader = None
            if wanted == "planar":
                holder = self._leaders.get(self.options.leader or target["leader"])
                leader = holder.fresh(self.options.stale) if holder else None
            self._leader_for_ticks = holder if wanted == "planar" else None
            if own is None or (wanted == "planar" and leader is None):
                self.counts["stale"] += 1
                self._stop_once()
                return
            if wanted == "planar":
                # the schema validated the target already: the model need not check it again
                v, omega = self.model.command(PlanarTarget.of_message(target), (own["x"], own["y"], own["theta"]),
                                              (leader["x"], leader["y"], leader["theta"]), self._last_target)
                cmd = {"t": time.time(), "kind": "drive", "v": v, "omega": omega}
            else:
                current = dict(zip(own["name"], own["position"]))
                missing = [n for n in self.model.profile.names if n not in current]
                if missing:
                    self.counts["unusable"] += 1
                    self.bus.reject(self.own.key, f"joints/{self.options.robot} lacks joint {missing[0]!r}")
                    return
                out = self.model.command(target, current)
                cmd = {"t": time.time(), "kind": "joints", "name": list(out.name), "position": list(out.position),
                       "velocity": list(out.velocity)}
            if "cause_t" in target:  # pass on what caused it (for end-to-end latency, docs/WIRE.md §4.3)
                cmd["cause_t"] = target["cause_t"]
            self.cmd_pub.put(cmd)
            self._commanding = True
            self.counts["commands"] += 1

    def _on_goal(self, key: str, target: dict) -> None:
        """An arm's or humanoid's target: checked now, followed on the ticks."""
        with self._lock:
            self.counts["targets"] += 1
            if self.mode not in self.follow_modes:
                self.counts["gated"] += 1
                return
            try:
                parsed = self.model.parse(target)
            except ArmTargetError as exc:  # nothing commanded; the goal before it still holds
                self.counts["unusable"] += 1
                self.bus.reject(key, str(exc))
                return
            self._goal = (parsed, target)

    def _follow_goal(self) -> None:
        """One tick's joints command toward the goal (caller holds the lock)."""
        if self._goal is None or self.mode not in self.follow_modes:
            return
        own = self.own.fresh(self.options.stale)
        if own is None:
            self.counts["stale"] += 1
            self._stop_once()
            return
        parsed, target = self._goal
        try:
            out = self.model.command(parsed, dict(zip(own["name"], own["position"])), 1.0 / self.rate_hz)
        except ArmTargetError as exc:  # joints/<robot> lacks one of the body's joints
            self.counts["unusable"] += 1
            self.bus.reject(self.own.key, f"joints/{self.options.robot}: {exc}")
            return
        cmd = {"t": time.time(), "kind": "joints", "name": list(out.name), "position": list(out.position),
               "velocity": list(out.velocity)}
        if "cause_t" in target:
            cmd["cause_t"] = target["cause_t"]
        self.cmd_pub.put(cmd)
        self._commanding = True
        self.counts["commands"] += 1

    def _stop_once(self) -> None:
        """One stop after motion, then silence (caller holds the lock)."""
        if self._commanding:
            self.cmd_pub.put({"t": time.time(), "kind": "stop"})
            self.counts["stops"] += 1
            self._commanding = False
            if isinstance(self.model, (DiffDriveModel, ServoBodyModel)):
                self.model.reset()

    def tick(self, now: float) -> None:
        """Stop a moving robot as soon as what steers it goes quiet: the targets, its own pose or the leader's."""
        with self._lock:
            if isinstance(self.model, ServoBodyModel):
                self._follow_goal()
                return
            if not self._commanding:
                return
            o = self.options
            quiet = time.monotonic() - self._last_target > o.target_timeout or self.own.fresh(o.stale) is None
            if not quiet and self._leader_for_ticks is not None:
                quiet = self._leader_for_ticks.fresh(o.stale) is None
            if quiet:
                self.counts["stale"] += 1
                self._stop_once()

    def on_mode(self, old: str, new: str) -> None:
        body = isinstance(self.model, ServoBodyModel)
        if old == "play" or (old in self.follow_modes and (not body or new not in self.follow_modes)):
            with self._lock:
                self._goal = None  # a new play starts from a new target
                self._stop_once()

    def status(self) -> dict:
        with self._lock:
            figures = self.model.status() if isinstance(self.model, ServoBodyModel) else {}
            return {"model": self.options.model, "profile": self.model.profile.name, **self.counts, **figures}
