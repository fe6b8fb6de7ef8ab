"""``sbd run imitate --robot R --entity E [--body so101] [--no-mirror] [--origin X,Y,Z] [--reach M] [--motions ID]``:
a robot arm copies a demonstrator's arm (seed 004; docs/IMITATION.md §3).

- ``points/<entity>`` (the body markers, ``sbd run tracker --source color --body ...``) go through the
  correspondence (``correspondence.py``) to an effector position in the robot's base frame, each frame;
- in mode ``imitate`` each mapped frame is published at once as ``target/R`` kind ``effector`` (``cause_t`` the
  frame's capture time), which the kinematics (``--model arm``) follows;
- in ``imitate`` and ``record`` the mapped path is recorded; when the mode is left it is learnt through the motions
  service (``srv/motions/<motions>/…``): ``put`` as the effector program ``imitation-<stamp>``, ``edit`` ``smooth``
  (the cubic smoothing spline; ``undo``, ``resample``, ``smooth`` when it took the movement with the noise,
  ``common/smoothing.py``), rehearsed on the body model (``rehearse.py``), then ``library_add`` (a repeat of a
  known movement updates it, a new one is added);
- ``srv/imitate/R/rehearse {name? | t, points}``: a stored program (or the path given) rehearsed without moving
  the robot: the predicted path and its unreachable stretches.

Why a service of its own rather than inside the tracker (as the hand tracker maps a hand): the correspondence
needs the robot's body (its shoulder, its reach) and rehearsal needs the arm model, which a camera tracker has
no business loading; and any source of ``points`` (a replay, a depth camera) drives it unchanged.
"""
from __future__ import annotations

import math
import queue
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass, fields
from typing import Callable

import numpy as np

from common.config import CommonOptions, ConfigError, option
from common.service import Service
from services.kinematics.arm import ArmModel
from services.kinematics.profiles import load_profile

from .correspondence import Correspondence, CorrespondenceConfig
from common.smoothing import oversmoothed
from .rehearse import Rehearsal, rehearse

FOLLOW_MODES = ("imitate",)            # the arm follows the demonstrator live (docs/WIRE.md §10)
LEARN_MODES = ("imitate", "record")    # a demonstration is recorded, and learnt when the mode is left
# s a call to the motions service may take: learning is not in a hurry, and the smooth edit's cross-validation
# took 0.56-4.2 s on a loaded 2-core machine (other edits 2-23 ms); a Zenoh timeout comes back as an error reply
MOTIONS_S = 10.0
REPLY_S = 30.0                         # s a rehearse query waits for the loop (behind a learning, perhaps)
MAX_REPLY_POINTS = 400                 # the predicted path in a reply, thinned to stay under 64 KiB


@dataclass
class ImitateOptions(CorrespondenceConfig, CommonOptions):
    robot: str = option("arm1", "robot id: publishes target/<robot>, learns through srv/motions/<robot>", id=True)
    entity: str = option("demonstrator", "the demonstrator: subscribes points/<entity>", id=True)
    body: str = option("so101", "the robot's body (a shipped arm or a body TOML file): the rehearsal's model")
    motions: str | None = option(None, "id of the motions service that learns (default: the robot)", id=True)
    learn: bool = option(True, "learn each demonstration (imitate, record) into a program and the library")
    min_points: int = option(15, "frames a demonstration needs to be learnt (0.5 s at 30 fps)", ge=5)
    stale: float = option(0.25, "s: markers older than this are not followed (the devices' watchdog, "
                                "docs/WIRE.md §4.2)", gt=0)

    def correspondence(self) -> CorrespondenceConfig:
        return CorrespondenceConfig(**{f.name: getattr(self, f.name) for f in fields(CorrespondenceConfig)})


