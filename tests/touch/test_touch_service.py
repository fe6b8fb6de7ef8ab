"""The touch service and the motions service served in this process, a scripted device on the test's bus: pick,
touch, interpret, apply as a version; teach by slider and by moving the limp robot; per-user examples
(docs/TOUCH.md §6)."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from common.config import parse
from services.motions.service import MotionsOptions, MotionsService
from services.motions.touch.examples import ExampleStore
from services.motions.touch.interpreter import Context, Example
from services.motions.touch.service import TouchOptions, TouchService
from support import Collector, wait_for, wait_status

NAMES = ["j0", "j1", "j2"]


class Device:
    """A robot on the test's bus: joints/op3 at 50 Hz where the last joints command put it (limp joints where the
    test moves them), state/op3 at 10 Hz, cmd/op3 collected."""

    def __init__(self, bus) -> None:
        self.q = np.zeros(3)
        self.limp: list[str] = []
        self.cmds = Collector()
        self._lock = threading.Lock()
        self.joints = bus.publisher("joints", "op3")
        self.state = bus.publisher("state", "op3")
        self.touch = bus.publisher("touch", "op3")
        bus.subscribe("cmd", self._on_cmd, "op3")
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _on_cmd(self, key: str, msg: dict) -> None:
        self.cmds(key, msg)
        with self._lock:
            if msg["kind"] == "joints":
                for n, v in zip(msg["name"], msg["position"]):
                    self.q[NAMES.index(n)] = v
                    if n in self.limp:
                        self.limp.remove(n)
            elif msg["kind"] == "limp":
                self.limp = list(msg.get("name") or NAMES)

    def move(self, joint: str, value: float) -> None:
        """The user's hand moves a limp joint."""
        with self._lock:
            assert joint in self.limp, f"{joint} is not limp"
            self.q[NAMES.index(joint)] = value

    def _run(self) -> None:
        k = 0
        while not self._stop.wait(0.02):
            with self._lock:
                q = self.q.tolist()
            self.joints.put({"t": time.time(), "name": NAMES, "position": q})
            if k % 5 == 0:
                self.state.put({"t": time.time(), "ok": True, "orientation": [0.0, 0.1 * q[0], 0.0],
                                "cog_velocity": [0.0, 0.0, 0.0]})
            k += 1

    def press(self, sensor: str, seconds: float) -> None:
        t = time.time()
        self.touch.put({"t": t, "sensor": sensor, "pressed": True})
        self.touch.put({"t": t + seconds, "sensor": sensor, "pressed": False})

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)


class Cycle:
    def __init__(self, serve, buses, tmp_path, user: str = "ann", extra: tuple[str, ...] = ()) -> None:
        self.motions = MotionsService(parse(MotionsOptions, ["--robot", "op3", "--record", "joints",
                                                             "--data-dir", str(tmp_path / "motions")]))
        self.touch = TouchService(parse(TouchOptions, ["--robot", "op3", "--user", user, "--close-after", "0.2",
                                                       "--data-dir", str(tmp_path / "touch"), "--settle", "0.2",
                                                       *extra]))
        self.bus = buses([serve(self.motions).endpoint, serve(self.touch).endpoint])
        wait_status(self.bus, "motions", "op3")
        wait_status(self.bus, "touch", "op3")
        self.device = Device(self.bus)
        wait_for(lambda: self.device.touch.matched and self.device.joints.matched, 10, "touch subscribed")

    def call(self, service: str, op: str, request: dict | None = None) -> dict:
        return self.bus.call(self.bus.keys.srv(service, "op3", op), request or {}, timeout=6)

    def status(self) -> dict:
        return wait_status(self.bus, "touch", "op3")

    def keyframe(self, t: float) -> np.ndarray:
        p = self.call("motions", "get", {"name": "crouch"})["program"]
        return np.array(p["points"][p["t"].index(t)])

    def play(self) -> None:
        plays = self.motions.counts["plays"]
        self.call("motions", "play", {"name": "crouch", "on": "robot", "force": True})
        wait_for(lambda: self.motions.counts["plays"] > plays and self.motions.last_play is not None
                 and self.motions.last_play["complete"], 5, "the play done")

    def touched(self, sensor: str, seconds: float, n: int) -> dict:
        self.device.press(sensor, seconds)
        return wait_for(lambda: (s := self.status())["counts"]["patterns"] >= n and s, 5, f"pattern {n}")


