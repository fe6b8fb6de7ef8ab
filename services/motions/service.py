"""``sbd run motions --robot R [--data-dir DIR] [--countdown 3] [--sim-robot R-sim] [--record effector|joints]
[--clock sim|wall] [--realtime 10]``:
motion programs — record, edit, play, one instance per robot (docs/MOTIONS.md).

- ``record`` (mode, or the ``record`` command word): after ``--countdown`` s, every ``state/R.effector``
  (``--record effector``) or ``joints/R`` (``--record joints``) is appended, at its own ``t``, to a new program;
  ``stop`` or leaving ``record`` ends it.
- edits (the ``edit`` op, or command words in any mode): each is a new version; the mode is kept.
- ``play`` (op, mode, or command word): ``target/<R or the sim robot>`` at the program's timestamps (on the twin's
  simulated time, ``--clock``; the player thread at a real-time priority where allowed, ``--realtime``); a version
  plays on the robot only after it was played through on ``--sim-robot`` (unless ``force``). What the robot
  did meanwhile (``state.effector`` or ``joints``) is stored beside the version.
- ``program/R`` (latched) is republished every second and on every change.

Queryables ``srv/motions/R/<op>``: list, get, put, edit, undo, redo, select, play, stop, delete, restore,
trash, export, import, library_match, library_add, status.
"""
from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np

from common.config import CommonOptions, option
from common.service import Service

from .library import DEFAULT_FEATURES, FEATURES, Library
from .player import REALTIME_PRIORITY, Player, PlayResult, SimClock, schedule
from .program import DIRECTIONS, EDITS, ProgramError, apply_edit, max_points
from .store import ProgramStore, Recording

REPUBLISH_S = 1.0   # program/<robot> is latched: republished at least this often (docs/WIRE.md §7)
# command words (docs/WIRE.md §10) → operations; the edits are the edit names themselves
WORDS = {"record": "record", "edit": "edit", "feedback": "edit", "play": "play", "replay": "play", "stop": "stop",
         "undo": "undo", "redo": "redo", "save": "save", "next": "next", "previous": "previous"}


def thin(n: int, most: int) -> list[int]:
    """Indices of at most ``most`` of ``n`` samples, evenly spread, the first and the last kept (what a long
    play performed is stored within one record)."""
    if n <= most:
        return list(range(n))
    return sorted({round(k * (n - 1) / (most - 1)) for k in range(most)})


@dataclass
class MotionsOptions(CommonOptions):
    robot: str = option("robot1", "robot id: records state/<robot> or joints/<robot>, plays target/<robot>",
                        id=True)
    data_dir: str | None = option(None, "where programs live (default data/<robot>/motions)")
    countdown: float = option(3.0, "seconds between the start of record and the first sample (PRESS: 3)", ge=0)
    sim_robot: str | None = option(None, "the simulated twin that plays a version before the robot may", id=True)
    record: str = option("effector", "what record stores", choices=("effector", "joints"))
    speed: float = option(1.0, "default play speed (a play's `speed` replaces it)", gt=0)
    library_threshold: float | None = option(None, "movement library: squared feature distance under which a "
                                             "movement updates its match (default: leave-one-out)", gt=0)
    library_features: str = option(DEFAULT_FEATURES, "movement library: its features (docs/MOTIONS.md §7)",
                                   choices=FEATURES)
    realtime: int = option(REALTIME_PRIORITY, "SCHED_FIFO priority of the player thread while it plays, where the "
                           "system allows it (0: the normal scheduler)", ge=0, le=99)
    clock: str = option("sim", "what a play on the simulated twin is timed by: its simulated time (state.sim_time; "
                        "wall time until it reports one) or wall time", choices=("sim", "wall"))


