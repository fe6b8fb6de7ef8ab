"""The Arduino device service alone on Zenoh (``sbd run device --driver arduino``), against the emulated box
over a real pty: buttons to ``device/box/button``, ``device/box/led`` to the lights, ``state/box``, losses and
reconnects."""
from __future__ import annotations

import signal
import time
from dataclasses import dataclass
from typing import Any

import pytest

from services.devices.arduino.emulator import ArduinoEmulator, EmulatorConfig
from services.devices.arduino.protocol import Led
from support import Collector, ServiceProcess, put_raw, wait_for, wait_status

pytestmark = pytest.mark.slow  # spawns processes, runs service loops for seconds

DEV = "box"
HELLO = "HELLO buttons proto=1 fw=1.1.0-emu"


@dataclass
class Box:
    """The emulated box, the service serving it (a process, or served in this process) and a test peer watching
    its keys."""

    emu: ArduinoEmulator
    proc: ServiceProcess | Any
    bus: Any
    buttons: Collector
    states: Collector
    led_pub: Any

    def status(self) -> dict:
        return wait_status(self.bus, "device", DEV)

    def led(self, name: str, state: str, period: float | None = None) -> None:
        msg = {"t": time.time(), "led": name, "state": state}
        if period is not None:
            msg["period"] = period
        self.led_pub.put(msg)

    def events(self) -> list[tuple[str, bool]]:
        return [(m["button"], m["pressed"]) for m in self.buttons.messages]

    def wait_events(self, n: int, timeout: float = 3.0) -> list[tuple[str, bool]]:
        self.buttons.wait(n, timeout)
        return self.events()

    def marker(self, name: str = "happy") -> list[tuple[str, bool]]:
        """Tap ``name`` once every contact change is reported, and wait for its release on the bus: every
        message the service published before it has arrived (one publisher, in order). Returns all events."""
        wait_for(lambda: self.emu.settled, 2.0, "the emulator's contacts to settle")
        n = len(self.buttons.messages)
        self.emu.tap(name, hold_s=0.03)
        wait_for(lambda: (name, False) in self.events()[n:], 3.0, f"the marker {name} on the bus")
        return self.events()

    def mark(self) -> int:
        """A point in the state/box stream to wait from (take it before the action)."""
        return len(self.states.messages)

    def wait_state(self, since: int, timeout: float = 5.0, **fields: Any) -> dict:
        """The first state/box message after ``since`` whose fields have these values."""

        def match() -> dict | None:
            for m in self.states.messages[since:]:
                if all(m.get(k) == v for k, v in fields.items()):
                    return m
            return None

        return wait_for(match, timeout, f"state/{DEV} with {fields}")

    def index(self, state: dict) -> int:
        return next(i for i, m in enumerate(self.states.messages) if m is state)


@pytest.fixture
def emulators():
    """Emulators made by a test, closed after the services that use them (set up before ``spawn``)."""
    made: list[ArduinoEmulator] = []
    yield made
    for emu in made:
        emu.close()


@pytest.fixture
def box(emulators, spawn, run_served, buses):
    """``box(args=(extra service options...), **emulator config)`` -> a :class:`Box` (connected unless
    ``wait_ok=False``: then the box starts unplugged). The service is served in this process, or runs as ``sbd
    run`` with ``process=True`` (for what only the process shows: its exit, its log)."""

    def start(args: tuple[str, ...] = (), wait_ok: bool = True, process: bool = False, **emu_config: Any) -> Box:
        emu = ArduinoEmulator(EmulatorConfig(link=True, **emu_config))
        emulators.append(emu)
        if not wait_ok:
            emu.vanish()  # unplugged before the service starts
        argv = ("device", "--driver", "arduino", "--device", DEV, "--port", emu.port, "--reconnect-max", "0.4", *args)
        proc, endpoint = spawn.service(*argv) if process else run_served(*argv)
        bus = buses([endpoint])
        buttons, states = Collector(), Collector()
        bus.subscribe("device/button", buttons, DEV)  # declared before state: known to the service first
        bus.subscribe("state", states, DEV)
        led_pub = bus.publisher("device/led", DEV)
        b = Box(emu, proc, bus, buttons, states, led_pub)
        wait_status(bus, "device", DEV)
        wait_for(lambda: led_pub.matched, 5, "the service to subscribe to device/box/led")
        if wait_ok:
            states.wait(where=lambda m: m["ok"], timeout=5)
        return b

    return start


