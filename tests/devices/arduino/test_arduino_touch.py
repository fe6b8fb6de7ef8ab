"""The box's touch pads on the bus, in-process (the ``serve`` fixture) against the emulator over a real pty:
``TOUCH <name> down|up`` edges to ``touch/<robot>`` (``--touch-robot``, ``--touch-map``), bad lines counted,
held pads released when the box vanishes and resynced when it comes back, and the touch service measuring
the durations (docs/WIRE.md §10, docs/TOUCH.md §1)."""
from __future__ import annotations

import time
from typing import Any

import pytest

from common.config import ConfigError, parse
from services.devices.arduino.emulator import ArduinoEmulator, EmulatorConfig
from services.devices.arduino.service import ArduinoOptions, ArduinoService
from services.motions.touch.service import TouchOptions, TouchService
from support import Collector, wait_for, wait_status

BOX, ROBOT = "box", "op3"


@pytest.fixture
def emu():
    with ArduinoEmulator(EmulatorConfig(boot_s=0.02)) as e:
        yield e


def start(serve, emu: ArduinoEmulator, *args: str, listen_touch: bool = True) -> tuple[ArduinoService, Any, Collector,
                                                                                     Collector, Collector]:
    """The box service on ``emu`` with ``args``, served; collectors on its own bus for touch/op3 (unless not
    ``listen_touch``), its buttons, its state."""
    svc = ArduinoService(parse(ArduinoOptions, ["--robot", BOX, "--port", emu.port, "--reconnect-min", "0.05",
                                                "--reconnect-max", "0.2", "--hello-timeout", "1", *args]))
    touches, buttons, states = Collector(), Collector(), Collector()

    def listen(own: Any) -> None:  # on the service's own bus: every message from the first
        if listen_touch:
            own.subscribe("touch", touches, ROBOT)
        own.subscribe("device/button", buttons, BOX)
        own.subscribe("state", states, BOX)

    served = serve(svc, before=listen)
    states.wait(where=lambda m: m["ok"], timeout=5)
    return svc, served, touches, buttons, states


def edges(c: Collector) -> list[tuple[str, bool]]:
    return [(m["sensor"], m["pressed"]) for m in c.messages]


def test_pad_edges_go_to_touch_of_the_robot_under_their_mapped_names(serve, emu):
    svc, _, touches, buttons, _ = start(serve, emu, "--touch-robot", ROBOT, "--touch-map", "chest=body_link/front")
    t0 = time.time()
    emu.press("chest", bounce=3, pad=True)
    emu.press("approve")
    touches.wait(1)
    emu.send_line("TOUCH chest down")  # a down for a pad already down: counted, ignored
    emu.send_line("TOUCH pad1 down")  # a name the protocol does not allow: garbage, ignored
    emu.send_line("TOUCH chest pressed")  # garbage
    emu.tap("head", hold_s=0.05, pad=True)  # not mapped: carries its own name
    touches.wait(3)
    emu.release("chest", pad=True)
    touches.wait(4)
    wait_for(lambda: emu.settled, 2, "the contacts to settle")
    assert edges(touches) == [("body_link/front", True), ("head", True), ("head", False), ("body_link/front", False)]
    assert all(t0 <= m["t"] <= time.time() for m in touches.messages)
    assert [(m["button"], m["pressed"]) for m in buttons.messages] == [("approve", True)]  # buttons apart
    st = wait_for(lambda: (s := svc.device_status())["garbage"] == 2 and s, 2, "the garbage counted")
    assert st["duplicates"] == 1 and st["touches"] == 4 and st["events"] == 1 and st["pads_down"] == []
    assert st["touch_robot"] == ROBOT and st["down"] == ["approve"] and st["ok"] is True
    assert len(touches.messages) == 4  # nothing came of the bad lines


