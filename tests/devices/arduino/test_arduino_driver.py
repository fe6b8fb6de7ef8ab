"""The driver against the emulator over a real pty."""
from __future__ import annotations

import os
import threading
import time
from collections.abc import Iterator

import pytest

from services.devices.arduino.driver import (
    ArduinoButtons, ArduinoCommandError, ArduinoConnectionError, ArduinoError, ArduinoTimeoutError, DriverConfig,
)
from services.devices.arduino.emulator import ArduinoEmulator, EmulatorConfig, wait_for
from services.devices.arduino.protocol import Button, Edge, Led, ProtocolError, Touch

FAST = DriverConfig(hello_timeout_s=1.0, reply_timeout_s=0.3, poll_s=0.01, reopen_pause_s=0.02)


def collect(drv: ArduinoButtons, n: int, timeout: float = 1.0) -> list[Edge]:
    """Read button and pad events until there are ``n`` (or the deadline passes)."""
    events: list[Edge] = []
    deadline = time.monotonic() + timeout
    while len(events) < n and time.monotonic() < deadline:
        events += drv.read_events(timeout=deadline - time.monotonic())
    return events


@pytest.fixture
def emu() -> Iterator[ArduinoEmulator]:
    with ArduinoEmulator(EmulatorConfig(boot_s=0.03, boot_noise=b"\x00\xf8 bootloader junk\nBTN x\n")) as e:
        yield e


@pytest.fixture
def drv(emu: ArduinoEmulator) -> Iterator[ArduinoButtons]:
    d = ArduinoButtons(emu.port, FAST)
    d.open()
    yield d
    d.close()


def test_open_waits_for_hello_ignoring_what_comes_before(emu: ArduinoEmulator) -> None:
    with ArduinoButtons(emu.port, FAST) as drv:
        assert drv.hello is not None and drv.hello.fw == "1.1.0-emu"
        assert drv.stats.pre_hello == 2 and drv.stats.garbage == 0
        assert drv.button_names == ["training", "reset", "approve", "disapprove", "happy", "sad"]
        assert drv.led_names == ["training", "approve", "disapprove"]
        assert drv.pad_names == ["head", "chest", "l_arm", "r_arm", "l_leg", "r_leg"]
        assert drv.pads == dict.fromkeys(drv.pad_names, False)
        assert drv.buttons == dict.fromkeys(drv.button_names, False)


def test_no_hello_times_out_with_a_clear_error() -> None:
    master, slave = os.openpty()  # a port where nothing answers
    try:
        drv = ArduinoButtons(os.ttyname(slave), DriverConfig(hello_timeout_s=0.2, poll_s=0.01))
        with pytest.raises(ArduinoTimeoutError, match="no HELLO .* within 0.2 s.*sketch flashed"):
            drv.open()
        assert not drv.is_open
        assert isinstance(ArduinoTimeoutError("x"), ArduinoConnectionError)
    finally:
        os.close(master)
        os.close(slave)


def test_missing_port_is_a_connection_error(tmp_path) -> None:
    with pytest.raises(ArduinoConnectionError, match="cannot open"):
        ArduinoButtons(str(tmp_path / "ttyNOPE"), FAST).open()


def test_press_and_release_become_events(emu: ArduinoEmulator, drv: ArduinoButtons) -> None:
    emu.press("approve", bounce=3)
    assert collect(drv, 1) == [Button("approve", True)]
    emu.release("approve", bounce=3)
    assert collect(drv, 1) == [Button("approve", False)]
    emu.tap("happy", hold_s=0.03)
    assert collect(drv, 2) == [Button("happy", True), Button("happy", False)]
    assert drv.read_events(timeout=0.0) == []
    assert drv.buttons["happy"] is False


def test_touch_pads_become_events_of_their_own(emu: ArduinoEmulator, drv: ArduinoButtons) -> None:
    emu.press("chest", bounce=2, pad=True)
    emu.press("approve")
    assert sorted(collect(drv, 2), key=str) == [Button("approve", True), Touch("chest", True)]
    assert drv.pads["chest"] is True and "chest" not in drv.buttons
    emu.send_line("TOUCH chest down")  # a down for a pad already down: counted, no event
    emu.send_line("TOUCH pad1 down")  # not a pad name ([a-z_]+): garbage
    emu.send_line("TOUCH chest sideways")  # garbage
    emu.release("chest", pad=True)
    assert collect(drv, 1) == [Touch("chest", False)]
    assert drv.stats.duplicates == 1 and drv.stats.garbage == 2
    state = drv.resync()
    assert state.pads == dict.fromkeys(drv.pad_names, False) and state.buttons["approve"] is True
    assert drv.read_events(0.0) == []


