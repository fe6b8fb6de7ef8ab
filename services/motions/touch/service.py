"""``sbd run touch --robot R [--user NAME] [--data-dir DIR] [--motions ID] [--close-after 0.5] [--ignore P,...]``:
touch programming of a keyframe motion (seed 002, docs/TOUCH.md §6).

- consumes ``touch/R`` (edges → patterns), ``joints/R`` and ``state/R`` (the recorded actual evolution and the
  joints read back while teaching), ``target/R`` (which program played when), ``program/R`` (the program
  selected and whether it plays);
- ``srv/touch/R/pick {t, name?}``: the instant of the motion the next touches change (the nearest keyframe
  within ``--snap`` s, else a new one there); the robot is posed there (``--show``);
- a touch pattern closed while an instant is picked is interpreted in the context of that instant and applied
  through ``srv/motions/<motions>/edit`` ``set_keyframe`` (a new, undo-able version);
- ``srv/touch/R/teach {on?, limp?}``: teaching on (toggles without ``on``): a misread just applied is undone,
  the robot is posed where it was before and goes limp (``cmd`` ``limp``; ``limp`` false or a list of joints
  to leave the others held); the next move of the limp robot, read back from ``joints/R``, or the next
  ``srv/touch/R/slider {name, position}`` is the intended change: an example of the user's (stored at once)
  and the keyframe's new value. Outside teaching a slider sets the keyframe's joints (no example);
- ``--box BOX``: a press of the box's ``--teach-button`` (``device/BOX/button``) toggles teaching as ``teach {}``.
"""
from __future__ import annotations

import queue
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from common.buttons import BUTTONS, TRAINING
from common.config import CommonOptions, option
from common.service import Service

from ..program import ProgramError, parse_program, sample
from .context import Recorder
from .examples import ExampleStore, check_user
from .interpreter import BETAS, COMPOSE, Context, Example, Interpreter, TouchError
from .patterns import CLOSE_AFTER_S, MAX_PRESS_S, PatternBuilder, TouchPattern
from .teaching import MOVE_TOL, SETTLE_S, STILL_TOL, MoveWatcher

REPLY_S = 5.0        # s a queryable waits for the loop to do its request
POSE_TOL = 0.05      # rad: the robot has reached the posture it was sent to (before it goes limp); ours
POSE_S = 3.0         # s the robot gets to reach it at most; ours
MOTIONS_S = 3.0      # s a call to the motions service may take
SHOWN_TOL = 0.01     # rad: the robot shows the posture it was sent; ours
PLAYING_S = 0.25     # s after the last target during which the motion still counts as playing; ours


@dataclass
class TouchOptions(CommonOptions):
    robot: str = option("op3", "robot id: touch/, joints/, state/, target/, program/<robot>; cmd/<robot>", id=True)
    user: str = option("default", "whose examples are taught and used (seed 002: touching depends on the user)",
                       id=True)
    data_dir: str | None = option(None, "where the users' examples live (default data/<robot>/touch)")
    motions: str | None = option(None, "id of the motions service that holds the program (default: the robot)",
                                 id=True)
    close_after: float = option(CLOSE_AFTER_S, "s after the last release that close a touch pattern", gt=0)
    max_press: float = option(MAX_PRESS_S, "s: a press held longer is a contact, not a touch", gt=0)
    ignore: list[str] = option([], "sensors never part of a pattern (shell patterns, e.g. '*ank_roll/bottom')")
    beta: str = option("normalised", "the interpreter's β (docs/TOUCH.md §3)", choices=BETAS)
    compose: str = option("sum", "a combination of sensors never taught whole: the sum of its taught parts' readings, "
                          "or none (the seed's rule alone; docs/TOUCH.md §3.1)", choices=COMPOSE)
    snap: float = option(0.1, "s: a pick this close to a keyframe picks the keyframe", ge=0)
    show: bool = option(True, "pose the robot at the picked instant and after each change")
    move_tol: float = option(MOVE_TOL, "rad: teaching, a limp joint this far from where it was has been moved",
                             gt=0)
    still_tol: float = option(STILL_TOL, "rad: teaching, joints that changed less over --settle are still", gt=0)
    settle: float = option(SETTLE_S, "s: teaching, the limp robot still this long ends the move", gt=0)
    box: str | None = option(None, "the teaching box whose --teach-button toggles teaching (device/<box>/button)",
                             id=True)
    teach_button: str = option(TRAINING, "the box's button that toggles teaching", choices=BUTTONS)