def test_a_vanished_box_releases_its_held_pads_and_the_resync_brings_back_those_still_held(serve, emu):
    svc, _, touches, buttons, states = start(serve, emu)  # --touch-robot: the box's own id
    own = Collector()
    svc.bus.subscribe("touch", own, BOX)
    emu.press("l_arm", pad=True)
    emu.press("r_leg", pad=True)
    emu.press("sad")
    own.wait(2)
    wait_for(lambda: svc.device_status()["down"] == ["sad"], 2, "the button pressed")
    assert touches.messages == []  # nothing on touch/op3: the pads are the box's own
    emu.vanish()
    own.wait(4)
    assert edges(own)[2:] == [("l_arm", False), ("r_leg", False)]  # nobody holds them now
    buttons.wait(where=lambda m: m["button"] == "sad" and not m["pressed"])  # its own key: it may come later
    assert [(m["button"], m["pressed"]) for m in buttons.messages][-1] == ("sad", False)  # the same path
    assert svc.device_status()["pads_down"] == []
    emu.release("l_arm", pad=True)  # let go while unplugged; r_leg still held, head touched meanwhile
    emu.press("head", pad=True)
    wait_for(lambda: emu.settled, 2, "the contacts to settle")
    emu.reappear()
    states.wait(where=lambda m: m["ok"] and m["reconnects"] == 1, timeout=5)
    own.wait(6)
    assert sorted(edges(own)[4:]) == [("head", True), ("r_leg", True)]  # the differences, nothing for l_arm
    st = svc.device_status()
    assert st["pads_down"] == ["head", "r_leg"] and st["touches"] == 6 and st["touch_robot"] == BOX


def test_the_touch_service_measures_the_press_times_of_the_pads(serve, buses, emu, tmp_path):
    touch = TouchService(parse(TouchOptions, ["--robot", ROBOT, "--close-after", "0.1",
                                              "--data-dir", str(tmp_path)]))
    touch_endpoint = serve(touch).endpoint
    svc, served, _, _, _ = start(serve, emu, "--touch-robot", ROBOT, "--touch-map", "l_leg=l_knee/front",
                                 listen_touch=False)
    bus = buses([touch_endpoint, served.endpoint])  # gossip introduces the two services to each other
    wait_for(lambda: svc.touch_pub.matched, 5, "the touch service to subscribe to touch/op3")
    emu.tap("l_leg", hold_s=0.3, pad=True)
    emu.tap("chest", hold_s=0.1, pad=True)  # overlapping: one pattern of two sensors
    wait_for(lambda: svc.touches == 4, 2, "the four edges published")
    st = wait_for(lambda: (s := wait_status(bus, "touch", ROBOT))["counts"]["patterns"] == 1 and s, 5,
                  "the pattern to close")
    assert st["counts"]["unpicked"] == 1  # no instant picked: counted, nothing changes
    assert st["last"]["touch"] == {"l_knee/front": pytest.approx(0.3, abs=0.05),
                                   "chest": pytest.approx(0.1, abs=0.05)}


@pytest.mark.parametrize("argv, names", [
    (["--touch-map", "pad1=x"], "touch_map.*'pad1' is not"),
    (["--touch-map", "chest"], "touch_map.*not PAD=SENSOR"),
    (["--touch-map", "chest=a,head=a"], "touch_map.*'a' is named by two pads"),
    (["--touch-map", "chest=a,chest=b"], "touch_map.*'chest' is mapped twice"),
    (["--touch-robot", "op 3"], "touch_robot"),
])
def test_bad_touch_options_are_config_errors_naming_the_option(argv: list[str], names: str) -> None:
    with pytest.raises(ConfigError, match=names):
        parse(ArduinoOptions, argv)


def test_the_touch_robot_defaults_to_the_box_id() -> None:
    assert parse(ArduinoOptions, ["--robot", "b2"]).touch_robot == "b2"
    assert parse(ArduinoOptions, ["--device", "b3", "--touch-robot", "op3"]).touch_robot == "op3"