class ImitateService(Service):
    name = "imitate"
    Options = ImitateOptions
    rate_hz = 20.0   # the loop learns and rehearses; targets go out on arrival

    def __init__(self, options: ImitateOptions) -> None:
        super().__init__(options)
        try:
            profile = load_profile(options.body)
        except ConfigError as exc:
            raise ConfigError(f"option 'body': {exc}") from None
        if profile.kind != "arm":
            raise ConfigError(f"option 'body': {profile.name!r} is a {profile.kind} body; imitation drives an arm")
        self.model = ArmModel(profile)
        self.corr = Correspondence(options.correspondence())
        self._lock = threading.Lock()
        self._jobs: queue.SimpleQueue = queue.SimpleQueue()
        self.demo: list[tuple[float, tuple[float, float, float]]] = []   # (frame t, mapped position)
        self.last_t = -math.inf
        self.last_mapped: dict | None = None
        self.joints: dict[str, float] | None = None
        self.learnt: list[dict] = []
        self.last_rehearsal: dict | None = None
        self.counts = {"frames": 0, "targets": 0, "stale": 0, "out_of_order": 0, "unmapped": 0, "learnt": 0,
                       "learn_failed": 0, "too_short": 0, "rehearsals": 0}

    def default_id(self) -> str:
        return self.options.robot

    # -- wiring --------------------------------------------------------------------------------------------
    def setup(self) -> None:
        o = self.options
        self.target_pub = self.publisher("target", o.robot)
        self.bus.subscribe("points", self._on_points, o.entity)
        self.bus.subscribe("joints", self._on_joints, o.robot)
        self.bus.queryable(self.bus.keys.srv(self.name, self.id, "rehearse"), self._on_loop(self.op_rehearse))

    def _on_loop(self, handler: Callable[[dict], dict]) -> Callable[[dict], dict]:
        """A queryable whose work runs on the loop's thread (it calls the motions service: never from Zenoh's)."""
        def call(request: dict) -> dict:
            done: Future = Future()
            self._jobs.put((handler, request, done))
            self.wake.set()
            return done.result(REPLY_S)
        return call

    def _on_joints(self, key: str, msg: dict) -> None:
        with self._lock:
            self.joints = dict(zip(msg["name"], msg["position"]))

    def _on_points(self, key: str, msg: dict) -> None:
        """One frame of markers: mapped; published in imitate, recorded in imitate and record."""
        with self._lock:
            self.counts["frames"] += 1
            t = float(msg["t"])
            if t <= self.last_t:          # a late or repeated frame: the newer one already counted
                self.counts["out_of_order"] += 1
                return
            self.last_t = t
            mapped = self.corr.update(t, msg["points"])
            if mapped is None:
                self.counts["unmapped"] += 1
                return
            self.last_mapped = {"t": t, "position": list(mapped.position), "scale": mapped.scale,
                                "arm_length_m": mapped.arm_length, "head_neck_m": mapped.head_neck}
            mode = self.mode
            if mode in FOLLOW_MODES:
                if time.time() - t > self.options.stale:
                    self.counts["stale"] += 1
                else:
                    self.target_pub.put({"t": time.time(), "kind": "effector", "position": list(mapped.position),
                                         "cause_t": t})
                    self.counts["targets"] += 1
            if mode in LEARN_MODES:
                self.demo.append((t, mapped.position))

    def on_mode(self, old: str, new: str) -> None:
        with self._lock:
            if new in LEARN_MODES and old not in LEARN_MODES:
                self.demo = []
                self.corr.reset()   # a new demonstration may be a new person
            if old in LEARN_MODES and new not in LEARN_MODES:
                demo, self.demo = self.demo, []
                if self.options.learn:
                    self._jobs.put((self._learn, demo, None))
                    self.wake.set()

    def tick(self, now: float) -> None:
        while True:
            try:
                handler, request, done = self._jobs.get_nowait()
            except queue.Empty:
                return
            try:
                reply = handler(request)
            except (ValueError, RuntimeError) as exc:
                if done is None:
                    self.counts["learn_failed"] += 1
                    self.log.warning("learning the demonstration: %s", exc)
                else:
                    done.set_exception(exc)
                continue
            if done is not None:
                done.set_result(reply)

    # -- learning ------------------------------------------------------------------------------------------
    def _motions(self, op: str, request: dict) -> dict:
        return self.bus.call(self.bus.keys.srv("motions", self.options.motions or self.options.robot, op),
                             request, timeout=MOTIONS_S)

    def _rehearse(self, t: np.ndarray, points: np.ndarray) -> Rehearsal:
        with self._lock:
            joints = self.joints
        start = None
        if joints is not None and all(n in joints for n in self.model.names):
            start = [joints[n] for n in self.model.names]
        plan = rehearse(self.model, t, points, start)
        self.counts["rehearsals"] += 1
        self.last_rehearsal = plan.summary()
        return plan

    def _learn(self, demo: list[tuple[float, tuple[float, float, float]]]) -> dict:
        """A recorded demonstration → a smoothed program, rehearsed, then into the movement library."""
        if len(demo) < self.options.min_points:
            self.counts["too_short"] += 1
            self.log.info("demonstration of %d frames: too short to learn (--min-points %d)", len(demo),
                          self.options.min_points)
            return {}
        t = np.array([d[0] for d in demo])
        name = time.strftime("imitation-%Y%m%d-%H%M%S", time.localtime(t[0])) + f"-{int(t[0] * 1000) % 1000:03d}"
        program = {"name": name, "kind": "effector", "frame": "base", "t": (t - t[0]).tolist(),
                   "points": [list(p) for _, p in demo]}
        self._motions("put", {"name": name, "program": program})
        self._motions("edit", {"name": name, "edit": "smooth"})
        smooth = self._motions("get", {"name": name})["program"]
        smoothing = "smooth"
        if oversmoothed(np.array(program["points"]), np.array(smooth["points"])):   # common/smoothing.py says why
            self._motions("undo", {"name": name})
            self._motions("edit", {"name": name, "edit": "resample"})
            self._motions("edit", {"name": name, "edit": "smooth"})
            smooth = self._motions("get", {"name": name})["program"]
            smoothing = "resample, smooth"
        plan = self._rehearse(np.array(smooth["t"]), np.array(smooth["points"]))
        added = self._motions("library_add", {"name": name})
        entry = {"program": name, "frames": len(demo), "duration_s": float(t[-1] - t[0]), "smoothing": smoothing,
                 "action": added["action"],
                 "movement": added["movement"], "count": added["count"], "distance": added["distance"],
                 "threshold": added["threshold"], "movements": added["movements"], "rehearsal": plan.summary()}
        self.learnt = (self.learnt + [entry])[-10:]
        self.counts["learnt"] += 1
        self.log.info("learnt %s: %s %s (distance %s, threshold %.4f); rehearsal %s", name, added["action"],
                      added["movement"], added["distance"], added["threshold"],
                      "reachable" if plan.reachable else f"unreachable {plan.summary()['unreachable']}")
        return entry

    def op_rehearse(self, request: dict) -> dict:
        """``{name?}`` (a program of the motions service; default its selected one) or ``{t, points}``."""
        if "points" in request:
            t, points = request.get("t"), request["points"]
            name = None
        else:
            got = self._motions("get", {"name": request["name"]} if request.get("name") else {})["program"]
            if got["kind"] != "effector":
                raise ValueError(f"name: rehearsal takes an effector program; {got['name']} is {got['kind']}")
            t, points, name = got["t"], got["points"], got["name"]
        try:
            t_arr = np.asarray(t, dtype=float).reshape(-1)
            p_arr = np.asarray(points, dtype=float).reshape(-1, 3)
        except (TypeError, ValueError):
            raise ValueError("points: expected [[x, y, z], ...] m and t: [s, ...], one time per point") from None
        finite = bool(np.all(np.isfinite(t_arr)) and np.all(np.isfinite(p_arr)))
        if len(t_arr) != len(p_arr) or not len(t_arr) or not finite or np.any(np.diff(t_arr) <= 0):
            raise ValueError("t: expected increasing finite times, one per point")
        plan = self._rehearse(t_arr - t_arr[0], p_arr)
        step = max(1, int(math.ceil(len(plan.t) / MAX_REPLY_POINTS)))
        return {**plan.summary(), "name": name, "t": plan.t[::step].tolist(),
                "predicted": np.round(plan.predicted[::step], 6).tolist()}

    # -- status --------------------------------------------------------------------------------------------
    def status(self) -> dict:
        with self._lock:
            return {"robot": self.options.robot, "entity": self.options.entity, "mirror": self.options.mirror,
                    "body": self.model.profile.name, "recording": len(self.demo), "mapped": self.last_mapped,
                    "correspondence": dict(self.corr.counts), **self.counts,
                    "learnt": list(self.learnt), "rehearsal": self.last_rehearsal}