@dataclass
class Pick:
    """The instant the touches change: the program version, its time, the posture there, the context."""

    program: str
    version: int
    t: float
    keyframe: bool          # t is one of the program's keyframes (else set_keyframe inserts one)
    names: tuple[str, ...]  # the program's joints
    posture: np.ndarray     # the program's posture at t (program joint order)
    context: Context        # from the recorded evolution (body joint order)
    duration: float


class TouchService(Service):
    name = "touch"
    Options = TouchOptions
    rate_hz = 20.0

    def __init__(self, options: TouchOptions) -> None:
        super().__init__(options)
        o = options
        check_user(o.user)
        self.dir = Path(o.data_dir or f"data/{o.robot}/touch")
        self.builder = PatternBuilder(o.close_after, o.max_press, tuple(o.ignore))
        self.recorder = Recorder()
        self._lock = threading.Lock()            # recorder, joints and program, written on Zenoh's threads
        self._requests: queue.SimpleQueue = queue.SimpleQueue()
        self._edges: queue.SimpleQueue = queue.SimpleQueue()
        self.names: tuple[str, ...] | None = None  # the body's joints (the interpreter's order)
        self.joints: tuple[float, np.ndarray] | None = None
        self.program_msg: dict | None = None
        self.last_target = -float("inf")            # wall time the last target arrived
        self.interpreter: Interpreter | None = None
        self.store: ExampleStore | None = None
        self.pick: Pick | None = None
        self.pending: TouchPattern | None = None      # the last pattern at this pick: what a teaching explains
        self.applied: dict | None = None              # the last interpretation applied {version, before}
        self.teaching = False
        self.limp: list[str] = []
        self.posing: tuple[np.ndarray, float] | None = None   # (body posture, deadline) before going limp
        self.watcher: MoveWatcher | None = None
        self.showing: tuple[list[str], list[float], float, bool] | None = None   # (joints, positions, deadline,
                                                                                  # sent once)
        self._next_show = 0.0
        self.last: dict | None = None
        self.last_button: dict | None = None
        self.counts = {"patterns": 0, "interpreted": 0, "unknown": 0, "applied": 0, "unpicked": 0,
                       "while_playing": 0, "teachings": 0, "sliders": 0, "picks": 0, "button": 0,
                       "other_buttons": 0}

    def default_id(self) -> str:
        return self.options.robot

    # -- wiring ------------------------------------------------------------------------------------------
    def setup(self) -> None:
        r = self.options.robot
        self.cmd = self.publisher("cmd", r)
        self.bus.subscribe("touch", lambda k, m: (self._edges.put(m), self.wake.set()), r)
        self.bus.subscribe("joints", self._on_joints, r)
        self.bus.subscribe("state", self._on_state, r)
        self.bus.subscribe("target", self._on_target, r)
        self.bus.subscribe("program", self._on_program, r)
        for op, handler in (("pick", self.op_pick), ("teach", self.op_teach), ("slider", self.op_slider)):
            self.bus.queryable(self.bus.keys.srv(self.name, self.id, op), self._on_loop(handler))
        if self.options.box:
            self.bus.subscribe("device/button", self._on_button, self.options.box)

    def _on_button(self, key: str, msg: dict) -> None:
        """The box's teach button, pressed: teaching toggles as ``teach {}`` does (on the loop's thread; its
        reply, or why not, goes to status ``last_button``)."""
        if msg["button"] != self.options.teach_button:
            self.counts["other_buttons"] += 1   # the box's other buttons are ui-buttons' (docs/TOUCH.md §6)
        elif msg["pressed"]:
            self._requests.put((self._button_teach, {}, Future()))
            self.wake.set()

    def _button_teach(self, request: dict) -> dict:
        self.counts["button"] += 1
        try:
            self.last_button = {"t": time.time(), **self.op_teach(request)}
        except (TouchError, ProgramError, RuntimeError) as exc:   # nothing picked yet, the motions service gone
            self.last_button = {"t": time.time(), "error": str(exc)}
            self.log.warning("teach button: %s", exc)
        return self.last_button

    def _on_loop(self, handler: Callable[[dict], dict]) -> Callable[[dict], dict]:
        """A queryable whose work runs on the loop's thread (it calls the motions service, which must not be
        done from Zenoh's callback thread, and the loop owns the cycle's state)."""
        def call(request: dict) -> dict:
            done: Future = Future()
            self._requests.put((handler, request, done))
            self.wake.set()
            return done.result(REPLY_S)
        return call

    def _on_joints(self, key: str, msg: dict) -> None:
        with self._lock:
            names, q = tuple(msg["name"]), np.asarray(msg["position"], float)
            if self.names is None:
                self.names = names
            if names == self.names:
                self.joints = (float(msg["t"]), q)
            self.recorder.joints(self.options.robot, msg["t"], names, q)
        if self.watcher is not None or self.posing is not None:
            self.wake.set()

    def _on_state(self, key: str, msg: dict) -> None:
        with self._lock:
            self.recorder.state(self.options.robot, msg["t"], msg.get("orientation"), msg.get("cog_velocity"))

    def _on_target(self, key: str, msg: dict) -> None:
        if msg.get("kind") == "joints":
            with self._lock:
                self.recorder.target(self.options.robot, msg["t"], msg.get("dataset"))
                self.last_target = time.time()

    def _on_program(self, key: str, msg: dict) -> None:
        with self._lock:
            self.program_msg = msg

    # -- the loop ----------------------------------------------------------------------------------------
    def tick(self, now: float) -> None:
        while True:
            try:
                handler, request, done = self._requests.get_nowait()
            except queue.Empty:
                break
            try:
                done.set_result(handler(request))
            except Exception as exc:   # the caller gets it as an error reply
                done.set_exception(exc)
        while True:
            try:
                edge = self._edges.get_nowait()
            except queue.Empty:
                break
            self.builder.edge(edge["sensor"], edge["pressed"], edge["t"])   # repeats counted by the builder
        pattern = self.builder.poll(now)
        if pattern is not None:
            self._on_pattern(pattern)
        self._teach_by_hand(now)
        self._keep_showing(now)

    def _on_pattern(self, p: TouchPattern) -> None:
        try:
            self._handle(p)
        except (TouchError, ProgramError, RuntimeError) as exc:   # the motions service refused or is gone
            self.last = {"touch": p.durations, "error": str(exc)}
            self.log.warning("touch %s: %s", p.durations, exc)
        finally:   # counted once handled: whoever waits on the count reads what it did
            self.counts["patterns"] += 1

    def _handle(self, p: TouchPattern) -> None:
        if self._playing():   # a foot stepping, a hand brushing the robot while it plays: not a touch on an instant
            self.counts["while_playing"] += 1
            return
        pick = self.pick
        if pick is None:
            self.counts["unpicked"] += 1
            self.last = {"touch": p.durations, "error": "no instant picked (srv/touch/<robot>/pick)"}
            return
        self.pending = p
        if self.teaching:   # the pattern whose meaning the user shows next
            self.last = {"touch": p.durations, "teaching": True}
            return
        it = self._interpreter()
        got = it.query(p.durations, pick.context)
        self.counts["interpreted"] += 1
        mod = self._to_program(got.modification, pick.names)
        last = {"touch": p.durations, "known": got.known, "examples": int(got.used.size),
                "parts": [list(part) for part in got.parts],   # composed: the taught parts summed (§3.1)
                "modification": dict(zip(pick.names, mod.tolist())), "t": pick.t, "program": pick.program}
        self.applied = None
        if not got.known:   # no example applies: nothing changes (the w = 0 rule)
            self.counts["unknown"] += 1
        else:
            before = pick.posture
            last["version"] = self._set_keyframe(pick, before + mod)
            self.applied = {"version": last["version"], "before": before}
            self.counts["applied"] += 1
        self.last = last   # whole, once it is done: status is read from other threads

    def _playing(self) -> bool:
        """Targets are coming, or program/<robot> said it plays after the last one (it is republished once a
        second, so a message older than the last target may be from before the play ended)."""
        with self._lock:
            msg, last = self.program_msg, self.last_target
        return time.time() - last < PLAYING_S or bool(msg and msg["playing"] and msg["t"] > last)

    def _teach_by_hand(self, now: float) -> None:
        if self.posing is not None:
            posture, deadline = self.posing
            with self._lock:
                joints = self.joints
            reached = joints is not None and np.max(np.abs(joints[1] - posture)) <= POSE_TOL
            if reached or now >= deadline:
                self.posing = self.showing = None   # a joints command would engage the joints again
                self.cmd.put({"t": time.time(), "kind": "limp", "name": list(self.limp)})
                self.watcher = MoveWatcher(joints[1] if joints is not None else posture, self.options.move_tol,
                                           self.options.still_tol, self.options.settle)
            return
        if self.watcher is None:
            return
        with self._lock:
            joints = self.joints
        if joints is None:
            return
        final = self.watcher.update(*joints)
        if final is None:
            return
        shown = self.watcher.shown(final)
        self.watcher = None
        pick = self.pick
        limp = np.array([n in self.limp for n in self.names])
        body_before = self._to_body(pick.posture, pick.names, final)
        mod = np.where(shown & limp, final - body_before, 0.0)
        self._teach(self._to_program(mod, pick.names), "limp")

    # -- operations (on the loop's thread) ---------------------------------------------------------------
    def op_pick(self, request: dict) -> dict:
        t = request.get("t")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not np.isfinite(t) or t < 0:
            raise TouchError(f"t: expected the instant (program s >= 0), got {t!r}")
        # the motions service is asked: its program/<robot> may be up to a second old
        name = request.get("name") or self._motions("list", {}).get("selected")
        if not isinstance(name, str):
            raise TouchError("name: no program given and none selected (program/<robot>)")
        got = self._motions("get", {"name": name})
        prog = parse_program(got["program"])
        if prog.kind not in ("keyframes", "joints"):
            raise TouchError(f"name: {name} is an {prog.kind} program; touches change joint programs")
        if self.names is None:
            raise TouchError(f"joints/{self.options.robot}: no joints seen yet")
        unknown = [n for n in prog.names if n not in self.names]
        if unknown:
            raise TouchError(f"name: {name}'s joints {unknown} are not {self.options.robot}'s")
        t = min(float(t), prog.duration)
        near = int(np.argmin(np.abs(prog.t - t)))
        keyframe = bool(abs(prog.t[near] - t) <= self.options.snap)
        if keyframe:
            t = float(prog.t[near])
        with self._lock:
            try:
                evo = self.recorder.evolution(name, got["version"], prog.duration, self.names)
            except TouchError as exc:
                raise TouchError(f"pick: play {name} first (the context is what the robot did): {exc}") from None
        self._end_teaching()
        self.pick = Pick(name, int(got["version"]), t, keyframe, tuple(prog.names), sample(prog, t)[0],
                         evo.at(t), prog.duration)
        self.pending = self.applied = None
        self.builder.reset()
        self.counts["picks"] += 1
        self._show(self.pick)
        c = self.pick.context
        return {"program": name, "version": self.pick.version, "t": t, "keyframe": keyframe,
                "context": {"joints": dict(zip(self.names, c.joints.tolist())),
                            "orientation": c.orientation.tolist(), "cog_velocity": c.cog_velocity.tolist()}}

    def op_teach(self, request: dict) -> dict:
        on = request.get("on", not self.teaching)
        if not isinstance(on, bool):
            raise TouchError(f"on: expected true or false, got {on!r}")
        if not on:
            self._end_teaching()
            return {"teaching": False}
        pick = self._picked()
        limp = request.get("limp", True)
        if limp is True:
            limp = list(pick.names)
        elif limp is False:
            limp = []
        elif not isinstance(limp, list) or any(n not in pick.names for n in limp):
            raise TouchError(f"limp: expected true, false or joints of {pick.program} {list(pick.names)}, "
                             f"got {limp!r}")
        if self.applied is not None:   # the misread goes: what is taught replaces it
            current = self._motions("get", {"name": pick.program})["current"]
            if current == self.applied["version"]:
                pick.version = int(self._motions("undo", {"name": pick.program})["version"])
                pick.posture = self.applied["before"]
            self.applied = None
        self.teaching, self.limp = True, list(limp)
        self._show(pick)
        if limp:
            with self._lock:
                now_q = self.joints[1] if self.joints is not None else None
            self.posing = (self._to_body(pick.posture, pick.names, now_q), time.time() + POSE_S)
        return {"teaching": True, "limp": self.limp,
                "touch": self.pending.durations if self.pending is not None else None}

    def op_slider(self, request: dict) -> dict:
        pick = self._picked()
        names, pos = request.get("name"), request.get("position")
        if not isinstance(names, list) or not isinstance(pos, list) or len(names) != len(pos) or not names:
            raise TouchError("name/position: expected a list of joints and one position (rad) per joint")
        for k, (n, v) in enumerate(zip(names, pos)):
            if n not in pick.names:
                raise TouchError(f"name[{k}]: {n!r} is not a joint of {pick.program}")
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v):
                raise TouchError(f"position[{k}]: expected a number (rad), got {v!r}")
        self.counts["sliders"] += 1
        target = pick.posture.copy()
        for n, v in zip(names, pos):
            target[pick.names.index(n)] = float(v)
        if self.teaching:
            return self._teach(target - pick.posture, "slider")
        version = self._set_keyframe(pick, target)
        self.applied = None
        return {"version": version, "example": False}

    # -- helpers -----------------------------------------------------------------------------------------
    def _teach(self, mod: np.ndarray, source: str) -> dict:
        """The pending pattern means ``mod`` (program joints) at the picked instant: a new example, stored before
        the keyframe takes the taught value."""
        pick = self._picked()
        if self.pending is None:
            raise TouchError("teach: no touch pattern to explain (touch the robot, then show its meaning)")
        it = self._interpreter()
        body_mod = np.zeros(len(self.names))
        for n, v in zip(pick.names, mod):
            body_mod[self.names.index(n)] = v
        ex = Example(self.pending.durations, pick.context, body_mod)
        it.add(ex)
        self.store.append(ex, time.time(), program=pick.program, version=pick.version, instant=pick.t,
                          source=source)
        version = self._set_keyframe(pick, pick.posture + mod)
        self.counts["teachings"] += 1
        self.last = {"touch": self.pending.durations, "taught": dict(zip(pick.names, mod.tolist())),
                     "source": source, "version": version, "t": pick.t, "program": pick.program}
        self.pending = None
        self._end_teaching()
        return {"version": version, "example": True, "examples": len(it)}

    def _end_teaching(self) -> None:
        """Teaching off; limp joints are held again where the keyframe now is."""
        was_limp = bool(self.limp) and self.teaching
        self.teaching, self.posing, self.watcher = False, None, None
        self.limp = []
        if was_limp and self.pick is not None:
            self._show(self.pick, force=True)

    def _picked(self) -> Pick:
        if self.pick is None:
            raise TouchError("pick: no instant picked (srv/touch/<robot>/pick {t})")
        return self.pick

    def _interpreter(self) -> Interpreter:
        if self.interpreter is None:
            if self.names is None:
                raise TouchError(f"joints/{self.options.robot}: no joints seen yet")
            self.store = ExampleStore(self.dir, self.options.user, self.names)
            examples, report = self.store.load()
            for problem in report.problems:
                self.log.warning("examples of %s: %s", self.options.user, problem)
            self.interpreter = Interpreter(self.names, beta=self.options.beta, compose=self.options.compose)
            self.interpreter.extend(examples)
        return self.interpreter

    def _to_program(self, body: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
        return np.array([body[self.names.index(n)] for n in names])

    def _to_body(self, posture: np.ndarray, names: tuple[str, ...], rest: np.ndarray | None) -> np.ndarray:
        out = np.zeros(len(self.names)) if rest is None else np.array(rest, float)
        for n, v in zip(names, posture):
            out[self.names.index(n)] = v
        return out

    def _set_keyframe(self, pick: Pick, posture: np.ndarray) -> int:
        reply = self._motions("edit", {"name": pick.program, "edit": "set_keyframe",
                                       "args": {"t": pick.t, "position": posture.tolist(),
                                                "name": list(pick.names)}})
        pick.version, pick.posture, pick.keyframe = int(reply["version"]), np.array(posture, float), True
        self._show(pick)
        return pick.version

    def _show(self, pick: Pick, force: bool = False) -> None:
        """Pose the robot at the picked instant (limp joints stay limp while teaching by hand): the command is
        repeated every tick until the robot is there (a device's watchdog holds a robot whose commands stop)."""
        if not (self.options.show or force):
            return
        names = [n for n in pick.names if not (self.teaching and n in self.limp and self.watcher is not None)]
        if names:
            self.showing = (names, [float(pick.posture[pick.names.index(n)]) for n in names],
                            time.time() + POSE_S, False)

    def _keep_showing(self, now: float) -> None:
        if self.showing is None:
            return
        names, pos, deadline, sent = self.showing
        with self._lock:
            joints, body = self.joints, self.names
        # sent once at least: a limp joint already where it should be is engaged only by a command naming it
        if now >= deadline or self._playing() or (sent and joints is not None and max(
                abs(joints[1][body.index(n)] - v) for n, v in zip(names, pos)) <= SHOWN_TOL):
            self.showing = None
            return
        if now >= self._next_show:   # once a period: touch edges wake the loop more often
            self.cmd.put({"t": now, "kind": "joints", "name": names, "position": pos})
            self._next_show = now + 1.0 / self.rate_hz
            self.showing = (names, pos, deadline, True)

    def _motions(self, op: str, request: dict) -> dict:
        return self.bus.call(self.bus.keys.srv("motions", self.options.motions or self.options.robot, op),
                             request, timeout=MOTIONS_S)

    def status(self) -> dict:
        p = self.pick
        return {"robot": self.options.robot, "user": self.options.user, "teaching": self.teaching,
                "limp": list(self.limp), "watching": self.watcher is not None,
                "pick": None if p is None else {"program": p.program, "version": p.version, "t": p.t,
                                                "keyframe": p.keyframe},
                "examples": len(self.interpreter) if self.interpreter is not None else None,
                "pending": self.pending.durations if self.pending is not None else None,
                "last": self.last, "last_button": self.last_button, "counts": dict(self.counts),
                "patterns": vars(self.builder.counts).copy()}


__all__ = ["TouchService", "TouchOptions"]
