"""``sbd bench faults``: what happens to a playing robot when things go wrong, measured — one row per case.

The graph (router, walker, pre-trained matcher, kinematics, simulated Create, ui-buttons) runs under
``sbd up`` with ``restart: on-failure``, exactly as a lab would run it:

- each process killed with SIGKILL during ``play``: time until the robot stands still (goal 0.25 s, the device
  watchdog) — or, when the restarted process commands the robot again within those 0.25 s, that time — and
  until its part of the graph works again after ``sbd up`` restarted it (goal 1 s; the router 2 s);
- the matcher killed during ``record``: what is on disk afterwards (goal: every frame older than 1 s);
- a serial device (a Create emulator on a pty) vanishing and coming back: reported ``ok: false``, recovered;
- hostile input: N malformed messages on every key the services subscribe (garbage, wrong types, NaN/inf,
  huge arrays, unknown enums, 1 MB payloads): no crash, every one counted, no command, no motion;
- commands far beyond the robot's limits: clamped at the device (the simulated Create and the real Create
  driver against the emulator).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import random
import re
import signal
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import msgpack

from common import messages
from common import timing
from common.bus import Bus, BusConfig
from sbd import compose
from sbd import graph as specs
from sbd.bench.latency import write_training
from sbd.procs import free_port, start_sbd, terminate, wait_port

ROBOT, PERSON = "robot1", "person"


@dataclass
class Row:
    case: str
    figure: str
    goal: str
    ok: bool

    def as_dict(self) -> dict:
        return {"case": self.case, "figure": self.figure, "goal": self.goal, "pass": self.ok}


def wait_until(predicate, timeout: float, interval: float = 0.005):
    """``common.timing.wait_for`` where a timeout is a figure, not an error: the predicate's value, or None."""
    try:
        return timing.wait_for(predicate, timeout, interval=interval)
    except TimeoutError:
        return None


def fault_graph(data: Path) -> list[specs.ServiceSpec]:
    """The graph under test: one robot pair and the button box's interaction, every process restarted on
    failure; the device at 100 Hz so that a stop shows within 10 ms."""
    graph = [specs.router(), specs.walker(PERSON, seed=3), specs.matcher(ROBOT, PERSON, data_dir=data),
             specs.kinematics(ROBOT, "create", PERSON), specs.device("sim-create", ROBOT, "--rate", "100"),
             specs.ui_buttons("box")]
    for spec in graph:
        spec.restart = "on-failure"
    return graph


class Graph:
    """``sbd up`` on a compose file of ``fault_graph``, its output parsed for the pids of what it started."""

    def __init__(self, work: Path, data: Path) -> None:
        compose_file = work / "compose.yaml"
        compose_file.write_text(compose.dump(fault_graph(data)))
        self.port = free_port()
        self.router = f"tcp/127.0.0.1:{self.port}"
        self.log = open(work / "up.log", "w+")
        self.proc = start_sbd(["up", "--file", str(compose_file), "--port", str(self.port)], self.log)
        if not wait_port(self.port, 20):
            raise RuntimeError("sbd up did not start its router")

    def pid(self, name: str) -> int | None:
        self.log.flush()
        text = Path(self.log.name).read_text()
        found = re.findall(rf"started {re.escape(name)} \(pid (\d+)\)", text)
        return int(found[-1]) if found else None

    def close(self) -> None:
        terminate([self.proc], grace_s=15)
        self.log.close()