def test_waits_for_hello_after_the_port_opens_and_keeps_trying_without_a_box(box):
    b = box(wait_ok=False, boot_s=0.8, boot_noise=b"\x00\xfe bootloader junk\nBTN approve down\n")
    # no box yet: the service runs, says so, and keeps trying
    st = wait_for(lambda: (s := b.status())["connect_failures"] >= 2 and s, 5, "failed connects")
    assert st["ok"] is False and st["connected"] is False and "cannot open" in st["last_error"]
    assert b.wait_state(0, ok=False, connected=False)["hello"] == ""
    mark = b.mark()
    b.emu.reappear()  # plugged in: the Uno resets when the service opens the port, HELLO 0.8 s later
    wait_for(lambda: b.emu.host_connected, 3, "the service to open the port")
    st = b.status()
    assert st["connected"] is True and st["ok"] is False and st["hello"] == ""  # port open, waiting for HELLO
    ok = b.wait_state(mark, ok=True)
    assert ok["connected"] is True and ok["hello"] == HELLO and ok["reconnects"] == 0 and ok["error"] == ""
    assert ok["garbage"] == 0  # what came before HELLO is ignored, not garbage
    assert b.emu.stats.lost_bytes == 0  # nothing was sent into the boot
    assert b.emu.host_lines[0] == "STATE?"  # the resync comes first
    st = b.status()
    assert st["pre_hello"] == 2 and st["id"] == DEV and st["driver"] == "arduino"
    assert b.marker() == [("happy", True), ("happy", False)]  # the BTN line of the boot noise was no event


def test_bounced_presses_give_exactly_the_debounced_messages(box):
    b = box()
    t0 = time.time()
    b.emu.press("approve", bounce=5)
    b.wait_events(1)
    b.emu.release("approve", bounce=5)
    b.wait_events(2)
    b.emu.tap("training", hold_s=0.05, bounce=3)
    b.emu.glitch("sad")  # shorter than the debounce: nothing
    assert b.marker() == [("approve", True), ("approve", False), ("training", True), ("training", False),
                          ("happy", True), ("happy", False)]
    msgs = b.buttons.messages
    assert all(t0 <= m["t"] <= time.time() for m in msgs)
    assert all(a["t"] <= c["t"] for a, c in zip(msgs, msgs[1:]))
    st = b.status()
    assert st["events"] == 6 and st["down"] == [] and st["garbage"] == 0