class MotionsService(Service):
    name = "motions"
    Options = MotionsOptions
    rate_hz = 20.0

    def __init__(self, options: MotionsOptions) -> None:
        super().__init__(options)
        self.store = ProgramStore(Path(options.data_dir or f"data/{options.robot}/motions"))
        self._lock = threading.RLock()
        self._commands: queue.SimpleQueue = queue.SimpleQueue()
        self.session = "idle"                # program/<robot>.mode
        self.selected: str | None = None
        self.recording: Recording | None = None
        self.record_from = 0.0               # wall time the countdown ends
        self.player: Player | None = None
        self.playing: dict | None = None     # {name, version, on, robot, performed: {t, points}}
        self.last_play: dict | None = None
        self.counts = {"recorded": 0, "edits": 0, "plays": 0, "refused": 0, "commands": 0, "unknown_commands": 0}
        self.sim_clock = SimClock()          # the simulated twin's time, from its state.sim_time
        self._next_publish = 0.0
        self._dirty = threading.Event()      # program/<robot> to republish at the next tick

    def default_id(self) -> str:
        return self.options.robot

    # -- wiring ------------------------------------------------------------------------------------------
    def setup(self) -> None:
        o = self.options
        with self._lock:
            for r in self.store.load_all():
                if r.problems:
                    self.log.warning("program %s: %s", r.name, "; ".join(r.problems))
            names = self.store.names()
            self.selected = names[-1] if names else None
            movements, report = self.store.load_library()
            for problem in report.problems:
                self.log.warning("library: %s", problem)
            self.library = Library(movements, self.options.library_threshold, self.options.library_features)
        self.pub_program = self.publisher("program", o.robot)
        self.pub_targets = {o.robot: self.publisher("target", o.robot)}
        robots = [o.robot]
        if o.sim_robot:
            self.pub_targets[o.sim_robot] = self.publisher("target", o.sim_robot)
            robots.append(o.sim_robot)
        for r in robots:
            self.bus.subscribe("state", lambda key, msg, r=r: self._on_sample(r, "effector", msg), r)
            self.bus.subscribe("joints", lambda key, msg, r=r: self._on_sample(r, "joints", msg), r)
        self.bus.subscribe("ui/command", self._on_command)
        ops: dict[str, Callable[[dict], dict]] = {
            "list": self.op_list, "get": self.op_get, "put": self.op_put, "edit": self.op_edit,
            "undo": lambda r: self._step(r, "undo"), "redo": lambda r: self._step(r, "redo"),
            "select": self.op_select, "play": self.op_play, "stop": self.op_stop, "delete": self.op_delete,
            "restore": self.op_restore, "trash": lambda r: {"trash": self.store.trash()},
            "export": self.op_export, "import": self.op_import, "record": self.op_record,
            "library_match": self.op_library_match, "library_add": self.op_library_add,
        }
        for op, handler in ops.items():
            self.bus.queryable(self.bus.keys.srv(self.name, self.id, op), self._locked(handler))
        self.publish_program(time.time())

    def _locked(self, handler: Callable[[dict], dict]) -> Callable[[dict], dict]:
        def call(request: dict) -> dict:
            with self._lock:
                reply = handler(request)
            self._changed()
            return reply
        return call

    # -- inputs ------------------------------------------------------------------------------------------
    def _on_sample(self, robot: str, channel: str, msg: dict) -> None:
        if channel == "effector" and robot == self.options.sim_robot and isinstance(msg.get("sim_time"), (int, float)):
            self.sim_clock.observe(float(msg["sim_time"]), float(msg["t"]))
        if channel == "effector":
            if "effector" not in msg:
                return
            point, names = msg["effector"], None
        else:
            point, names = msg["position"], msg["name"]
        now = time.time()
        with self._lock:
            rec = self.recording
            if rec is not None and robot == self.options.robot and rec.kind == channel and now >= self.record_from:
                if rec.names is None and channel == "joints":
                    rec.names = list(names)
                if channel == "effector" or list(names) == rec.names:
                    if rec.append(msg["t"], point, now):
                        self.counts["recorded"] += 1
                    if rec.full:   # as long as a version may be: stored, and the recording ends
                        self.log.warning("recording %s: %d samples, the most a version holds; ended", rec.name,
                                         len(rec.t))
                        self._finish_record()
                        self._changed()
            play = self.playing
            if play is not None and play["robot"] == robot and play["kind"] == channel:
                perf = play["performed"]
                perf["t"].append(float(msg["t"]))
                perf["points"].append([float(v) for v in point])
                if names is not None:
                    perf["names"] = list(names)

    def _on_command(self, key: str, msg: dict) -> None:
        robot = msg.get("robot")
        if robot is not None and robot != self.options.robot:
            return
        self._commands.put(msg)
        self._changed()

    def on_mode(self, old: str, new: str) -> None:
        with self._lock:
            if old == "record" and new != "record":
                self._finish_record()
            if old == "play" and new != "play":
                self._stop_play()
            if new == "record":
                self._start_record()
            elif new == "play" and self.selected:
                try:
                    h = self.store.get(self.selected)
                    on = "robot" if h.played_through(h.current, "sim") or not self.options.sim_robot else "sim"
                    self.op_play({"name": self.selected, "on": on})
                except ProgramError as exc:
                    self.log.warning("play: %s", exc)
            if new in ("idle", "record", "edit", "play"):
                self.session = new
        self.publish_program(time.time())

    def command(self, word: str, args: list[str] | None = None) -> dict:
        """One ``ui/command`` word as the operation it names (docs/MOTIONS.md §5)."""
        with self._lock:
            self.counts["commands"] += 1
            name = {"name": self.selected} if self.selected else {}
            op = WORDS.get(word)
            if op is None and word in EDITS:
                self.session = "edit" if self.session == "idle" else self.session
                return self.op_edit({**name, "edit": word, **({"args": args} if args else {})})
            if op == "record":
                return self.op_record({})
            if op == "edit":
                self.session = "edit"
                return {"mode": "edit"}
            if op == "play":
                return self.op_play({**name, "on": "sim" if self.options.sim_robot else "robot"})
            if op == "stop":
                return self.op_stop({})
            if op in ("undo", "redo"):
                return self._step(name, op)
            if op == "save":   # every change is already on disk; save ends a recording
                self._finish_record()
                return {"saved": self.selected}
            if op in ("next", "previous"):
                names = self.store.names()
                if not names:
                    raise ProgramError("next: no programs")
                k = names.index(self.selected) if self.selected in names else -1
                self.selected = names[(k + (1 if op == "next" else -1)) % len(names)]
                return {"selected": self.selected}
            self.counts["unknown_commands"] += 1
            raise ProgramError(f"command: unknown {word!r}")

    # -- the loop ----------------------------------------------------------------------------------------
    def tick(self, now: float) -> None:
        while True:
            try:
                msg = self._commands.get_nowait()
            except queue.Empty:
                break
            try:
                self.command(msg["command"], msg.get("args"))
            except ProgramError as exc:
                self.log.info("command %s: %s", msg["command"], exc)
        with self._lock:
            if self.playing is not None and self.player is not None and not self.player.playing:
                self._end_play(self.player.result)
        if now >= self._next_publish or self._dirty.is_set():
            self.publish_program(now)

    def _changed(self) -> None:
        """Something program/<robot> tells may have changed: the next tick, at once, republishes it (the loop
        clears ``wake`` before it ticks, so the tick cannot ask ``wake`` itself)."""
        self._dirty.set()
        self.wake.set()

    def publish_program(self, now: float) -> None:
        self._dirty.clear()
        with self._lock:
            version = self.store.programs[self.selected].current if self.selected in self.store.programs else 0
            playing = self.player is not None and self.player.playing
            progress = min(1.0, self.player.progress()) if self.player is not None else 0.0
            rec = self.recording
            msg = {"t": now, "mode": self.session, "program": self.selected, "version": version,
                   "playing": playing, "progress": progress,
                   # ours: the recording in progress and the seconds of its countdown left (docs/MOTIONS.md §5)
                   "recording": rec.name if rec else None,
                   "starts_in": max(0.0, self.record_from - time.time()) if rec else 0.0}
        self.pub_program.put(msg)
        self._next_publish = now + REPUBLISH_S

    # -- record ------------------------------------------------------------------------------------------
    def _start_record(self, kind: str | None = None, countdown: float | None = None) -> dict:
        if self.recording is None:
            self._stop_play()
            o = self.options
            now = time.time()
            self.recording = self.store.start_recording(kind or o.record, "base", None, now)
            self.record_from = now + (o.countdown if countdown is None else countdown)
            self.session = "record"
        return {"recording": self.recording.name, "starts_in": max(0.0, self.record_from - time.time())}

    def _finish_record(self) -> None:
        rec, self.recording = self.recording, None
        if rec is not None:
            h = rec.finish(time.time())
            if h is not None:
                self.selected = h.name
            else:
                self.store.path(rec.name).unlink(missing_ok=True)   # only a header: nothing was recorded
            if self.session == "record":
                self.session = "idle"

    # -- play --------------------------------------------------------------------------------------------
    def _stop_play(self) -> PlayResult | None:
        if self.player is None:
            return None
        result = self.player.stop()
        if self.playing is not None:
            self._end_play(result)
        return result

    def _end_play(self, result: PlayResult) -> None:
        play, self.playing = self.playing, None
        if play is None:
            return
        jitter = result.jitter_ms()
        entry = {"on": play["on"], "complete": result.complete, "sent": result.sent, "total": result.total,
                 "speed": play["speed"], "clock": play["clock"], "realtime": result.realtime, "jitter_ms": jitter,
                 "t": time.time()}
        perf = play["performed"]
        keep = thin(len(perf["t"]), max_points(len(perf["points"][0]))) if perf["t"] else []
        performed = {"on": play["on"], "t": [perf["t"][k] for k in keep],
                     "points": [perf["points"][k] for k in keep], "names": perf.get("names")}
        try:
            self.store.record_play(play["name"], play["version"], entry, performed if perf["t"] else None,
                                   time.time())
        except ProgramError:   # deleted while it played
            pass
        self.last_play = {**entry, "name": play["name"], "version": play["version"],
                          "stopped_after_ms": None if result.stopped_after_s is None
                          else result.stopped_after_s * 1000.0}
        if self.session == "play":
            self.session = "idle"

    # -- operations --------------------------------------------------------------------------------------
    def _name(self, request: dict) -> str:
        name = request.get("name") or self.selected
        if name is None:
            raise ProgramError("name: no program given and none selected")
        return name

    def op_list(self, request: dict) -> dict:
        return {"programs": [h.summary() for _, h in sorted(self.store.programs.items())],
                "selected": self.selected, "robot": self.options.robot, "sim_robot": self.options.sim_robot}

    def op_get(self, request: dict) -> dict:
        h = self.store.get(self._name(request))
        v = request.get("version", h.current)
        if v not in h.versions:
            raise ProgramError(f"version: {h.name} has no version {v!r}")
        reply = {"program": h.versions[v].as_dict(), "version": v, "versions": sorted(h.versions),
                 "current": h.current, "played": h.played.get(v, [])}
        if request.get("performed"):
            reply["performed"] = h.performed.get(v, [])
        return reply

    def op_put(self, request: dict) -> dict:
        h = self.store.put(request.get("program"), time.time(), request.get("name"))
        self.selected = h.name
        return h.summary()

    def op_edit(self, request: dict) -> dict:
        h = self.store.get(self._name(request))
        edit = request.get("edit")
        if not isinstance(edit, str):
            raise ProgramError(f"edit: expected the name of an edit, got {edit!r}")
        prog = apply_edit(h.program, edit, request.get("args"))
        self.store.commit_edit(h.name, prog, time.time())
        self.selected = h.name
        self.counts["edits"] += 1
        if self.session == "idle":
            self.session = "edit"
        return h.summary()

    def _step(self, request: dict, op: str) -> dict:
        name = self._name(request)
        h = self.store.undo(name, time.time()) if op == "undo" else self.store.redo(name, time.time())
        self.selected = name
        return h.summary()

    def op_select(self, request: dict) -> dict:
        h = self.store.select(self._name(request), request.get("version"), time.time())
        self.selected = h.name
        return h.summary()

    def op_record(self, request: dict) -> dict:
        if request.get("stop"):
            self._finish_record()
            return {"recording": None, "selected": self.selected}
        kind, countdown = request.get("kind"), request.get("countdown")
        if kind is not None and kind not in ("effector", "joints"):
            raise ProgramError(f"kind: a recording is 'effector' or 'joints', got {kind!r}")
        if countdown is not None and (isinstance(countdown, bool) or not isinstance(countdown, (int, float))
                                      or not 0 <= countdown <= 60):
            raise ProgramError(f"countdown: expected seconds from 0 to 60, got {countdown!r}")
        return self._start_record(kind, countdown)

    def op_play(self, request: dict) -> dict:
        o = self.options
        h = self.store.get(self._name(request))
        on = request.get("on", "sim")
        if on not in ("sim", "robot"):
            raise ProgramError(f"on: expected 'sim' or 'robot', got {on!r}")
        speed = request.get("speed", o.speed)
        if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not speed > 0:
            raise ProgramError(f"speed: expected a number > 0, got {speed!r}")
        if on == "sim" and not o.sim_robot:
            raise ProgramError("on: no simulated twin (--sim-robot) to play on")
        if on == "robot" and not request.get("force") and not h.played_through(h.current, "sim"):
            self.counts["refused"] += 1
            raise ProgramError(f"on: version {h.current} of {h.name} has not been played through on the "
                               f"simulated twin yet (simulation first): play it with on=sim, or pass force")
        self._stop_play()
        self._finish_record()
        prog = h.program
        robot = o.sim_robot if on == "sim" else o.robot
        pub = self.pub_targets[robot]
        names = list(prog.names) if prog.names else None
        prev: list[Any] = [None]

        def send(k: int, point: np.ndarray, dt: float) -> None:
            now = time.time()
            if prog.kind == "effector":
                pub.put({"t": now, "kind": "effector", "position": point.tolist(), "dt": dt})
            else:
                pos = point.tolist()
                delta = [0.0] * len(pos) if prev[0] is None else (point - prev[0]).tolist()
                prev[0] = point
                pub.put({"t": now, "kind": "joints", "name": names, "position": pos, "delta": delta, "dt": dt,
                         "dataset": prog.name, "frame": float(k)})

        clock = request.get("clock", o.clock)
        if clock not in ("sim", "wall"):
            raise ProgramError(f"clock: expected 'sim' or 'wall', got {clock!r}")
        # simulated time only on the twin, and only once it has told its time (a sim without sim_time: wall)
        clock = "sim" if clock == "sim" and on == "sim" and self.sim_clock.ready else "wall"
        timing = {"clock": self.sim_clock.now, "rate": self.sim_clock.rate} if clock == "sim" else {}
        times, points = schedule(prog, float(speed))
        self.playing = {"name": h.name, "version": h.current, "on": on, "robot": robot, "speed": float(speed),
                        "kind": "effector" if prog.kind == "effector" else "joints", "clock": clock,
                        "performed": {"t": [], "points": []}}
        self.player = Player(times, points, send, on_done=lambda r: self._changed(),
                             realtime=o.realtime, **timing).start()
        self.selected = h.name
        self.session = "play"
        self.counts["plays"] += 1
        return {"playing": h.name, "version": h.current, "on": on, "robot": robot, "points": int(len(times)),
                "duration": float(times[-1]), "clock": clock}

    def op_stop(self, request: dict) -> dict:
        stopped_record = self.recording is not None
        self._finish_record()
        result = self._stop_play()
        self.session = "idle"
        return {"stopped": result is not None or stopped_record,
                "stopped_after_ms": None if result is None or result.stopped_after_s is None
                else result.stopped_after_s * 1000.0}

    def op_delete(self, request: dict) -> dict:
        name = self._name(request)
        if self.playing and self.playing["name"] == name:
            self._stop_play()
        folder = self.store.delete(name, time.time())
        if self.selected == name:
            names = self.store.names()
            self.selected = names[-1] if names else None
        return {"trash": folder}

    def op_restore(self, request: dict) -> dict:
        h = self.store.restore(self._name(request), request.get("folder"))
        return h.summary()

    def op_export(self, request: dict) -> dict:
        fmt = request.get("format", "json")
        return {"format": fmt, "data": self.store.export(self._name(request), fmt)}

    def op_import(self, request: dict) -> dict:
        data = request.get("data")
        if not isinstance(data, str):
            raise ProgramError("data: expected the exported text (JSON or CSV)")
        h = self.store.import_(data, time.time(), request.get("format", "json"), request.get("name"))
        return h.summary()

    def _movement(self, request: dict) -> tuple[str, np.ndarray]:
        h = self.store.get(self._name(request))
        if h.program.kind != "effector":
            raise ProgramError(f"name: the movement library holds effector paths; {h.name} is {h.program.kind}")
        return h.name, h.program.points

    def op_library_match(self, request: dict) -> dict:
        name, points = self._movement(request)
        m = self.library.match(points)
        return {"match": None if m.index is None else self.library.movements[m.index].name,
                "distance": m.distance, "threshold": m.threshold, "same": m.same,
                "movements": len(self.library.movements)}

    def op_library_add(self, request: dict) -> dict:
        name, points = self._movement(request)
        action, mv, m = self.library.learn(request.get("as") or name, points)
        self.store.save_movement(mv)
        return {"action": action, "movement": mv.name, "count": mv.count, "distance": m.distance,
                "threshold": m.threshold, "movements": len(self.library.movements)}

    # -- status ------------------------------------------------------------------------------------------
    def status(self) -> dict:
        with self._lock:
            return {"robot": self.options.robot, "sim_robot": self.options.sim_robot, "programs":
                    len(self.store.programs), "versions": sum(len(h.versions) for h in self.store.programs.values()),
                    "selected": self.selected, "session": self.session,
                    "recording": self.recording.name if self.recording else None,
                    "counts": dict(self.counts), "last_play": self.last_play,
                    "library": len(self.library.movements)}

    def teardown(self) -> None:
        with self._lock:
            self._stop_play()
            self._finish_record()


__all__ = ["MotionsService", "MotionsOptions", "DIRECTIONS"]