def test_led_commands_reach_the_emulator(emu: ArduinoEmulator, drv: ArduinoButtons) -> None:
    drv.set_led("training", "blink", 0.5)
    drv.set_led("approve", "on")
    assert emu.led("training") == Led("training", "blink", 0.5)
    assert emu.led("approve") == Led("approve", "on")
    sent = len(emu.host_lines)
    drv.set_led("approve", "on")  # already so: nothing sent
    assert len(emu.host_lines) == sent
    drv.set_led("approve", "off")
    assert emu.led("approve") == Led("approve", "off")
    with pytest.raises(ArduinoCommandError, match="ERR 3 unknown led") as info:
        drv.set_led("happy", "on")
    assert info.value.code == 3
    with pytest.raises(ProtocolError, match="period_s"):
        drv.set_led("training", "blink")
    assert drv.ping() < 0.3


def test_resync_reports_states(emu: ArduinoEmulator, drv: ArduinoButtons) -> None:
    drv.set_led("disapprove", "blink", 0.1)
    emu.press("sad")
    assert collect(drv, 1) == [Button("sad", True)]
    state = drv.resync()
    assert state.buttons["sad"] is True and state.buttons["approve"] is False
    assert state.leds["disapprove"] == Led("disapprove", "blink", 0.1)
    assert drv.read_events(0.0) == []  # nothing changed: no events from the resync


def test_garbage_lines_are_counted_and_skipped(emu: ArduinoEmulator, drv: ArduinoButtons) -> None:
    emu.send_garbage(b"\xff\xfe\xfd\n")
    emu.send_garbage(b"BTN approve sideways\n")
    emu.send_garbage(b"X" * 3000 + b"\n")  # over the driver's buffer: one garbage line
    emu.press("training")
    assert collect(drv, 1) == [Button("training", True)]
    assert wait_for(lambda: drv.read_events(0.0) == [] and drv.stats.garbage >= 3, 1.0)
    assert drv.stats.garbage == 3
    assert "64-character" in drv.stats.last_garbage or "newline" in drv.stats.last_garbage
    drv.set_led("training", "on")  # still in step with the device
    assert emu.led("training") == Led("training", "on")


def test_vanish_raises_connection_error_and_reappear_reopens(emu: ArduinoEmulator, drv: ArduinoButtons) -> None:
    drv.set_led("training", "blink", 0.5)
    emu.press("approve")
    emu.press("l_arm", pad=True)
    assert sorted(collect(drv, 2), key=str) == [Button("approve", True), Touch("l_arm", True)]
    emu.vanish()
    with pytest.raises(ArduinoConnectionError, match="lost"):
        collect(drv, 1)
    assert not drv.is_open and drv.buttons == {} and drv.held_when_closed == ["approve"]
    assert drv.pads == {} and drv.pads_held_when_closed == ["l_arm"]
    emu.release("l_arm", pad=True)  # let go while unplugged: the resync says nothing of it
    with pytest.raises(ArduinoConnectionError, match="not open"):
        drv.read_events(0.0)
    with pytest.raises(ArduinoConnectionError):
        drv.set_led("approve", "on")  # remembered for the reopen
    with pytest.raises(ArduinoConnectionError, match="cannot open"):
        drv.reopen()  # still unplugged
    emu.reappear()
    state = drv.reopen()
    assert drv.stats.reconnects == 1
    # re-applied after the reconnect: the device came back with every LED off
    assert emu.led("training") == Led("training", "blink", 0.5)
    assert emu.led("approve") == Led("approve", "on")
    assert state.leds["approve"] == Led("approve", "on")
    # approve is still held: the resync reports it, and it comes out as an event again
    assert state.buttons["approve"] is True
    assert collect(drv, 1) == [Button("approve", True)]
    emu.release("approve")
    assert collect(drv, 1) == [Button("approve", False)]


def test_device_reset_mid_session_is_recovered(emu: ArduinoEmulator, drv: ArduinoButtons) -> None:
    drv.set_led("disapprove", "on")
    hellos = emu.stats.hellos
    emu.reset()
    assert wait_for(lambda: emu.stats.hellos == hellos + 1, 1.0)
    drv.read_events(0.1)  # sees the HELLO, re-applies the LEDs
    assert drv.stats.resets == 1
    assert emu.led("disapprove") == Led("disapprove", "on")


def test_command_sent_during_a_reset_is_repeated(emu: ArduinoEmulator, drv: ArduinoButtons) -> None:
    emu.reset()  # the LED line is lost in the boot, the HELLO tells the driver to send it again
    drv.set_led("approve", "on")
    assert emu.led("approve") == Led("approve", "on")
    assert drv.stats.resets == 1


def test_silent_device_is_a_timeout(emu: ArduinoEmulator, drv: ArduinoButtons) -> None:
    emu.reset(boot_s=5.0)  # hangs in reset: the command is lost and nothing answers
    with pytest.raises(ArduinoTimeoutError, match="no reply to 'LED approve on' within 0.3 s"):
        drv.set_led("approve", "on")
    assert not drv.is_open
    emu.reset()  # the board comes back; the service reopens
    drv.reopen()
    assert emu.led("approve") == Led("approve", "on")