@pytest.fixture
def cycle(serve, buses, tmp_path):
    c = Cycle(serve, buses, tmp_path)
    c.call("motions", "put", {"program": {"name": "crouch", "kind": "keyframes", "t": [0.0, 0.4],
                                          "names": NAMES, "points": [[0.0, 0.0, 0.0], [0.2, 0.5, 0.0]]}})
    c.play()
    yield c
    c.device.close()


def test_touch_teach_by_slider_then_interpret_as_a_new_version(cycle, tmp_path):
    with pytest.raises(RuntimeError, match="t: expected"):
        cycle.call("touch", "pick", {"t": "soon"})
    picked = cycle.call("touch", "pick", {"t": 0.38})
    assert picked["keyframe"] and picked["t"] == 0.4 and picked["version"] == 1
    s = cycle.touched("j1/back", 0.3, 1)
    assert s["last"]["known"] is False and s["counts"]["unknown"] == 1   # no example yet: nothing changes
    assert cycle.call("motions", "get")["current"] == 1
    assert cycle.call("touch", "teach", {"on": True, "limp": False})["touch"] == {"j1/back": pytest.approx(0.3)}
    taught = cycle.call("touch", "slider", {"name": ["j1"], "position": [0.8]})
    assert taught["example"] and taught["version"] == 2
    assert np.allclose(cycle.keyframe(0.4), [0.2, 0.8, 0.0])
    assert cycle.status()["teaching"] is False                 # one teaching, one example
    s = cycle.touched("j1/back", 0.6, 2)                        # twice as long: twice the change (α)
    assert s["last"]["known"] and s["last"]["version"] == 3
    assert np.allclose(cycle.keyframe(0.4), [0.2, 1.4, 0.0], atol=1e-9)
    # the robot is shown the new keyframe
    cycle.device.cmds.wait(1, 3, where=lambda m: m["kind"] == "joints" and np.isclose(m["position"][1], 1.4))
    assert cycle.call("motions", "undo")["version"] == 2       # an interpretation is an undo-able version
    stored, _ = ExampleStore(tmp_path / "touch", "ann", NAMES).load()
    assert len(stored) == 1 and np.allclose(stored[0].modification, [0.0, 0.3, 0.0])
    assert stored[0].touch == {"j1/back": pytest.approx(0.3)}


def test_a_misread_is_undone_and_taught_by_moving_the_limp_robot(cycle, tmp_path):
    cycle.call("touch", "pick", {"t": 0.4})
    cycle.touched("j1/back", 0.3, 1)
    cycle.call("touch", "teach", {"limp": False})
    cycle.call("touch", "slider", {"name": ["j1"], "position": [0.8]})          # j1/back: bend j1
    s = cycle.touched("j1/back", 0.3, 2)
    assert s["last"]["known"] and cycle.call("motions", "get")["current"] == 3   # read as j1 + 0.3
    # the user meant j0: teaching undoes the misread, poses the robot before it and lets j0 go limp
    reply = cycle.call("touch", "teach", {"on": True, "limp": ["j0"]})
    assert reply["teaching"] and reply["limp"] == ["j0"]
    assert cycle.call("motions", "get")["current"] == 2
    cycle.device.cmds.wait(1, 5, where=lambda m: m["kind"] == "limp" and m.get("name") == ["j0"])
    wait_for(lambda: cycle.status()["watching"], 5, "watching the limp robot")
    cycle.device.move("j0", 0.45)
    wait_for(lambda: cycle.status()["counts"]["teachings"] == 2, 5, "the move taught")
    assert np.allclose(cycle.keyframe(0.4), [0.45, 0.8, 0.0], atol=1e-9)
    # held again: the keyframe's posture is commanded, j0 included
    cycle.device.cmds.wait(1, 3, where=lambda m: m["kind"] == "joints" and "j0" in m["name"]
                           and np.isclose(m["position"][m["name"].index("j0")], 0.45))
    stored, _ = ExampleStore(tmp_path / "touch", "ann", NAMES).load()
    assert len(stored) == 2 and np.allclose(stored[1].modification, [0.25, 0.0, 0.0])
    # the same touch now blends both examples of j1/back (same context): half of each
    s = cycle.touched("j1/back", 0.3, 3)
    assert s["last"]["known"] and s["last"]["examples"] == 2


