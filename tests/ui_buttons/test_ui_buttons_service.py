"""The ui-buttons service alone on Zenoh: button messages (or keys) in; mode, ui/event and LEDs out."""
import os
import pty
import subprocess
import sys
import time

import pytest

from support import REPO, Collector, free_port, wait_for, wait_status

pytestmark = pytest.mark.slow  # spawns processes, runs the service for seconds


class Box:
    """Plays the Arduino device service: publishes button changes, collects what ui-buttons says."""

    def __init__(self, bus):
        self.bus = bus
        self.buttons = bus.publisher("device/button", "box")
        self.modes, self.events, self.leds = Collector(), Collector(), Collector()
        bus.subscribe("mode", self.modes)
        bus.subscribe("ui/event", self.events)
        bus.subscribe("device/led", self.leds, "box")
        wait_for(lambda: self.buttons.matched, 10, "ui-buttons subscribed")

    def press(self, name, hold=0.0):
        self.buttons.put({"t": time.time(), "button": name, "pressed": True})
        if hold:
            time.sleep(hold)  # holding a button is the input under test
        self.buttons.put({"t": time.time(), "button": name, "pressed": False})


@pytest.fixture
def box(run_served, buses):
    """ui-buttons served in this process (the process and its terminal: the keyboard tests below)."""
    _, endpoint = run_served("ui-buttons", "--device", "box")
    bus = buses([endpoint])
    wait_status(bus, "ui-buttons", "box")
    return Box(bus)


def test_training_toggles_record_and_play_with_the_light(box):
    box.modes.wait(1)  # republished every second
    box.press("training")
    box.modes.wait(where=lambda m: m["mode"] == "record")
    box.leds.wait(where=lambda m: m["led"] == "training" and m["state"] == "blink" and m["period"] == 0.5)
    box.press("training")
    box.modes.wait(where=lambda m: m["mode"] == "play")
    box.leds.wait(where=lambda m: m["led"] == "training" and m["state"] == "off")
    assert wait_status(box.bus, "ui-buttons", "box")["mode"] == "play"


def test_mode_is_republished_every_second(box):
    box.modes.clear()
    msgs = box.modes.wait(3, timeout=4)
    times = [m["t"] for m in msgs]
    # wide bounds over the bus: the exact cadence is the machine's (test_ui_machine's republish test)
    assert all(0.5 <= b - a <= 2.0 for a, b in zip(times, times[1:])), times


def test_approve_disapprove_and_the_undo_chord(box):
    box.press("approve")
    box.events.wait(where=lambda m: m["event"] == "approve")
    box.press("disapprove")
    box.events.wait(where=lambda m: m["event"] == "disapprove")
    box.buttons.put({"t": time.time(), "button": "approve", "pressed": True})
    box.buttons.put({"t": time.time(), "button": "disapprove", "pressed": True})
    box.buttons.put({"t": time.time(), "button": "approve", "pressed": False})
    box.buttons.put({"t": time.time(), "button": "disapprove", "pressed": False})
    box.events.wait(where=lambda m: m["event"] == "undo")
    time.sleep(0.3)  # the chord window has passed: nothing else may come from it
    assert [m["event"] for m in box.events.messages] == ["approve", "disapprove", "undo"]


def test_reset_needs_a_one_second_hold(box):
    box.press("reset", hold=0.4)
    time.sleep(0.8)  # long after the short hold ended: no reset may have fired
    assert not [m for m in box.events.messages if m["event"] == "reset"]
    box.buttons.put({"t": time.time(), "button": "reset", "pressed": True})
    box.leds.wait(where=lambda m: m["led"] == "training" and m["state"] == "blink" and m["period"] == 0.1)
    box.events.wait(where=lambda m: m["event"] == "reset", timeout=3)
    box.buttons.put({"t": time.time(), "button": "reset", "pressed": False})


def test_happy_and_sad_are_actions(box):
    box.press("happy")
    box.press("sad")
    got = box.events.wait(2)
    assert [(m["event"], m["action"]) for m in got] == [("action", "happy"), ("action", "sad")]


def test_a_mode_from_another_client_is_followed(box):
    other = box.bus.publisher("mode")
    wait_for(lambda: other.matched)
    other.put({"t": time.time(), "mode": "play"})
    wait_for(lambda: wait_status(box.bus, "ui-buttons", "box")["mode"] == "play", 5, "play followed")
    box.modes.clear()
    box.modes.wait(1, timeout=3)
    assert box.modes.messages[-1]["mode"] == "play"  # and republished as its own
    box.press("training")  # from play, training goes to record
    box.modes.wait(where=lambda m: m["mode"] == "record")


def test_keyboard_front_end_through_a_pty(spawn, buses):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    master, slave = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "sbd", "run", "ui-buttons", "--keyboard", "--listen", endpoint],
                            stdin=slave, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=REPO)
    os.close(slave)
    try:
        bus = buses([endpoint])
        wait_status(bus, "ui-buttons", "box")
        modes, events = Collector(), Collector()
        bus.subscribe("mode", modes)
        bus.subscribe("ui/event", events)
        os.write(master, b"t")
        modes.wait(where=lambda m: m["mode"] == "record")
        os.write(master, b"h")
        events.wait(where=lambda m: m.get("action") == "happy")
        os.write(master, b"u")
        events.wait(where=lambda m: m["event"] == "undo")
        os.write(master, b"q")
        assert proc.wait(5) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        os.close(master)


def test_keyboard_without_a_terminal_is_a_clear_error(spawn):
    proc = spawn("run", "ui-buttons", "--keyboard")
    assert proc.wait(20) == 2
    assert "not a terminal" in proc.output()