def test_other_threads_can_set_leds_while_reading(emu: ArduinoEmulator, drv: ArduinoButtons) -> None:
    done = threading.Event()

    def reader() -> None:
        while not done.is_set():
            drv.read_events(0.05)

    thread = threading.Thread(target=reader, daemon=True)
    thread.start()
    try:
        for state in ("on", "off", "on"):
            drv.set_led("training", state)
            assert emu.led("training").state == state
    finally:
        done.set()
        thread.join(2.0)


def test_wrong_device_is_refused() -> None:
    master, slave = os.openpty()
    try:
        os.write(master, b"")
        drv = ArduinoButtons(os.ttyname(slave), FAST)
        timer = threading.Timer(0.1, lambda: os.write(master, b"HELLO motors proto=1 fw=2\n"))
        timer.start()
        with pytest.raises(ArduinoError, match="expected a 'buttons' device"):
            drv.open()
        timer.join()
    finally:
        os.close(master)
        os.close(slave)


def test_bounced_training_press_records_once(emu: ArduinoEmulator, drv: ArduinoButtons) -> None:
    """End to end: a chattering button, debounced by the (emulated) sketch, toggles the mode once."""
    from services.ui_buttons.machine import SetMode, TeachingMachine

    machine = TeachingMachine()
    modes = []
    emu.tap("training", hold_s=0.05, bounce=5)
    for ev in collect(drv, 2):
        modes += [e.mode for e in machine.button(ev.name, ev.pressed, time.monotonic()) if isinstance(e, SetMode)]
    assert modes == ["record"]


def test_injected_serial_object(emu: ArduinoEmulator) -> None:
    import serial

    ser = serial.Serial()  # not open yet: the driver opens it, and reopens it after a loss
    ser.port, ser.baudrate = emu.port, 115200
    drv = ArduinoButtons(ser, FAST)
    drv.open()
    assert ser.is_open and ser.timeout == FAST.poll_s
    drv.set_led("approve", "on")
    emu.vanish()
    with pytest.raises(ArduinoConnectionError):
        collect(drv, 1)
    emu.reappear()
    drv.reopen()
    assert emu.led("approve") == Led("approve", "on")
    drv.close()
    assert not ser.is_open


def test_a_board_that_does_not_reset_on_open_is_asked_instead() -> None:
    # a Leonardo, a Micro, DTR reset off: its HELLO went out at power-up, to nobody
    with ArduinoEmulator(EmulatorConfig(boot_s=0.01, reset_on_open=False)) as emu:
        assert wait_for(lambda: emu.stats.hellos == 1, 1.0)
        config = DriverConfig(hello_timeout_s=0.2, reply_timeout_s=0.3, poll_s=0.01, reopen_pause_s=0.02)
        drv = ArduinoButtons(emu.port, config)
        state = drv.open()
        assert drv.answered_without_reset and drv.hello is None and state.hello is None
        assert list(state.leds) == ["training", "approve", "disapprove"]
        assert emu.host_lines[:2] == ["PING", "STATE?"]
        drv.set_led("approve", "on")
        emu.press("sad")
        assert collect(drv, 1) == [Button("sad", True)]
        drv.close()
        emu.release("sad")
        state = drv.reopen()  # after a reconnect: still no HELLO, the board answers again
        assert drv.answered_without_reset and drv.stats.no_reset_opens == 2 and drv.stats.reconnects == 1
        assert state.buttons["sad"] is False and emu.led("approve") == Led("approve", "on")
        emu.reset()  # a reset on this board still says HELLO, and the driver recovers as ever
        assert wait_for(lambda: emu.stats.hellos == 2, 1.0)
        drv.ping()
        assert drv.hello is not None and drv.stats.resets == 1
        drv.close()


def test_a_board_that_says_nothing_at_all_is_a_timeout_naming_both_tries() -> None:
    master, slave = os.openpty()  # nothing answers: no HELLO, no PONG
    try:
        drv = ArduinoButtons(os.ttyname(slave), DriverConfig(hello_timeout_s=0.1, reply_timeout_s=0.1, poll_s=0.01))
        with pytest.raises(ArduinoTimeoutError, match="no HELLO .* within 0.1 s.* no answer to PING"):
            drv.open()
        assert not drv.is_open
    finally:
        os.close(master)
        os.close(slave)


def test_a_firmware_that_echoes_the_whole_line_in_its_ok_is_understood() -> None:
    with ArduinoEmulator(EmulatorConfig(boot_s=0.01, echo_ok=True)) as emu:
        with ArduinoButtons(emu.port, FAST) as drv:
            drv.set_led("approve", "on")
            drv.set_led("training", "blink", 0.5)
            assert emu.sent_lines[-2:] == ["OK LED approve on", "OK LED training blink 500"]
            assert emu.led("training") == Led("training", "blink", 0.5)
            assert drv.ping() < FAST.reply_timeout_s
            assert drv.stats.ok_extra == 2 and drv.stats.garbage == 0 and drv.stats.reconnects == 0
            assert drv.stats.unexpected == 0