def test_led_messages_drive_the_lights_and_teardown_turns_them_off(box):
    b = box(process=True)  # SIGTERM: the process's own way out
    b.led("training", "blink", 0.5)
    b.led("approve", "on")
    wait_for(lambda: b.emu.led("training") == Led("training", "blink", 0.5)
             and b.emu.led("approve") == Led("approve", "on"), 3, "the LEDs to follow")
    b.led("approve", "off")
    b.led("disapprove", "blink")  # no period: --blink-period (0.5 s)
    wait_for(lambda: b.emu.led("approve") == Led("approve", "off")
             and b.emu.led("disapprove") == Led("disapprove", "blink", 0.5), 3, "the LEDs to follow")
    b.led("happy", "on")  # the box has no such light
    b.led("disapprove", "blink", 0.001)  # shorter than the sketch can blink
    put_raw(b.bus, b.bus.keys.led(DEV), b"\x93\x01\x02")  # not a map: dropped by the schema
    b.led("training", "on")  # still served after all that
    wait_for(lambda: b.emu.led("training") == Led("training", "on"), 3, "training on")
    key = b.bus.keys.led(DEV)
    st = wait_for(lambda: (s := b.status())["led_unknown"] == 1 and s["led_rejected"] == 1
                  and s["rejected"] == {key: 1} and s, 3, "the bad requests to be counted")
    assert st["led_errors"] == 0 and st["led_messages"] == 7
    assert b.emu.led("disapprove") == Led("disapprove", "blink", 0.5)  # the bad period changed nothing
    assert not any(line.startswith("LED happy") for line in b.emu.host_lines)  # never sent to the box
    # SIGTERM: the service turns the lights off, closes the port and exits cleanly
    b.proc.signal(signal.SIGTERM)
    assert b.proc.wait(5) == 0
    wait_for(lambda: not b.emu.host_connected, 2, "the port to be closed")
    assert {led.state for led in b.emu.leds.values()} == {"off"}


def test_garbage_lines_are_counted_and_never_fatal(box):
    b = box()
    mark = b.mark()
    b.emu.send_garbage(b"\xff\xfe\xfd\n")
    b.emu.send_garbage(b"BTN approve sideways\n")
    b.emu.send_garbage(b"X" * 3000 + b"\n")  # one overlong line
    b.emu.press("disapprove")
    assert b.wait_events(1) == [("disapprove", True)]
    assert wait_for(lambda: b.status()["garbage"] == 3, 3, "3 garbage lines counted")
    assert b.wait_state(mark, garbage=3)["ok"] is True  # in the 1 Hz state too
    b.led("approve", "on")
    wait_for(lambda: b.emu.led("approve") == Led("approve", "on"), 3, "approve on")
    assert b.proc.alive() and b.status()["losses"] == 0


def test_vanish_releases_held_buttons_then_reappear_resyncs(box):
    b = box()
    b.led("training", "blink", 0.5)
    wait_for(lambda: b.emu.led("training").state == "blink", 3, "training blinking")
    b.emu.press("training")
    b.emu.press("approve")
    assert sorted(b.wait_events(2)) == [("approve", True), ("training", True)]
    n = len(b.events())
    mark = b.mark()
    b.emu.vanish()  # the cable is pulled
    lost = b.wait_state(mark, ok=False)
    assert lost["connected"] is False and lost["error"]
    assert b.wait_events(n + 2)[n:] == [("approve", False), ("training", False)]  # nobody holds them now
    # while away: approve let go, sad pressed, training still held; an LED request waits for the box
    b.emu.release("approve")
    b.emu.press("sad")
    b.led("approve", "on")
    wait_for(lambda: b.emu.settled and b.status()["led_messages"] == 2, 2, "contacts settled, request in")
    mark = b.mark()
    b.emu.reappear()
    back = b.wait_state(mark, ok=True)
    assert back["reconnects"] == 1 and back["hello"] == HELLO
    # the resync: exactly the differences, in the box's order; approve is up and says nothing
    assert b.marker()[n + 2:] == [("training", True), ("sad", True), ("happy", True), ("happy", False)]
    # the lights came back (the box powered up with them off) and the request made while away was applied
    assert b.emu.led("training") == Led("training", "blink", 0.5)
    assert b.emu.led("approve") == Led("approve", "on")
    st = b.status()
    assert st["losses"] == 1 and st["connects"] == 2 and st["down"] == ["sad", "training"]


