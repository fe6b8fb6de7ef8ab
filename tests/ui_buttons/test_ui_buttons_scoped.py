"""``ui-buttons --robot R`` (docs/WIRE.md §10.1), served in this process on real Zenoh peers: a box bound to
robot1 publishes ``mode/robot1`` and ``ui/event/robot1`` only, follows a change of the session-wide mode, and a
session-wide box republishing its own mode every second does not undo robot1's presses."""
from __future__ import annotations

import time

from common.config import parse
from services.ui_buttons.service import UiButtonsOptions, UiButtonsService
from support import Collector, wait_for, wait_status


def press(pub, name: str) -> None:
    for pressed in (True, False):
        pub.put({"t": time.time(), "button": name, "pressed": pressed})


def test_a_box_bound_to_one_robot_speaks_on_its_keys_only(serve, buses):
    scoped = serve(UiButtonsService(parse(UiButtonsOptions, ["--device", "box1", "--robot", "robot1"])))
    everyone = serve(UiButtonsService(parse(UiButtonsOptions, ["--device", "box"])))
    bus = buses([scoped.endpoint, everyone.endpoint])
    assert wait_status(bus, "ui-buttons", "box1")["robot"] == "robot1"
    wait_status(bus, "ui-buttons", "box")
    modes, events = {k: Collector() for k in ("all", "r1")}, {k: Collector() for k in ("all", "r1")}
    for k, scope in (("all", ()), ("r1", ("robot1",))):
        bus.subscribe("mode", modes[k], *scope)
        bus.subscribe("ui/event", events[k], *scope)
    box1, box = bus.publisher("device/button", "box1"), bus.publisher("device/button", "box")
    wait_for(lambda: box1.matched and box.matched, 5, "the boxes subscribed to their buttons")

    press(box1, "training")
    modes["r1"].wait(where=lambda m: m["mode"] == "record")
    press(box1, "approve")
    events["r1"].wait(where=lambda m: m["event"] == "approve")
    # two republishes of the session-wide box's idle later, box1 is still in record
    t = time.time()
    modes["all"].wait(2, timeout=4, where=lambda m: m["t"] > t)
    assert wait_status(bus, "ui-buttons", "box1")["mode"] == "record"
    assert wait_status(bus, "ui-buttons", "box")["mode"] == "idle"  # box1 never spoke on the session's key
    assert all(m["mode"] == "idle" for m in modes["all"].messages) and events["all"].messages == []

    press(box, "training")  # idle -> record -> play: a change of the session-wide mode addresses every robot
    modes["all"].wait(where=lambda m: m["mode"] == "record")
    press(box, "training")
    modes["r1"].wait(where=lambda m: m["mode"] == "play")  # and says so on robot1's key
    assert wait_status(bus, "ui-buttons", "box1")["mode"] == "play"


def test_a_box_bound_to_one_robot_ignores_commands_for_another(serve, buses):
    scoped = serve(UiButtonsService(parse(UiButtonsOptions, ["--device", "box1", "--robot", "robot1",
                                                             "--home", "imitate", "--voice", "off"])))
    bus = buses([scoped.endpoint])
    words = bus.publisher("ui/command")
    wait_for(lambda: words.matched, 5, "ui-buttons subscribed to ui/command")
    status = lambda: wait_status(bus, "ui-buttons", "box1")  # noqa: E731
    words.put({"t": time.time(), "command": "record", "source": "typed", "robot": "robot2"})
    wait_for(lambda: status()["other_robot_commands"] == 1, 5, "robot2's record counted")
    assert status()["mode"] == "imitate" and status()["commands"] == 0   # nothing reached the machine
    words.put({"t": time.time(), "command": "record", "source": "typed", "robot": "robot1"})
    wait_for(lambda: status()["mode"] == "record", 5, "robot1's own record")
    words.put({"t": time.time(), "command": "stop", "source": "typed"})   # for no robot: every box takes it
    wait_for(lambda: status()["mode"] == "imitate", 5, "a session-wide stop")
    assert status()["commands"] == 2 and status()["other_robot_commands"] == 1
