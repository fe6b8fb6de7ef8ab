"""What the dashboard shows, kept from bus messages and status replies. Pure: no Zenoh, no HTTP; time injected.

Every ``now`` here is the dashboard's own clock (``time.time()`` in the service), never a sender's ``t``: trails,
ages and the patch timeline then never mix the clocks of different machines. The methods are called from Zenoh's
threads, the poller and the HTTP threads at once, so one lock guards everything.

The shapes handed to the page (JSON, see ``live``, ``status`` and ``snapshot``) are documented in
``services/dashboard/README.md``.
"""
from __future__ import annotations

import math
import threading
import zlib
from collections import deque
from dataclasses import dataclass
from typing import Any

from bodies import ArticulatedBody
from bodies.articulated import FACES
from common.config import check_fields, option

PROGRAM_FIELDS = ("mode", "program", "version", "playing", "progress", "recording", "starts_in")  # program/<robot>
RECORDING_MAX = 20_000  # points of a live recording kept (a program's own limit, docs/MOTIONS.md §1)
RECORDING_SENT = 400    # at most this many of them in each live frame (evenly picked, the newest always); ours
# Entity colours, told apart by most colour-blind readers (Okabe and Ito's palette, grey and the axes' red and
# green left out: grey is the page's "not heard yet", red and green are the x and y axes).
PALETTE = ("#0072b2", "#e69f00", "#cc79a7", "#56b4e9", "#6a3d9a", "#d55e00", "#8c564b", "#1b9e77")

# Fields of a matcher's status reply that the page shows (docs/WIRE.md §8).
MATCHER_FIELDS = ("robot", "role", "mode", "match", "patch_switches", "datasets", "frames", "seconds",
                  "recording", "playing", "algorithm", "features", "problems")


@dataclass(frozen=True)
class DashboardConfig:
    arena_m: float = option(6.0, gt=0)  # side of the square arena centred on the origin, m (the simulated 6×6 m arena)
    trail_s: float = option(5.0, gt=0)  # pose trails cover this many seconds (our choice)
    # at most one trail point per this many seconds (our choice: the page's 25 Hz)
    trail_step_s: float = option(0.04, gt=0)
    joints_s: float = option(10.0, gt=0)  # joint plots cover this many seconds (our choice)
    joints_step_s: float = option(0.04, gt=0)  # at most one joint plot point per this many seconds (our choice)
    stale_s: float = option(1.0, gt=0)  # a pose/joints older than this is drawn stale (our choice: trackers run ≥10 Hz)
    # a stale pose fades out over this many seconds, then leaves the arena until it is heard again (our choice)
    fade_s: float = option(3.0, gt=0)
    # each live frame repeats the trail's last this many seconds, so a page that missed frames (a busy machine,
    # a full SSE queue) still draws the path at the pose rate, not straight lines across the gap (our choice)
    trail_sent_s: float = option(1.0, gt=0)
    forget_s: float = option(300.0, gt=0)  # an entity silent this long leaves the page (our choice)
    # a matcher silent this long is shown as not answering (our choice: 3 polls)
    matcher_silent_s: float = option(1.5, gt=0)
    timeline_len: int = option(200, gt=0)  # patch switches kept for the timeline (our choice)
    # a drag must move this far before its direction is the heading (our choice)
    drag_step_m: float = option(0.02, gt=0)

    def __post_init__(self) -> None:
        check_fields(self, ValueError, "DashboardConfig.{}")


def body_view(body: ArticulatedBody) -> dict:
    """What the page needs to draw an arm or humanoid (``GET /api/body/<robot>``): its links in tree order with
    their frames, hinges and boxes (docs/BODIES.md §2), the tool centre point and the touch faces."""
    tcp = body.tcp
    return {"name": body.name, "kind": body.kind, "floating": body.floating, "start_height": body.start_height,
            "joints": list(body.names), "rest": body.rest, "faces": list(FACES),
            "tcp": {"link": tcp[0], "pos": list(tcp[1])} if tcp else None,
            "links": [{"name": k.name, "parent": k.parent, "pos": list(k.pos), "quat": list(k.quat),
                       "joint": k.joint, "axis": list(k.axis), "size": list(k.size) if k.size else None,
                       "geom_pos": list(k.geom_pos)} for k in body.links]}