def test_touches_without_a_pick_and_other_users_examples_change_nothing(serve, buses, tmp_path):
    c = Cycle(serve, buses, tmp_path, user="ann")
    try:
        s = c.touched("j1/back", 0.2, 1)
        assert s["counts"]["unpicked"] == 1 and "no instant picked" in s["last"]["error"]
        with pytest.raises(RuntimeError, match="no instant picked"):
            c.call("touch", "teach", {"on": True})
        c.call("motions", "put", {"program": {"name": "crouch", "kind": "keyframes", "t": [0.0, 0.4],
                                              "names": NAMES, "points": [[0.0, 0.0, 0.0], [0.2, 0.5, 0.0]]}})
        with pytest.raises(RuntimeError, match="play crouch first"):   # no context without a play
            c.call("touch", "pick", {"t": 0.0, "name": "crouch"})
        c.play()
        # bob taught j1/back; ann did not: her touch means nothing yet
        bob = ExampleStore(tmp_path / "touch", "bob", NAMES)
        bob.append(Example({"j1/back": 0.3}, Context.of([0.0, 0.0, 0.0]), np.array([0.0, 0.3, 0.0])), 0.0)
        c.call("touch", "pick", {"t": 0.4})
        s = c.touched("j1/back", 0.3, 2)
        assert s["last"]["known"] is False and s["examples"] == 0
        assert c.call("motions", "get")["current"] == 1
    finally:
        c.device.close()


def test_the_box_teach_button_toggles_teaching(serve, buses, tmp_path):
    c = Cycle(serve, buses, tmp_path, extra=("--box", "box"))
    try:
        button = c.bus.publisher("device/button", "box")
        wait_for(lambda: button.matched, 10, "the touch service subscribed to the box")

        def press(name: str, n: int) -> dict:
            button.put({"t": time.time(), "button": name, "pressed": True})
            button.put({"t": time.time(), "button": name, "pressed": False})   # a release toggles nothing
            return wait_for(lambda: (s := c.status())["counts"]["button"] >= n and s, 5, f"button press {n}")

        s = press("training", 1)   # nothing picked: refused, said why
        assert s["teaching"] is False and "no instant picked" in s["last_button"]["error"]
        c.call("motions", "put", {"program": {"name": "crouch", "kind": "keyframes", "t": [0.0, 0.4],
                                              "names": NAMES, "points": [[0.0, 0.0, 0.0], [0.2, 0.5, 0.0]]}})
        c.play()
        c.call("touch", "pick", {"t": 0.4})
        c.touched("j1/back", 0.3, 1)
        s = press("training", 2)
        assert s["teaching"] and s["last_button"]["touch"] == {"j1/back": pytest.approx(0.3)}
        button.put({"t": time.time(), "button": "approve", "pressed": True})   # another button: not this one's
        s = wait_for(lambda: (s := c.status())["counts"]["other_buttons"] == 1 and s, 5, "approve heard")
        assert s["teaching"] and s["counts"]["button"] == 2
        s = press("training", 3)
        assert s["teaching"] is False and s["counts"]["button"] == 3 and s["last_button"]["teaching"] is False
    finally:
        c.device.close()