def test_box_reset_mid_run_is_handled_and_leds_reapplied(box):
    b = box()
    first_ok = b.index(b.wait_state(0, ok=True))
    b.led("approve", "on")
    b.led("training", "blink", 0.2)
    wait_for(lambda: b.emu.led("approve").state == "on" and b.emu.led("training").state == "blink", 3,
             "LEDs applied")
    b.emu.press("disapprove")
    assert b.wait_events(1) == [("disapprove", True)]
    mark = b.mark()
    b.emu.reset()  # the box resets by itself (brown-out, reset button): every light goes off
    assert b.emu.led("approve").state == "off"
    reset = b.wait_state(mark, resets=1)
    assert reset["ok"] is True and reset["reconnects"] == 0 and reset["hello"] == HELLO
    wait_for(lambda: b.emu.led("approve") == Led("approve", "on")
             and b.emu.led("training") == Led("training", "blink", 0.2), 3, "LEDs re-applied")
    b.emu.release("disapprove")
    # the held button survived the reset: no spurious events, only its real release
    assert b.marker() == [("disapprove", True), ("disapprove", False), ("happy", True), ("happy", False)]
    assert all(m["ok"] for m in b.states.messages[first_ok:])  # never reported as lost
    assert b.status()["losses"] == 0


def test_a_box_that_stops_answering_is_detected_and_reopened(box):
    b = box(args=("--keepalive", "0.2", "--reply-timeout", "0.2"))
    b.led("approve", "on")
    wait_for(lambda: b.emu.led("approve").state == "on", 3, "approve on")
    mark = b.mark()
    b.emu.reset(boot_s=60.0)  # hangs: answers nothing, not even the keep-alive PING
    lost = b.wait_state(mark, ok=False)
    assert "no reply to 'PING'" in lost["error"]
    back = b.wait_state(b.index(lost), ok=True)  # reopening the port resets the board (DTR): it boots
    assert back["reconnects"] == 1
    wait_for(lambda: b.emu.led("approve") == Led("approve", "on"), 3, "approve re-applied")
    # the keep-alive goes on after the reopen (the one PING before the hang may have been the unanswered one)
    wait_for(lambda: b.status()["pings"] >= 1, 3, "a keep-alive PING answered after the reopen")


def test_the_box_id_is_robot_and_device_is_its_old_name():
    from services.devices.arduino.service import ArduinoOptions

    assert ArduinoOptions().robot == "box"
    for given, want in (({"robot": "b2"}, "b2"), ({"device": "b3"}, "b3"), ({"robot": "b2", "device": "b3"}, "b3")):
        opts = ArduinoOptions(**given)
        opts.validate()
        assert (opts.robot, opts.device) == (want, want), given


def test_a_box_that_does_not_reset_on_open_is_served_after_the_hello_timeout(box):
    # a Leonardo or Micro: its HELLO went out at power-up, before the service opened the port
    b = box(args=("--hello-timeout", "0.3"), reset_on_open=False, process=True)  # its log
    ok = b.states.messages[-1] if b.states.messages[-1]["ok"] else b.wait_state(0, ok=True)
    assert ok["hello"] == "" and ok["reconnects"] == 0  # no HELLO line to report
    assert b.emu.host_lines[:2] == ["PING", "STATE?"]
    assert "answered PING without resetting" in b.proc.output()
    assert b.status()["no_reset_opens"] == 1
    b.led("approve", "on")
    wait_for(lambda: b.emu.led("approve").state == "on", 3, "approve on")
    assert b.marker() == [("happy", True), ("happy", False)]


def test_an_echoing_firmware_is_not_reset_every_half_second(box):
    b = box(echo_ok=True, process=True)  # its log
    b.led("approve", "on")
    wait_for(lambda: b.emu.led("approve").state == "on", 3, "approve on")
    wait_for(lambda: b.status()["ok_extra"] >= 1, 3, "the echoed OK counted")
    b.led("approve", "off")
    wait_for(lambda: b.emu.led("approve").state == "off", 3, "approve off")
    st = b.status()
    assert st["ok"] is True and (st["connects"], st["losses"]) == (1, 0) and st["garbage"] == 0
    assert st["ok_extra"] == 2 and st["unexpected"] == 0
    assert "a HELLO after the reset" in b.proc.output()