class _Track:
    """One entity's newest pose and its trail of ``(now, x, y)``."""

    __slots__ = ("msg", "received", "count", "trail")

    def __init__(self) -> None:
        self.msg: dict = {}
        self.received = -math.inf
        self.count = 0
        self.trail: deque[tuple[float, float, float]] = deque()


class _JointTrack:
    """One entity's newest joints and their history ``(now, positions)`` for the plot."""

    __slots__ = ("msg", "received", "count", "names", "history")

    def __init__(self) -> None:
        self.msg: dict = {}
        self.received = -math.inf
        self.count = 0
        self.names: list[str] = []
        self.history: deque[tuple[float, list[float]]] = deque()


def _r(value: float, digits: int = 4) -> float:
    return round(float(value), digits)


def clean(value: Any) -> Any:
    """``value`` with every non-finite float replaced by None (JSON has no NaN) and tuples made lists."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [clean(v) for v in value]
    return value


def _evenly(n: int, k: int) -> list[int]:
    """``k`` indices spread evenly over ``range(n)``, the first and the last included."""
    return [round(i * (n - 1) / (k - 1)) for i in range(k)]


ACTION_FLASH_S = 2.0  # s an action sent to a robot stays in the live frames, for the page to flash (our choice)


class DashboardState:
    """See the module docstring."""

    def __init__(self, config: DashboardConfig | None = None) -> None:
        self.config = config or DashboardConfig()
        self._lock = threading.Lock()
        self._poses: dict[str, _Track] = {}
        self._joints: dict[str, _JointTrack] = {}
        self._matchers: dict[str, dict] = {}     # id -> kept status fields + "answered" (now)
        self._switches: dict[str, int] = {}       # id -> patch_switches last seen
        self._datasets: dict[str, dict] = {}      # id -> {"datasets": [...], "recording": ...}
        self._timeline: deque[dict] = deque(maxlen=int(self.config.timeline_len))
        self._services: dict[tuple[str, str], dict] = {}
        self._anchors: dict[str, tuple[float, float]] = {}  # entity -> where its drag heading was last set
        self._targets: dict[str, tuple[dict, float]] = {}  # robot -> (newest effector target, now it came)
        self._touch: dict[str, set[str]] = {}  # robot -> sensors pressed now (from touch/<robot> edges)
        self._device_bodies: dict[str, str] = {}  # robot -> body its device's status names
        self._drag_theta: dict[str, float] = {}
        self._programs: dict[str, tuple[dict, float]] = {}  # robot -> (program/<robot>, now it came)
        self._recordings: dict[str, tuple[str, float, deque]] = {}  # robot -> (name, now it samples from, points)
        self._actions: deque[tuple[float, str, str, int]] = deque(maxlen=32)  # (now, robot, action, n) of action/*
        self._action_count = 0
        self._colours: dict[str, str] = {}  # entity -> its colour, for the whole session (see ``colour``)

    # -- inputs --------------------------------------------------------------------------------------------
    def on_pose(self, entity: str, msg: dict, now: float) -> None:
        """A valid ``pose/<entity>`` message arrived."""
        with self._lock:
            track = self._poses.setdefault(entity, _Track())
            track.msg, track.received = msg, now
            track.count += 1
            step = self.config.trail_step_s
            # one point per step-long slot of the clock: a 40 Hz tracker gives 25 points a second, not 20
            if not track.trail or math.floor(now / step) > math.floor(track.trail[-1][0] / step):
                track.trail.append((now, msg["x"], msg["y"]))
            self._trim(track.trail, now - self.config.trail_s)

    def on_joints(self, entity: str, msg: dict, now: float) -> None:
        """A valid ``joints/<entity>`` message arrived; a change of joint names restarts its plot."""
        with self._lock:
            track = self._joints.setdefault(entity, _JointTrack())
            if list(msg["name"]) != track.names:
                track.names = list(msg["name"])
                track.history.clear()
            track.msg, track.received = msg, now
            track.count += 1
            if not track.history or now - track.history[-1][0] >= self.config.joints_step_s:
                track.history.append((now, list(msg["position"])))
            self._trim(track.history, now - self.config.joints_s)

    def on_target(self, robot: str, msg: dict, now: float) -> None:
        """A ``target/<robot>``; effector targets are drawn (a point in the robot's base frame), another kind
        means the effector target is no longer the current one."""
        with self._lock:
            if msg.get("kind") == "effector":
                self._targets[robot] = (msg, now)
            else:
                self._targets.pop(robot, None)

    def on_action(self, robot: str, msg: dict, now: float) -> None:
        """A valid ``action/<robot>`` message: shown for ``ACTION_FLASH_S`` (actions.js flashes it)."""
        with self._lock:
            self._action_count += 1
            self._actions.append((now, robot, msg["action"], self._action_count))

    def on_touch(self, robot: str, msg: dict, now: float) -> None:
        """A ``touch/<robot>`` edge: the sensor is lit from its press to its release."""
        with self._lock:
            pressed = self._touch.setdefault(robot, set())
            (pressed.add if msg["pressed"] else pressed.discard)(msg["sensor"])

    def on_program(self, robot: str, msg: dict, now: float) -> None:
        """``program/<robot>``: the robot's motions session. A new ``recording`` starts the live recording
        drawn on the page (``state/<robot>.effector`` once its countdown is over); its end clears it."""
        with self._lock:
            self._programs[robot] = ({k: msg.get(k) for k in PROGRAM_FIELDS}, now)
            name = msg.get("recording")
            have = self._recordings.get(robot)
            if not name:
                self._recordings.pop(robot, None)
            elif have is None or have[0] != name:
                starts = now + max(0.0, float(msg.get("starts_in") or 0.0))
                self._recordings[robot] = (name, starts, deque(maxlen=RECORDING_MAX))

    def on_state(self, robot: str, msg: dict, now: float) -> None:
        """``state/<robot>``: its ``effector`` joins the robot's live recording, if one is running."""
        with self._lock:
            rec = self._recordings.get(robot)
            effector = msg.get("effector")
            if rec is None or now < rec[1] or not isinstance(effector, (list, tuple)) or len(effector) != 3:
                return
            rec[2].append([_r(v) for v in effector])

    def on_device_body(self, robot: str, body: str) -> None:
        """The body a device's status names for its robot (sim-arm, sim-humanoid, a servo chain's profile)."""
        with self._lock:
            self._device_bodies[robot] = body

    def device_bodies(self) -> dict[str, str]:
        with self._lock:
            return dict(self._device_bodies)

    def on_alive(self, service: str, instance: str, present: bool, now: float) -> None:
        """A liveliness token ``alive/<service>/<id>`` appeared (``present``) or went away."""
        with self._lock:
            entry = self._services.get((service, instance))
            if entry is None:
                entry = self._services[(service, instance)] = {"service": service, "id": instance,
                                                               "alive": present, "since": now, "first_seen": now}
            elif entry["alive"] != present:
                entry["alive"], entry["since"] = present, now

    def on_matcher_status(self, instance: str, reply: dict, now: float) -> bool:
        """A status reply of ``matcher/<instance>``; True when it shows new patch switches (a timeline entry).
        Several switches between two polls make one entry with their ``count``; a counter that went back
        (the matcher restarted) only becomes the new baseline."""
        with self._lock:
            kept = {k: reply.get(k) for k in MATCHER_FIELDS if k in reply}
            kept["answered"] = now
            self._matchers[instance] = kept
            switches = reply.get("patch_switches")
            if not isinstance(switches, int):
                return False
            before = self._switches.get(instance)
            self._switches[instance] = switches
            if before is None or switches <= before:
                return False
            match = reply.get("match") or {}
            self._timeline.append({"t": now, "matcher": instance, "robot": reply.get("robot", instance),
                                   "dataset": match.get("dataset"), "frame": match.get("frame"),
                                   "cost": match.get("cost"), "count": switches - before})
            return True

    def on_datasets(self, instance: str, reply: dict, now: float) -> None:
        """A ``datasets`` reply of ``matcher/<instance>``."""
        with self._lock:
            self._datasets[instance] = {"datasets": list(reply.get("datasets") or []),
                                        "recording": reply.get("recording"), "answered": now}

    def drag(self, entity: str, x: float, y: float, now: float, theta: float | None = None) -> dict:
        """The pose to publish for a marker dragged to ``(x, y)``: clamped inside the arena's walls; heading
        ``theta`` if given, else the drag's direction once it moved ``drag_step_m`` (mouse jitter keeps the
        last heading; a new drag starts from the entity's last known heading)."""
        half = self.config.arena_m / 2
        x, y = min(max(float(x), -half), half), min(max(float(y), -half), half)
        with self._lock:
            if theta is None:
                anchor = self._anchors.get(entity)
                if entity not in self._drag_theta:
                    track = self._poses.get(entity)
                    self._drag_theta[entity] = float(track.msg["theta"]) if track and track.msg else 0.0
                if anchor is None:
                    self._anchors[entity] = (x, y)
                elif math.hypot(x - anchor[0], y - anchor[1]) >= self.config.drag_step_m:
                    self._drag_theta[entity] = math.atan2(y - anchor[1], x - anchor[0])
                    self._anchors[entity] = (x, y)
                theta = self._drag_theta[entity]
            else:
                self._drag_theta[entity] = float(theta)
                self._anchors[entity] = (x, y)
        return {"t": now, "x": x, "y": y, "theta": float(theta)}

    def end_drag(self, entity: str) -> None:
        """The drag of ``entity`` ended: the next one starts from its last pose's heading."""
        with self._lock:
            self._anchors.pop(entity, None)
            self._drag_theta.pop(entity, None)

    # -- outputs -------------------------------------------------------------------------------------------
    def colour(self, entity: str) -> str:
        """The entity's colour for the whole session, whatever the mode and whichever page asks: the palette
        entry its name hashes to (so ``person`` and ``robot1`` keep theirs from one session to the next), the
        next free one if another entity of this session already has it."""
        with self._lock:
            return self._colour(entity)

    def _colour(self, entity: str) -> str:
        have = self._colours.get(entity)
        if have is None:
            taken = set(self._colours.values())
            start = zlib.crc32(entity.encode())  # not hash(): that one is salted per process
            free = [PALETTE[(start + k) % len(PALETTE)] for k in range(len(PALETTE))]
            have = self._colours[entity] = next((c for c in free if c not in taken), free[0])
        return have

    def robots(self) -> list[str]:
        """The robots that matchers drive (not draggable in play: the robot reacts on its own)."""
        with self._lock:
            return sorted({str(m["robot"]) for m in self._matchers.values() if m.get("robot")})

    def live(self, now: float, mode: str) -> dict:
        """The fast-changing part, sent to the page at its frame rate."""
        with self._lock:
            return self._live(now, mode)

    def status(self, now: float) -> dict:
        """The slow part (matchers, timeline, datasets, services), sent about twice a second."""
        with self._lock:
            return self._status(now)

    def snapshot(self, now: float, mode: str) -> dict:
        """Everything, with the trails and joint histories: what a page gets when it (re)connects."""
        with self._lock:
            trails, history = {}, {}
            for entity, track in self._poses.items():
                self._trim(track.trail, now - self.config.trail_s)
                trails[entity] = [[_r(t, 3), _r(x), _r(y)] for t, x, y in track.trail]
            for entity, jt in self._joints.items():
                self._trim(jt.history, now - self.config.joints_s)
                history[entity] = {"name": list(jt.names), "t": [_r(t, 3) for t, _ in jt.history],
                                   "position": [[_r(p) for p in pos] for _, pos in jt.history]}
            return {"live": self._live(now, mode), "status": self._status(now), "trails": trails,
                    "joint_history": history}

    # -- internals -----------------------------------------------------------------------------------------
    @staticmethod
    def _trim(items: deque, oldest: float) -> None:
        while items and items[0][0] < oldest:
            items.popleft()

    def _live(self, now: float, mode: str) -> dict:
        c = self.config
        poses = {}
        for entity, track in list(self._poses.items()):
            age = now - track.received
            if age > c.forget_s:
                del self._poses[entity]
                continue
            if age > c.stale_s + c.fade_s:  # faded out: gone from the arena until it is heard again
                continue
            m = track.msg
            recent = [[_r(t, 3), _r(x), _r(y)] for t, x, y in track.trail if t >= now - c.trail_sent_s]
            poses[entity] = {"x": _r(m["x"]), "y": _r(m["y"]), "theta": _r(m["theta"]), "t": m["t"],
                             "age": _r(age, 3), "stale": age > c.stale_s, "n": track.count,
                             "fade": _r(min(1.0, max(0.0, 1.0 - (age - c.stale_s) / c.fade_s)), 3),
                             "colour": self._colour(entity), "trail": recent}
        joints = {}
        for entity, jt in list(self._joints.items()):
            age = now - jt.received
            if age > c.forget_s:
                del self._joints[entity]
                continue
            joints[entity] = {"name": list(jt.names), "position": [_r(p) for p in jt.msg["position"]],
                              "age": _r(age, 3), "stale": age > c.stale_s, "n": jt.count}
        targets = {}
        for robot, (msg, received) in list(self._targets.items()):
            age = now - received
            if age > c.forget_s:
                del self._targets[robot]
                continue
            targets[robot] = {"position": [_r(p) for p in msg["position"]], "age": _r(age, 3),
                              "stale": age > c.stale_s}
        touch = {robot: sorted(s) for robot, s in self._touch.items() if s}
        programs = {}
        for robot, (msg, received) in list(self._programs.items()):
            age = now - received
            if age > c.forget_s:
                del self._programs[robot]
                continue
            programs[robot] = {**msg, "age": _r(age, 3), "stale": age > 2.5 * c.stale_s}  # republished at 1 Hz
        recordings = {}
        for robot, (name, _, points) in self._recordings.items():
            n = len(points)
            picked = list(points) if n <= RECORDING_SENT else [points[int(k)] for k in
                                                               _evenly(n, RECORDING_SENT)]
            recordings[robot] = {"name": name, "n": n, "points": picked}
        self._trim(self._actions, now - ACTION_FLASH_S)
        actions = [{"robot": r, "action": a, "age": _r(now - t, 3), "n": n} for t, r, a, n in self._actions]
        return {"now": _r(now, 3), "mode": mode, "poses": poses, "joints": joints, "targets": targets,
                "touch": touch, "programs": clean(programs), "recordings": recordings, "actions": actions}

    def _status(self, now: float) -> dict:
        c = self.config
        matchers = {}
        for instance, kept in sorted(self._matchers.items()):
            entry = {k: v for k, v in kept.items() if k != "answered"}
            entry["answered_age"] = _r(now - kept["answered"], 3)
            entry["answering"] = now - kept["answered"] <= c.matcher_silent_s
            matchers[instance] = entry
        datasets = {instance: {"datasets": d["datasets"], "recording": d["recording"]}
                    for instance, d in sorted(self._datasets.items())}
        services = sorted(({**s, "since": _r(s["since"], 3), "first_seen": _r(s["first_seen"], 3)}
                           for s in self._services.values()),
                          key=lambda s: (not s["alive"], s["service"], s["id"]))
        robots = sorted({str(m["robot"]) for m in self._matchers.values() if m.get("robot")})
        return clean({"now": _r(now, 3), "matchers": matchers, "timeline": list(self._timeline),
                      "datasets": datasets, "services": services, "robots": robots})
