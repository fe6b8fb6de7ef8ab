"""``sbd run matcher --robot R --leader L --features planar|joints [--teacher T] [--algorithm A] [--rate HZ]
[--data-dir DIR] [--standby]``: the learning, one instance per robot (seeds 000 and 001).

- ``record``: every tick samples the leader and the teacher (default: the robot itself) into a new dataset,
  written to disk as it goes; leaving ``record`` commits it.
- ``play``: every tick matches the live window against all datasets and publishes ``target/R`` (and
  ``action/R`` when the generation passes a recorded action).
- ``idle``: nothing is published.

A tick runs when a new leader state arrives (so a pose becomes a target at once), and at the latest one period
after the previous tick; an input older than ``--stale`` skips the tick (counted, never invented).
The engine (``engine.py``) is pure; this module only wires it to the bus. Queryables: ``status``,
``datasets``, ``reset``, ``swap {algorithm}``, ``export {name}``, ``import {data}``, ``restore {name, folder?}``,
``remove {name}``, ``trash``.

With ``--standby`` the process keeps a copy of the active matcher's datasets (over Zenoh, no shared disk) and
takes over — publishing targets under the robot's id — as soon as the active one's liveliness token goes.
"""
from __future__ import annotations

import threading
import time
import zlib
from dataclasses import dataclass
from pathlib import Path

from common.bus import Latest
from common.config import CommonOptions, ConfigError, option
from common.service import Service
from services.matcher import algorithms
from services.matcher.datasets import DatasetStore, parse_export
from services.matcher.engine import MatcherConfig, MatcherEngine

SYNC_S = 0.5  # how often a standby asks the active matcher for its datasets


@dataclass
class MatcherOptions(CommonOptions):
    robot: str = option("robot1", "robot id: publishes target/<robot> and action/<robot>", id=True)
    leader: str = option("person", "the entity the robot reacts to", id=True)
    features: str = option("planar", "what is matched", choices=("planar", "joints"))
    teacher: str | None = option(None, "entity recorded as the follower in record (default: the robot itself)",
                                 id=True)
    algorithm: str = option(algorithms.DEFAULT, "matching algorithm (a built-in or a plug-in)",
                            choices=algorithms.ALGORITHMS)
    rate: float = option(40.0, "tick rate, Hz (seeds 000 and 001)", gt=0)
    window: float | None = option(None, "live window, s (default: 0.5 planar, ours; 1 joints, seed 001; "
                                        "docs/ALGORITHMS.md §1.3)", gt=0)
    action_window: float | None = option(None, "window discrete actions are chosen on, s (default 1; "
                                               "docs/ALGORITHMS.md §1.5)", gt=0)
    data_dir: str | None = option(None, "where datasets live (default data/<robot>)")
    stale: float = option(0.25, "an input older than this skips the tick, s (docs/ALGORITHMS.md §1.1)", gt=0)
    weight: list[str] = option([], "feature group weight GROUP=W, repeatable (default 1)", repeat=True)
    standby: bool = option(False, "keep a synced copy and take over when the active matcher goes away")
    seed: int = option(0, "seed of algorithm randomness (random-patches)")

    def validate(self) -> None:
        super().validate()
        self.group_weights()

    def group_weights(self) -> dict[str, float]:
        out = {}
        for item in self.weight:
            group, _, value = item.partition("=")
            try:
                out[group.strip()] = float(value)
            except ValueError:
                raise ConfigError(f"option 'weight': expected GROUP=NUMBER, got {item!r}") from None
        return out


