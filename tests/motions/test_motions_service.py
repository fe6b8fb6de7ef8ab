"""The motions service alone on Zenoh (served in this process): record, edit, undo, play, stop; each of PRESS's
faults (docs/MOTIONS.md §6) is one test here."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from common.config import parse
from services.motions.service import MotionsOptions, MotionsService, thin
from support import Collector, wait_for, wait_status
from test_program import effector


class Rig:
    def __init__(self, serve, buses, data_dir, *extra: str) -> None:
        self.svc = MotionsService(parse(MotionsOptions, ["--robot", "arm", "--sim-robot", "arm-sim",
                                                         "--data-dir", str(data_dir), *extra]))
        self.targets, self.sim_targets, self.program = Collector(), Collector(), Collector()

        def listen(bus) -> None:  # on the service's own bus: every message it publishes, from the first
            bus.subscribe("target", self.targets, "arm")
            bus.subscribe("target", self.sim_targets, "arm-sim")
            bus.subscribe("program", self.program, "arm")

        self.bus = buses([serve(self.svc, before=listen).endpoint])
        wait_status(self.bus, "motions", "arm")
        self.mode = self.bus.publisher("mode")
        self.state = self.bus.publisher("state", "arm")
        self.sim_state = self.bus.publisher("state", "arm-sim")
        self.words = self.bus.publisher("ui/command")
        wait_for(lambda: self.mode.matched and self.state.matched and self.words.matched, 10, "subscribed")
        self.program.wait(1, 5)

    def call(self, op: str, request: dict | None = None) -> dict:
        return self.bus.call(self.bus.keys.srv("motions", "arm", op), request or {}, timeout=5)

    def status(self) -> dict:
        return wait_status(self.bus, "motions", "arm")

    def set_mode(self, mode: str) -> None:
        self.mode.put({"t": time.time(), "mode": mode})
        wait_for(lambda: self.status()["mode"] == mode, 5, f"mode {mode}")

    def word(self, command: str, *args: str) -> None:
        self.words.put({"t": time.time(), "command": command, "source": "speech",
                        **({"args": list(args)} if args else {})})


@pytest.fixture
def rig(serve, buses, tmp_path):
    return Rig(serve, buses, tmp_path, "--countdown", "0")


def record(rig: Rig, times: list[float]) -> str:
    rig.set_mode("record")
    for k, t in enumerate(times):
        rig.state.put({"t": t, "ok": True, "effector": [0.1 * k, 0.0, 0.2]})
    wait_for(lambda: rig.status()["counts"]["recorded"] >= len(times), 5, "samples recorded")
    rig.set_mode("idle")
    return rig.status()["selected"]


def test_record_keeps_timestamps_and_every_recording(rig, tmp_path):
    # PRESS: points at the webcam's rate without time; one trajectory, overwritten by the next; no way to load
    base = time.time()
    first = record(rig, [base, base + 0.1, base + 0.35, base + 0.4])
    got = rig.call("get", {"name": first})["program"]
    assert got["kind"] == "effector" and np.allclose(got["t"], [0.0, 0.1, 0.35, 0.4], atol=1e-9)
    rig.state.put({"t": base + 1, "ok": True, "effector": [0.0, 0.0, 0.0]})  # idle: not recorded
    second = record(rig, [base + 2, base + 2.5])
    assert second != first
    assert [p["name"] for p in rig.call("list")["programs"]] == sorted([first, second])
    rig.svc.stop()
    fresh = MotionsService(parse(MotionsOptions, ["--robot", "arm2", "--data-dir", str(tmp_path)]))
    fresh.store.load_all()
    assert sorted(fresh.store.names()) == sorted([first, second])   # a restart loads both


def test_countdown_skips_the_first_seconds(serve, buses, tmp_path):
    rig = Rig(serve, buses, tmp_path, "--countdown", "0.5")
    rig.set_mode("record")
    rig.state.put({"t": time.time(), "ok": True, "effector": [9.0, 9.0, 9.0]})
    time.sleep(0.6)  # the countdown itself is what is tested: it is time, there is no event to wait on
    for k in range(3):
        rig.state.put({"t": time.time() + k * 0.01, "ok": True, "effector": [0.0, 0.0, float(k)]})
    wait_for(lambda: rig.status()["counts"]["recorded"] >= 3, 5, "samples after the countdown")
    rig.set_mode("idle")
    pts = rig.call("get")["program"]["points"]
    assert [9.0, 9.0, 9.0] not in pts and len(pts) == 3


def test_edits_and_undo_over_the_bus_keep_the_mode(rig):
    p = effector()
    rig.call("put", {"program": p.as_dict()})
    rig.set_mode("edit")
    v = rig.call("edit", {"name": "wave", "edit": "up"})
    assert v["version"] == 2
    assert rig.status()["session"] == "edit"                 # PRESS: every edit dropped back to imitate
    moved = np.array(rig.call("get")["program"]["points"])
    assert np.allclose(moved - p.points, [0, 0, 0.05], atol=1e-12)
    assert rig.call("undo")["version"] == 1                  # PRESS: no undo
    assert np.array(rig.call("get")["program"]["points"]).tobytes() == p.points.tobytes()
    assert rig.call("redo")["version"] == 2
    msgs = rig.program.wait(1, 5, where=lambda m: m["version"] == 2 and m["mode"] == "edit")
    assert msgs[-1]["program"] == "wave"


def test_malformed_edits_and_programs_change_nothing(rig):
    rig.call("put", {"program": effector().as_dict()})
    before = rig.call("get")
    with pytest.raises(RuntimeError, match="edit: unknown"):
        rig.call("edit", {"edit": "explode"})
    with pytest.raises(RuntimeError, match="args"):
        rig.call("edit", {"edit": "bigger", "args": ["huge"]})
    with pytest.raises(RuntimeError, match=r"points\[1\]"):
        rig.call("put", {"program": {**effector().as_dict(), "points": [[0, 0, 0], [0]] + [[0, 0, 0]] * 48}})
    assert rig.call("get") == before


def test_command_words_map_onto_the_operations(rig):
    rig.call("put", {"program": effector().as_dict()})
    rig.word("up", "0.1")
    wait_for(lambda: rig.status()["counts"]["edits"] == 1, 5, "the up word")
    rig.word("undo")
    rig.word("feedback")
    rig.word("dance")
    wait_for(lambda: rig.status()["counts"]["commands"] == 4, 5, "four words")
    st = rig.status()
    assert st["counts"]["unknown_commands"] == 1 and st["session"] == "edit"
    assert rig.call("get")["current"] == 1


def echo_sim(rig: Rig) -> None:
    """What the simulated arm reports: its effector where the last target put it."""
    rig.bus.subscribe("target", lambda key, msg: rig.sim_state.put(
        {"t": time.time(), "ok": True, "effector": msg["position"]}), "arm-sim")


def test_play_on_robot_only_after_sim_and_performed_is_kept(rig):
    echo_sim(rig)
    p = effector(20)
    rig.call("put", {"program": p.as_dict()})
    with pytest.raises(RuntimeError, match="simulation first"):
        rig.call("play", {"on": "robot"})
    assert rig.status()["counts"]["refused"] == 1
    rig.call("play", {"on": "sim"})
    got = rig.sim_targets.wait(20, 5)
    assert np.allclose([m["position"] for m in got], p.points)
    wait_for(lambda: (rig.status()["last_play"] or {}).get("complete"), 5, "played through")
    jit = rig.status()["last_play"]["jitter_ms"]
    assert jit["p99"] < 20
    rig.call("play", {"on": "robot"})
    assert len(rig.targets.wait(20, 5)) == 20
    perf = rig.call("get", {"performed": True})["performed"]
    assert perf[0]["on"] == "sim" and len(perf[0]["points"]) >= 15
    # an edit is a new version: it must be simulated again
    rig.call("edit", {"edit": "yaw"})
    with pytest.raises(RuntimeError, match="simulation first"):
        rig.call("play", {"on": "robot"})
    assert rig.call("play", {"on": "robot", "force": True})["on"] == "robot"


def test_a_play_on_the_twin_follows_its_simulated_time(rig):
    # the twin runs at half speed: its state reports sim_time advancing 0.5 s per wall second, at 20 Hz
    w0, stop = time.time(), threading.Event()

    def twin():
        while not stop.wait(0.05):   # the simulator's state stream is the input under test
            now = time.time()
            rig.sim_state.put({"t": now, "ok": True, "sim_time": 0.5 * (now - w0), "effector": [0.0, 0.0, 0.0]})

    thread = threading.Thread(target=twin, daemon=True)
    thread.start()
    try:
        wait_for(lambda: rig.svc.sim_clock.rate() != 1.0, 5, "the twin's rate measured")
        t = np.linspace(0, 0.5, 26)
        rig.call("put", {"program": {"name": "slow", "kind": "effector", "t": t.tolist(),
                                     "points": np.column_stack([t, t, t]).tolist()}})
        assert rig.call("play", {"on": "sim"})["clock"] == "sim"
        got = rig.sim_targets.wait(26, 10)
        wait_for(lambda: (rig.status()["last_play"] or {}).get("complete"), 10, "played through")
    finally:
        stop.set()
        thread.join(1)
    stamps = [m["t"] for m in got]
    assert stamps[-1] - stamps[0] == pytest.approx(1.0, abs=0.15)   # 0.5 s of simulated time at half speed
    last = rig.status()["last_play"]
    assert last["clock"] == "sim" and last["jitter_ms"]["p99"] < 20
    with pytest.raises(RuntimeError, match="clock: expected"):
        rig.call("play", {"on": "sim", "clock": "moon"})


def test_stop_interrupts_a_play_at_once(rig):   # PRESS: a replay that could not be stopped
    t = np.arange(0, 10, 0.02)
    rig.call("put", {"program": {"name": "long", "kind": "effector", "t": t.tolist(),
                                 "points": np.column_stack([t, t, t]).tolist()}})
    rig.call("play", {"on": "sim"})
    rig.sim_targets.wait(5, 5)
    reply = rig.call("stop")
    assert reply["stopped"] and reply["stopped_after_ms"] < 50   # one tick of the 20 Hz loop
    n = len(rig.sim_targets.messages)
    rig.program.clear()
    assert rig.program.wait(1, 3, where=lambda m: not m["playing"])
    assert len(rig.sim_targets.messages) <= n + 1 and n < 100


def test_faster_plays_faster(rig):   # PRESS: faster/slower changed nothing
    t = np.linspace(0, 0.5, 26)
    rig.call("put", {"program": {"name": "dash", "kind": "effector", "t": t.tolist(),
                                 "points": np.column_stack([t, t, t]).tolist()}})
    rig.call("edit", {"edit": "faster", "args": 0.5})

    def played() -> float:
        rig.sim_targets.clear()
        rig.call("play", {"on": "sim"})
        rig.sim_targets.wait(26, 5)
        stamps = [m["t"] for m in rig.sim_targets.messages]
        return stamps[-1] - stamps[0]

    assert played() == pytest.approx(0.25, abs=0.05)
    rig.call("undo")
    assert played() == pytest.approx(0.5, abs=0.05)


def test_keyframes_play_eased_joint_targets(rig):
    rig.call("put", {"program": {"name": "bow", "kind": "keyframes", "names": ["a", "b"], "t": [0.0, 0.2],
                                 "points": [[0.0, 0.0], [1.0, -1.0]]}})
    rig.call("play", {"on": "sim"})
    got = rig.sim_targets.wait(11, 5)
    assert got[0]["kind"] == "joints" and got[0]["name"] == ["a", "b"]
    pos = np.array([m["position"] for m in got])
    assert np.allclose(pos[-1], [1.0, -1.0]) and np.all(np.diff(pos[:, 0]) >= -1e-12)
    assert pos[1, 0] < 0.1 * 0.5   # eased out of the first key (linear would be 0.1)


def test_library_ops_update_a_repeated_movement_and_add_a_new_one(rig):
    a = np.linspace(0, 2 * np.pi, 60)
    t = np.linspace(0, 2, 60).tolist()
    circle = np.column_stack([np.full(60, 0.3), 0.1 * np.cos(a), 0.3 + 0.1 * np.sin(a)])
    s = np.linspace(-0.1, 0.1, 60)
    for name, pts in (("circle", circle), ("circle2", circle + 0.001), ("hline", np.column_stack([s * 0 + 0.3, s, s * 0 + 0.3]))):
        rig.call("put", {"program": {"name": name, "kind": "effector", "t": t, "points": pts.tolist()}})
    assert rig.call("library_add", {"name": "circle"})["action"] == "add"
    assert rig.call("library_add", {"name": "hline"})["action"] == "add"
    m = rig.call("library_match", {"name": "circle2"})
    assert m["match"] == "circle" and m["same"]
    up = rig.call("library_add", {"name": "circle2"})
    assert up["action"] == "update" and up["movement"] == "circle" and up["count"] == 2
    assert rig.status()["library"] == 2


def test_record_joints_with_the_ops_kind_and_countdown(rig):
    joints = rig.bus.publisher("joints", "arm")
    wait_for(lambda: joints.matched, 5, "joints/arm subscribed")
    with pytest.raises(RuntimeError, match="countdown: expected"):
        rig.call("record", {"countdown": -1})
    with pytest.raises(RuntimeError, match="kind: a recording"):
        rig.call("record", {"kind": "keyframes"})
    name = rig.call("record", {"kind": "joints", "countdown": 0})["recording"]
    msg = rig.program.wait(1, 5, where=lambda m: m.get("recording") == name)[-1]
    assert msg["mode"] == "record" and msg["starts_in"] == 0.0
    base = time.time()
    for k in range(4):
        joints.put({"t": base + 0.02 * k, "name": ["a", "b"], "position": [0.1 * k, -0.1 * k]})
    wait_for(lambda: rig.status()["counts"]["recorded"] >= 4, 5, "joint samples recorded")
    rig.state.put({"t": base + 1, "ok": True, "effector": [1.0, 1.0, 1.0]})   # not what this recording takes
    rig.call("record", {"stop": True})
    got = rig.call("get", {"name": name})["program"]
    assert got["kind"] == "joints" and got["names"] == ["a", "b"] and len(got["t"]) == 4
    assert np.allclose(got["t"], [0.0, 0.02, 0.04, 0.06]) and got["points"][3] == pytest.approx([0.3, -0.3])
    assert rig.call("list")["sim_robot"] == "arm-sim"


def test_thin_keeps_the_ends_and_spreads_evenly():
    assert thin(3, 5) == [0, 1, 2]
    assert thin(10, 4) == [0, 3, 6, 9]
    assert len(thin(100_001, 597)) == 597


def test_program_state_tells_each_change_at_once(rig):
    rig.call("put", {"program": effector().as_dict()})
    for version in (2, 3, 4):   # republished every second anyway: each change must come well before that
        t0 = time.monotonic()
        rig.call("edit", {"edit": "up"})
        rig.program.wait(1, 5, where=lambda m: m["version"] == version)
        assert time.monotonic() - t0 < 0.4, f"program/arm told version {version} only after {time.monotonic() - t0:.2f} s"