class Watch:
    """The bench's view of the bus: the robot's poses, the commands, targets and person poses with times."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.lock = threading.Lock()
        self.robot: list[tuple[float, float, float]] = []   # (receive time, x, y)
        self.seen: dict[str, float] = {}                    # what -> last receive time
        self.drives = 0
        self.drive_times: list[float] = []                  # receive times of drive commands (the last 2000)
        bus.subscribe("pose", self._robot, ROBOT)
        bus.subscribe("pose", lambda k, m: self._mark("person"), PERSON)
        bus.subscribe("target", lambda k, m: self._mark("target"), ROBOT)
        bus.subscribe("cmd", self._cmd, ROBOT)

    def _mark(self, what: str) -> None:
        self.seen[what] = time.monotonic()

    def _robot(self, key: str, msg: dict) -> None:
        with self.lock:
            self.robot.append((time.monotonic(), msg["x"], msg["y"]))
            del self.robot[:-2000]
        self._mark("robot")

    def _cmd(self, key: str, msg: dict) -> None:
        if msg["kind"] == "drive":
            self.drives += 1
            self._mark("drive")
            with self.lock:
                self.drive_times.append(time.monotonic())
                del self.drive_times[:-2000]

    def control_gap_after(self, t0: float) -> float:
        """Seconds from ``t0`` to the first drive command after it (inf when none came)."""
        with self.lock:
            return next((t - t0 for t in self.drive_times if t > t0), math.inf)

    def moving(self, since: float = -math.inf) -> bool:
        """The robot really drives: over 1 mm across its last three poses (20 ms at 100 Hz: 0.05 m/s), all received
        after ``since`` (a restarted device starts at its initial pose: the jump to it is not driving). A creep
        would pass a looser test while a stop goes unseen between two poses."""
        with self.lock:
            last = self.robot[-3:]
        return len(last) == 3 and last[0][0] > since and \
            abs(last[-1][1] - last[0][1]) + abs(last[-1][2] - last[0][2]) > 1e-3

    def stopped_since(self, t0: float) -> float | None:
        """Receive time of the first robot pose after ``t0`` from which the robot stood still (two equal poses)."""
        with self.lock:
            after = [p for p in self.robot if p[0] >= t0]
        for a, b in zip(after, after[1:]):
            if abs(a[1] - b[1]) + abs(a[2] - b[2]) < 1e-9:
                return a[0]
        return None

    def fresh(self, what: str, since: float) -> bool:
        return self.seen.get(what, -math.inf) > since


def enter_mode(bus: Bus, mode: str, service: str, instance: str, timeout: float = 10.0) -> bool:
    """Say ``mode`` until ``service``/``instance`` reports it (said again each time round, as a mode owner does:
    docs/WIRE.md §7, a publisher's first message can go before it is matched); False when it never did."""
    pub = bus.publisher("mode")

    def entered() -> bool:
        pub.put({"t": time.time(), "mode": mode})
        replies = bus.query(bus.keys.srv(service, instance, "status"), timeout=1)
        return bool(replies) and bool(replies[0][0]) and replies[0][1].get("mode") == mode

    return bool(wait_until(entered, timeout, interval=0.1))


def kill_cases(graph: Graph, watch: Watch, bus: Bus, rows: list[Row]) -> None:
    mode = bus.publisher("mode")

    def playing() -> bool:
        # said again each time round, as a mode owner does (docs/WIRE.md §7): a publisher's first message can
        # go before the router has matched it to the subscribers, and then one put would never be seen
        mode.put({"t": time.time(), "mode": "play"})
        return watch.moving()

    if not wait_until(playing, 20, interval=0.5):
        raise RuntimeError("the robot never started moving in play")
    # what shows that each part works again, and whether the robot must stop when it dies
    cases = [("walker", "person", True, 1.0), ("matcher", "target", True, 1.0),
             ("kinematics", "drive", True, 1.0), ("robot", "robot", False, 1.0),
             ("ui", "alive", False, 1.0), ("router", "drive", True, 2.0)]
    for name, signal_of_life, must_stop, resume_goal in cases:
        if not wait_until(watch.moving, 10):
            rows.append(Row(f"kill -9 {name} in play", "the robot was not moving before", "-", False))
            continue
        pid = graph.pid(name)
        killed, killed_wall = time.monotonic(), time.time()
        os.kill(pid, signal.SIGKILL)
        if signal_of_life == "alive":
            back = wait_until(lambda: graph.pid(name) != pid and ("ui-buttons", "box") in bus.alive(0.2), 5)
        else:
            back = wait_until(lambda: graph.pid(name) != pid and watch.fresh(signal_of_life, killed + 0.3)
                              and watch.moving(since=killed + 0.3), 8)
        resumed = time.monotonic() - killed if back else math.inf
        # when did the robot come to rest? The simulated Create says (a dead router carries no poses, and a
        # quick restart leaves only a short still spell); the poses seen here are the cross-check
        stop_s = math.inf
        if name != "robot":
            state = wait_until(lambda: bus.call(bus.keys.srv("device", ROBOT, "status"), timeout=1), 5)
            stopped = state.get("last_stopped_at") if state else None
            if stopped and stopped > killed_wall:
                stop_s = stopped - killed_wall
        seen = watch.stopped_since(killed)
        if seen is not None:
            stop_s = min(stop_s, seen - killed)
        gap = watch.control_gap_after(killed)
        if must_stop and stop_s > 0.25 and gap <= 0.25:
            # back before the device's watchdog had to act: the robot was never without control for 0.25 s
            figure = f"commanded again after {gap:.3f} s (before the watchdog), resumed after {resumed:.2f} s"
            ok = resumed <= resume_goal
            goal = f"stop ≤ 0.25 s or control back ≤ 0.25 s, resume ≤ {resume_goal:.0f} s"
        elif must_stop:
            figure = f"stopped after {stop_s:.3f} s, resumed after {resumed:.2f} s"
            ok = stop_s <= 0.25 and resumed <= resume_goal
            goal = f"stop ≤ 0.25 s or control back ≤ 0.25 s, resume ≤ {resume_goal:.0f} s"
        else:
            why = "the robot is the killed process" if name == "robot" else "mode is latched: play goes on"
            figure = f"{why}; resumed after {resumed:.2f} s"
            ok = resumed <= resume_goal
            goal = f"resume ≤ {resume_goal:.0f} s"
        rows.append(Row(f"kill -9 {name} in play", figure, goal, ok))
        wait_until(watch.moving, 10)


def record_kill_case(graph: Graph, bus: Bus, data: Path, rows: list[Row]) -> None:
    from services.matcher.datasets import DatasetStore

    store = DatasetStore(data)
    trained = set(store.list())
    mode = bus.publisher("mode")
    mode.put({"t": time.time(), "mode": "record"})
    status = lambda: bus.call(bus.keys.srv("matcher", ROBOT, "status"), timeout=2)  # noqa: E731
    wait_until(lambda: status()["counts"]["recorded"] > 120, 20)  # 3 s recorded
    recorded = status()["counts"]["recorded"]
    old_pid = graph.pid("matcher")
    os.kill(old_pid, signal.SIGKILL)
    mode.put({"t": time.time(), "mode": "idle"})
    # the restarted matcher recovers the torn recording when it starts: wait for it, then read the disk
    wait_until(lambda: graph.pid("matcher") != old_pid and ("matcher", ROBOT) in bus.alive(0.2), 10)
    names = [n for n in store.list() if n not in trained]
    frames = len(store.load(names[-1])) if names else 0
    lost_s = (recorded - frames) / 40.0
    rows.append(Row("kill -9 matcher in record", f"{frames} of {recorded} frames on disk (lost {lost_s:.2f} s); "
                    f"the dataset loads", "lose ≤ 1 s", bool(names) and lost_s <= 1.0))


def hostile_payloads(channel: str, n: int, rng: random.Random) -> list[bytes]:
    """``n`` malformed messages for a channel: a mix of every kind of hostility."""
    nan, inf = float("nan"), float("inf")
    valid = {"pose": {"t": 1.0, "x": 0.0, "y": 0.0, "theta": 0.0},
             "target": {"t": 1.0, "kind": "planar", "leader": PERSON, "rel": [0, 0, 0], "delta": [0, 0, 0],
                        "dt": 0.025, "dataset": "d", "frame": 0, "cost": 0.0},
             "cmd": {"t": 1.0, "kind": "drive", "v": 0.3, "omega": 0.0},
             "mode": {"t": 1.0, "mode": "play"},
             "ui/event": {"t": 1.0, "event": "approve"},
             "device/button": {"t": 1.0, "button": "training", "pressed": True}}[channel]
    out = []
    for k in range(n):
        kind = k % 6
        msg = dict(valid)
        field = rng.choice(list(msg))
        if kind == 0:
            out.append(rng.randbytes(rng.randint(0, 200)))
            continue
        if kind == 1:
            msg[field] = rng.choice(["x", [1, 2], {"a": 1}, None, True])
            if field in ("button", "leader", "dataset"):
                msg[field] = 5
        elif kind == 2:
            numeric = [f for f, v in msg.items() if isinstance(v, float)] or ["t"]
            msg[rng.choice(numeric)] = rng.choice([nan, inf, -inf])
        elif kind == 3:
            msg[field] = [0.0] * rng.randint(1000, 7000)
            if field in ("rel", "delta") or channel in ("mode", "ui/event", "device/button"):
                msg["t"] = "huge"
        elif kind == 4:
            msg.update({"mode": "dance", "event": "explode", "kind": "teleport"})
            if channel in ("pose", "device/button"):
                msg.pop("t")
        else:
            if k % 600 == 5:
                out.append(b"\x81\xa1t" + b"\xcb" + b"\x00" * (1 << 20))  # 1 MB
                continue
            msg.pop(rng.choice(list(msg)))
        try:  # a random change may have left it valid (a bool for a bool): then break it for sure
            messages.validate(channel, dict(msg))
            msg.pop("t")
        except (messages.MessageError, ValueError):
            pass
        out.append(msgpack.packb(msg, use_bin_type=True))
    return out


def hostile_case(graph: Graph, watch: Watch, bus: Bus, n: int, rows: list[Row]) -> None:
    import zenoh

    # the person leaves (the walker is stopped for good): nothing legitimate can move the robot now
    mode = bus.publisher("mode")
    mode.put({"t": time.time(), "mode": "play"})
    os.kill(graph.pid("walker"), signal.SIGTERM)  # exits 0: on-failure does not restart it
    wait_until(lambda: not watch.moving(), 5)
    time.sleep(0.5)  # let the last stop settle before the flood
    keys = {"pose": [PERSON, ROBOT], "target": [ROBOT], "cmd": [ROBOT], "mode": [None], "ui/event": [None],
            "device/button": ["box"]}
    subscribers = {  # service id -> the keys it subscribes
        ("matcher", ROBOT): ["pose/person", "pose/robot1", "ui/event", "mode"],
        ("kinematics", ROBOT): ["target/robot1", "pose/robot1", "pose/person", "mode"],
        ("device", ROBOT): ["cmd/robot1", "mode"],
        ("ui-buttons", "box"): ["device/box/button", "mode"],
    }
    before = {s: bus.call(bus.keys.srv(*s, "status"))["rejected"] for s in subscribers}
    drives_before = watch.drives
    with watch.lock:
        pose_before = watch.robot[-1][1:] if watch.robot else None
    rng = random.Random(1)
    sent = 0
    started = time.monotonic()
    for channel, ids in keys.items():
        for i in ids:
            key = bus.keys.channel_key(channel, *([i] if i else []))
            for data in hostile_payloads(channel, n, rng):
                bus.session.put(key, data, congestion_control=zenoh.CongestionControl.BLOCK)
                sent += 1
    flood_s = time.monotonic() - started
    short = []

    def counted() -> bool:
        short.clear()
        for service, subscribed in subscribers.items():
            rejected = bus.call(bus.keys.srv(*service, "status"), timeout=2)["rejected"]
            for rel in subscribed:
                key = f"sbd/{bus.keys.session}/{rel}"
                got = rejected.get(key, 0) - before[service].get(key, 0)
                if got < n:
                    short.append(f"{service[0]} {rel}: {got}")
        return not short

    all_counted = wait_until(counted, 30, 0.5)
    alive = set(subscribers) <= set(bus.alive(0.5))
    with watch.lock:
        pose_after = watch.robot[-1][1:] if watch.robot else None
    moved = pose_before is None or pose_after is None or \
        math.hypot(pose_after[0] - pose_before[0], pose_after[1] - pose_before[1]) > 1e-6
    drives = watch.drives - drives_before
    rows.append(Row(f"hostile input: {n} per subscribed key",
                    f"{sent} sent in {flood_s:.1f} s; all counted: {bool(all_counted)}"
                    f"{'' if all_counted else ' (' + ', '.join(short[:3]) + ')'}; services alive: {alive}; "
                    f"drive commands: {drives}; robot moved: {moved}",
                    "no crash, all counted, no command, no motion",
                    bool(all_counted) and alive and drives == 0 and not moved))


def serial_cases(work: Path, rows: list[Row]) -> None:
    """The real Create driver and service against the emulator: a vanishing port; commands beyond limits."""
    from services.devices.create.emulator import CreateEmulator

    emulator = CreateEmulator()
    link = work / "create-port"
    link.symlink_to(emulator.port)
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    log = open(work / "create.log", "w")
    proc = start_sbd(["run", "device", "--driver", "create", "--robot", "c1", "--port", str(link),
                      "--profile", "create2", "--listen", endpoint], log)
    bus = Bus(BusConfig(mode="peer", connect=[endpoint]))
    states: list[tuple[float, bool]] = []
    bus.subscribe("state", lambda k, m: states.append((time.monotonic(), m["ok"])), "c1")
    try:
        if not wait_until(lambda: states and states[-1][1], 15):
            rows.append(Row("serial device vanishes", "the Create service never reported ok", "-", False))
            return
        cmd = bus.publisher("cmd", "c1")
        wait_until(lambda: cmd.matched, 5)
        playing = enter_mode(bus, "play", "device", "c1")  # a wheeled base refuses drive in idle (docs/SECURITY.md §6)
        start = len(emulator.commands())
        for _ in range(10):
            cmd.put({"t": time.time(), "kind": "drive", "v": 5.0, "omega": 40.0})
            time.sleep(0.02)
        drives = [c for c in emulator.commands()[start:] if c and c[0] == 145]
        speeds = [abs(int.from_bytes(c[i:i + 2], "big", signed=True)) for c in drives for i in (1, 3)]
        rows.append(Row("command beyond the limits (Create over its Open Interface)",
                        f"asked 5 m/s and 40 rad/s; wheels got at most {max(speeds, default=0)} mm/s"
                        f"{'' if playing else ' (the service never entered play)'}",
                        "≤ 500 mm/s", playing and bool(speeds) and max(speeds) <= 500))
        gone = time.monotonic()
        emulator.vanish()
        reported = wait_until(lambda: any(t > gone and not ok for t, ok in states), 5)
        link.unlink()
        link.symlink_to(emulator.reappear())
        back = time.monotonic()
        recovered = wait_until(lambda: any(t > back and ok for t, ok in states), 10)
        survived = proc.poll() is None
        rows.append(Row("serial device vanishes and comes back",
                        f"ok:false after {(reported and states[-1][0] - gone) or math.inf:.2f} s; "
                        f"recovered: {bool(recovered)}; process alive: {survived}",
                        "reported, recovered, no crash", bool(reported) and bool(recovered) and survived))
    finally:
        bus.close()
        terminate([proc])
        log.close()
        emulator.close()


def sim_clamp_case(bus: Bus, watch: Watch, rows: list[Row]) -> None:
    """Drive the simulated Create far beyond its limits, in ``record``: there the kinematics commands nothing (it
    commands only in ``play``: docs/WIRE.md §7) and the device takes drive commands (it refuses them in ``idle``:
    docs/SECURITY.md §6)."""
    case, goal = "command beyond the limits (simulated Create)", "≤ 0.5 m/s (or stopped at a wall), every command taken"
    status = lambda: bus.call(bus.keys.srv("device", ROBOT, "status"), timeout=2)  # noqa: E731
    if not enter_mode(bus, "record", "device", ROBOT):
        rows.append(Row(case, "the device never entered record", goal, False))
        return
    cmd = bus.publisher("cmd", ROBOT)
    wait_until(lambda: cmd.matched, 5)
    taken_before, sent = status()["commands"], 0
    t0 = time.monotonic()
    while time.monotonic() - t0 < 1.5:
        cmd.put({"t": time.time(), "kind": "drive", "v": 4.0, "omega": 0.0})
        sent += 1
        time.sleep(0.02)
    # a command refused (as in idle) would pass the speed limit by not moving at all: count what it took
    taken = wait_until(lambda: (n := status()["commands"] - taken_before) >= sent and n, 2) or \
        status()["commands"] - taken_before
    with watch.lock:
        last = [p for p in watch.robot if p[0] > t0 + 0.8]
    speed = math.hypot(last[-1][1] - last[0][1], last[-1][2] - last[0][2]) / (last[-1][0] - last[0][0]) \
        if len(last) > 2 else math.nan
    rows.append(Row(case, f"asked 4 m/s; moved at {speed:.3f} m/s; {taken} of {sent} commands taken", goal,
                    speed <= 0.5 + 0.02 and taken >= sent))


def run(n_hostile: int, train_s: float, work_dir: str | None = None) -> list[Row]:
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix="sbd-faults-") as tmp:
        work = Path(work_dir or tmp)
        work.mkdir(parents=True, exist_ok=True)
        data = work / "data"
        # a happy teacher and a walking person: happy is always on the move (docs/ALGORITHMS.md §4.2), so "the
        # robot was moving when it was killed" holds whenever a kill comes
        write_training(data, train_s / 60.0, seed=7, style="happy")
        graph = Graph(work, data)
        bus = None
        try:
            bus = Bus(BusConfig(mode="client", connect=[graph.router]))
            watch = Watch(bus)
            need = {("matcher", ROBOT), ("kinematics", ROBOT), ("device", ROBOT), ("ui-buttons", "box")}
            if not wait_until(lambda: need <= set(bus.alive(0.3)), 30, 0.2):
                raise RuntimeError("the graph did not come up (see up.log)")
            kill_cases(graph, watch, bus, rows)
            record_kill_case(graph, bus, data, rows)
            sim_clamp_case(bus, watch, rows)
            hostile_case(graph, watch, bus, n_hostile, rows)
        finally:
            if bus is not None:
                bus.close()
            graph.close()
        serial_cases(work, rows)
    return rows


def format_table(rows: list[Row]) -> str:
    width = max(len(r.case) for r in rows)
    lines = [f"{'case':<{width}}  result  figure (goal)"]
    for r in rows:
        lines.append(f"{r.case:<{width}}  {'PASS' if r.ok else 'FAIL':6}  {r.figure} ({r.goal})")
    passed = sum(r.ok for r in rows)
    lines.append(f"{passed} passed, {len(rows) - passed} failed")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="sbd bench faults", description=__doc__.split("\n\n")[0])
    parser.add_argument("--hostile", type=int, default=10000, help="malformed messages per key (default 10000)")
    parser.add_argument("--train-s", type=float, default=120.0, help="seconds of training data (default 120)")
    parser.add_argument("--work", help="keep the logs and data here (default: a temporary folder)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    rows = run(args.hostile, args.train_s, args.work)
    if args.json:
        print(json.dumps([r.as_dict() for r in rows], indent=2))
    else:
        print(format_table(rows))
    return 0 if all(r.ok for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