class MatcherService(Service):
    """Puppet Master / Puppet Dancer on the bus."""

    name = "matcher"
    Options = MatcherOptions

    def __init__(self, options: MatcherOptions) -> None:
        self.rate_hz = options.rate
        super().__init__(options)
        self.loop.fallback = 1.5  # leader states pace the ticks; the timer only catches a silent leader
        o = options
        self.active = not o.standby
        self.teacher = o.teacher or o.robot
        data_dir = Path(o.data_dir or f"data/{o.robot}")
        if o.standby and o.data_dir is None:
            data_dir = Path(f"data/{o.robot}-standby")
        self.store = DatasetStore(data_dir)
        config = MatcherConfig(features=o.features, rate=o.rate, window_s=o.window,
                               action_window_s=o.action_window, algorithm=o.algorithm,
                               group_weights=o.group_weights(), seed=o.seed, leader=o.leader)
        try:
            self.engine = MatcherEngine(config, self.store)
        except ValueError as exc:
            raise ConfigError(f"option 'weight': {exc}") from None
        self._lock = threading.RLock()  # the engine is used by the loop and by queryables
        self._events: list[dict] = []    # ui/event messages, applied on the loop thread
        self._actions: list[str] = []    # action presses since the last recorded tick
        self._last_answer = 0.0  # when a tick last used a new leader state
        self._answered = 0       # the leader's message count at that tick
        self.counts = {"ticks": 0, "recorded": 0, "targets": 0, "actions": 0, "skipped": 0, "bad_state": 0}
        self.skip_reasons: dict[str, int] = {}
        self.synced: dict[str, int] = {}  # standby: dataset name -> crc of the export it came from

    def default_id(self) -> str:
        return f"{self.options.robot}-standby" if self.options.standby else self.options.robot

    # -- wiring ------------------------------------------------------------------------------------------
    def setup(self) -> None:
        o = self.options
        channel = "pose" if o.features == "planar" else "joints"
        self.leader = Latest()
        self.bus.subscribe(channel, self._on_leader, o.leader)
        self.teacher_state = self.bus.latest(channel, self.teacher) if self.teacher != o.robot else None
        self.own_state = self.bus.latest(channel, o.robot)
        self.follow_events(self._on_event)  # ui/event and ui/event/<robot> (docs/WIRE.md §10.1)
        with self._lock:
            reports = self.engine.load_from_store(time.time())
        for r in reports:
            if r.problems:
                self.log.warning("dataset %s: %s", r.name, "; ".join(r.problems))
        self.log.info("%d datasets, %d frames", len(self.engine.datasets), self.engine.index.n)
        if self.active:
            self._declare_active()
        else:
            self._watch_active()

    def _declare_active(self) -> None:
        """Publishers and queryables under the robot's id (at start, or when a standby takes over)."""
        o = self.options
        self.target_pub = self.publisher("target", o.robot)
        self.action_pub = self.publisher("action", o.robot)
        ops = {"datasets": self._q_datasets, "reset": self._q_reset, "swap": self._q_swap,
               "export": self._q_export, "import": self._q_import, "restore": self._q_restore,
               "remove": self._q_remove, "trash": self._q_trash}
        instance = o.robot
        for op, handler in ops.items():
            self.bus.queryable(self.bus.keys.srv(self.name, instance, op), handler)
        if self.id != instance:  # a standby taking over also answers status under the robot's id
            self.bus.queryable(self.bus.keys.srv(self.name, instance, "status"), lambda req: self.status_reply())
            self.bus.alive_token(self.name, instance)

    def _on_leader(self, key: str, msg: dict) -> None:
        self.leader.update(key, msg)
        # answer a new leader state at once, unless the last answer to one was less than half a period ago
        # (a faster tracker must not speed the matcher up); timer ticks do not count here
        if time.monotonic() - self._last_answer >= 0.5 * self.loop.period:
            self.wake.set()

    def _on_event(self, key: str, msg: dict) -> None:
        with self._lock:
            self._events.append(msg)
        self.wake.set()  # applied at once: an approve acts on the frames used during the last second

    # -- the loop ----------------------------------------------------------------------------------------
    def on_mode(self, old: str, new: str) -> None:
        if not self.active:
            return
        now = time.time()
        with self._lock:
            if old == "record":
                name = self.engine.commit_recording(now)
                self.log.info("recorded %s", name)
            if old == "play":
                self.engine.stop_play()
            if new == "record":
                self.log.info("recording %s", self.engine.start_recording(now))
            if new == "play":
                self.engine.start_play(now)

    def tick(self, now: float) -> None:
        if self.leader.count != self._answered:  # this tick answers a new leader state
            self._answered = self.leader.count
            self._last_answer = time.monotonic()
        if not self.active:
            self._standby_tick()
            return
        with self._lock:
            self._apply_events(now)
            if self.mode == "record":
                self._record(now)
            elif self.mode == "play":
                self._play(now)

    def _skip(self, why: str) -> None:
        self.counts["skipped"] += 1
        self.skip_reasons[why] = self.skip_reasons.get(why, 0) + 1

    def _inputs(self, follower) -> tuple[object, object] | None:
        stale = self.options.stale
        leader, own = self.leader.fresh(stale), follower.fresh(stale) if follower is not None else None
        if leader is None:
            self._skip("leader stale")
            return None
        if own is None:
            self._skip("follower stale")
            return None
        return _state(leader), _state(own)

    def _record(self, now: float) -> None:
        states = self._inputs(self.teacher_state or self.own_state)
        if states is None:
            return
        actions, self._actions = self._actions, []
        try:
            self.engine.record_tick(now, *states, actions)
        except ValueError as exc:
            self.counts["bad_state"] += 1
            self.bus.error("record", exc)
            return
        self.counts["recorded"] += 1

    def _play(self, now: float) -> None:
        states = self._inputs(self.own_state)
        if states is None:
            return
        try:
            target = self.engine.play_tick(now, *states)
        except ValueError as exc:
            self.counts["bad_state"] += 1
            self.bus.error("play", exc)
            return
        self.counts["ticks"] += 1
        if target is None:
            return
        target["t"] = time.time()
        target["frame"] = float(target["frame"])  # a number on the wire: as a float the encoder has nothing to convert
        target["cause_t"] = self.leader.msg["t"]  # the leader state this answers (for latency, docs/WIRE.md §4.3)
        self.target_pub.put(target)
        self.counts["targets"] += 1
        for action in self.engine.pop_actions():
            self.action_pub.put({"t": time.time(), "action": action})
            self.counts["actions"] += 1

    def _apply_events(self, now: float) -> None:
        events, self._events = self._events, []
        for msg in events:
            event = msg["event"]
            if event == "action":
                if self.mode == "record":
                    self._actions.append(msg["action"])
            elif event == "reset":
                folder = self.engine.reset(now)
                self.log.info("reset: datasets moved to %s", folder)
                if self.mode == "record":  # keep recording, into a fresh dataset
                    self.engine.start_recording(now)
            elif event in ("approve", "disapprove", "undo"):
                changed = getattr(self.engine, event)(now)
                self.log.info("%s: %s", event, ", ".join(changed) or "nothing to change")

    # -- queryables --------------------------------------------------------------------------------------
    def _q_datasets(self, req: dict) -> dict:
        with self._lock:
            info = self.engine.datasets_info()
            for item in info:
                item["crc"] = self._crc(item["name"])
            return {"datasets": info, "recording": self.engine.recording}

    def _crc(self, name: str) -> int:
        """A checksum of a dataset's frames and weights, so that a standby sees what changed."""
        ds = next(d for d in self.engine.datasets if d.name == name)
        crc = zlib.crc32(ds.t.tobytes())
        return zlib.crc32(ds.weights.tobytes(), crc) if ds.weights is not None else crc

    def _q_reset(self, req: dict) -> dict:
        with self._lock:
            return {"trash": self.engine.reset(time.time())}

    def _q_swap(self, req: dict) -> dict:
        name = req.get("algorithm")
        if name not in algorithms.ALGORITHMS:
            raise ValueError(f"algorithm: unknown {name!r}; known: {', '.join(algorithms.names())}")
        with self._lock:  # between two ticks: the loop holds this lock while it ticks
            old = self.engine.config.algorithm
            self.engine.swap(name, req.get("options"))
        self.log.info("algorithm %s -> %s", old, name)
        return {"algorithm": name, "previous": old}

    def _q_export(self, req: dict) -> dict:
        with self._lock:
            return self.engine.export(_name(req))

    def _q_import(self, req: dict) -> dict:
        with self._lock:
            return {"name": self.engine.import_(req.get("data"), time.time())}

    def _q_restore(self, req: dict) -> dict:
        with self._lock:
            self.engine.restore(_name(req), req.get("folder"))
            return {"restored": req["name"]}

    def _q_remove(self, req: dict) -> dict:
        with self._lock:
            return {"trash": self.engine.remove(_name(req), time.time())}

    def _q_trash(self, req: dict) -> dict:
        return {"trash": self.store.trash()}

    # -- standby -----------------------------------------------------------------------------------------
    def _watch_active(self) -> None:
        self._active_seen = False
        self._next_sync = 0.0

        def on_token(service: str, instance: str, present: bool) -> None:
            if service == self.name and instance == self.options.robot:
                if present:
                    self._active_seen = True
                elif self._active_seen and not self.active:
                    self._take_over_now = True
                    self.wake.set()

        self._take_over_now = False
        self.bus.watch_alive(on_token)

    def _standby_tick(self) -> None:
        if self._take_over_now:
            self._take_over()
            return
        if self._active_seen and time.monotonic() >= self._next_sync:
            self._next_sync = time.monotonic() + SYNC_S
            try:
                self._sync()
            except Exception as exc:  # the active one may be going away: try again next time
                self.bus.error("standby sync", exc)

    def _sync(self) -> None:
        robot = self.options.robot
        listing = self.bus.call(self.bus.keys.srv(self.name, robot, "datasets"), timeout=2.0)
        remote = {d["name"]: d["crc"] for d in listing["datasets"]}
        changed = [n for n, crc in remote.items() if self.synced.get(n) != crc]
        gone = [n for n in self.synced if n not in remote]
        if not changed and not gone:
            return
        fetched = {n: self.bus.call(self.bus.keys.srv(self.name, robot, "export"), {"name": n}, timeout=10.0)
                   for n in changed}
        with self._lock:
            keep = [d for d in self.engine.datasets if d.name in remote and d.name not in changed]
            for name, data in fetched.items():
                keep.append(parse_export(data))
            self.engine.set_datasets(keep)
            self.synced = {n: remote[n] for n in remote}
        self.log.info("standby: %d datasets in sync (%d fetched)", len(keep), len(fetched))

    def _take_over(self) -> None:
        self._take_over_now = False
        with self._lock:
            for ds in self.engine.datasets:  # make the copy durable in this matcher's own store
                if ds.name not in self.store.list():
                    self.store.save(ds, time.time())
            self.active = True
            self._declare_active()
            if self.mode == "play":
                self.engine.start_play(time.time())
            elif self.mode == "record":
                self.engine.start_recording(time.time())
        self.log.warning("the active matcher of %s went away: taking over", self.options.robot)

    def status(self) -> dict:
        with self._lock:
            s = self.engine.status(time.time())
        s.update({"robot": self.options.robot, "role": "active" if self.active else "standby",
                  "counts": dict(self.counts), "skip_reasons": dict(self.skip_reasons)})
        return s


def _state(msg: dict):
    """A message as the engine's state: (x, y, theta) for poses, {name, position} for joints."""
    if "x" in msg:
        return (msg["x"], msg["y"], msg["theta"])
    return {"name": msg["name"], "position": msg["position"]}


def _name(req: dict) -> str:
    name = req.get("name")
    if not isinstance(name, str) or not name:
        raise ValueError("name: missing")
    return name
