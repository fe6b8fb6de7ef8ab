"""The emulator on its own, byte for byte over a real pty, with pyserial as the host."""
from __future__ import annotations

import os
import time
from collections.abc import Iterator

import pytest
import serial

from services.devices.arduino.emulator import ArduinoEmulator, EmulatorConfig, wait_for
from services.devices.arduino.protocol import Led

HELLO = b"HELLO buttons proto=1 fw=1.1.0-emu"


def read_line(ser: serial.Serial, timeout: float = 1.0) -> bytes:
    """One device line (without the newline); fails the test at the deadline."""
    deadline = time.monotonic() + timeout
    buf = b""
    while not buf.endswith(b"\n"):
        if time.monotonic() > deadline:
            raise AssertionError(f"no complete line within {timeout} s, got {buf!r}")
        buf += ser.read(1)
    return buf[:-1]


def ask(ser: serial.Serial, line: bytes, until: bytes) -> list[bytes]:
    """Send a host line, return the device lines up to and including ``until``."""
    ser.write(line + b"\n")
    lines = [read_line(ser)]
    while lines[-1] != until:
        lines.append(read_line(ser))
    return lines


@pytest.fixture
def emu() -> Iterator[ArduinoEmulator]:
    with ArduinoEmulator(EmulatorConfig(boot_s=0.02)) as e:
        yield e


@pytest.fixture
def host(emu: ArduinoEmulator) -> Iterator[serial.Serial]:
    ser = serial.Serial(emu.port, 115200, timeout=0.05)
    assert read_line(ser) == HELLO  # the open resets the "board"
    yield ser
    ser.close()


def test_hello_after_every_open(emu: ArduinoEmulator) -> None:
    for n in (1, 2):
        with serial.Serial(emu.port, 115200, timeout=0.05) as ser:
            assert read_line(ser) == HELLO
        assert wait_for(lambda: not emu.host_connected, 1.0)
        assert emu.stats.host_opens == n
    assert os.path.realpath(emu.port) == emu.pty_path


def test_replies_like_the_sketch(emu: ArduinoEmulator, host: serial.Serial) -> None:
    assert ask(host, b"PING", b"OK PING") == [b"PONG", b"OK PING"]
    assert ask(host, b"LED training blink 500", b"OK LED") == [b"OK LED"]
    assert ask(host, b"LED approve on", b"OK LED") == [b"OK LED"]
    assert ask(host, b"STATE?", b"OK STATE?") == [
        b"BTN training up", b"BTN reset up", b"BTN approve up", b"BTN disapprove up", b"BTN happy up",
        b"BTN sad up", b"TOUCH head up", b"TOUCH chest up", b"TOUCH l_arm up", b"TOUCH r_arm up",
        b"TOUCH l_leg up", b"TOUCH r_leg up", b"LED training blink 500", b"LED approve on", b"LED disapprove off",
        b"OK STATE?"]
    # a blank line gets no reply: the next reply is the PING's
    assert ask(host, b"\n  \nPING\r", b"OK PING") == [b"PONG", b"OK PING"]
    assert ask(host, b"LED happy on", b"ERR 3 unknown led") == [b"ERR 3 unknown led"]
    assert ask(host, b"x" * 70, b"ERR 4 line too long") == [b"ERR 4 line too long"]
    assert ask(host, b"LED training blink 5", b"ERR 2 bad period") == [b"ERR 2 bad period"]
    assert ask(host, b"bogus", b"ERR 1 unknown command") == [b"ERR 1 unknown command"]
    assert emu.led("training") == Led("training", "blink", 0.5)
    assert emu.led("approve") == Led("approve", "on")
    assert emu.host_lines[:3] == ["PING", "LED training blink 500", "LED approve on"]


def test_blink_phase_is_half_on(emu: ArduinoEmulator, host: serial.Serial) -> None:
    ask(host, b"LED training blink 200", b"OK LED")
    t0 = time.monotonic() + 1.0
    lit = [emu.led_lit("training", t0 + k * 0.001) for k in range(200)]
    assert sum(lit) == 100
    assert emu.led_lit("approve") is False


def test_bounces_are_debounced_to_one_line(emu: ArduinoEmulator, host: serial.Serial) -> None:
    emu.press("approve", bounce=4)
    assert read_line(host) == b"BTN approve down"
    emu.release("approve", bounce=4)
    assert read_line(host) == b"BTN approve up"
    emu.glitch("sad", width_s=0.004)  # shorter than the 15 ms debounce: nothing
    emu.tap("happy", hold_s=0.04, bounce=2)
    assert read_line(host) == b"BTN happy down"
    assert read_line(host) == b"BTN happy up"
    assert wait_for(lambda: emu.settled, 1.0)
    assert ask(host, b"PING", b"OK PING") == [b"PONG", b"OK PING"]  # no BTN sad in between
    assert emu.buttons["happy"] is False


def test_pads_are_debounced_like_buttons_and_listed_by_state(emu: ArduinoEmulator, host: serial.Serial) -> None:
    emu.press("chest", bounce=3, pad=True)
    assert read_line(host) == b"TOUCH chest down"
    emu.glitch("head", pad=True)  # shorter than the debounce: nothing
    emu.tap("l_leg", hold_s=0.04, pad=True)
    assert read_line(host) == b"TOUCH l_leg down"
    assert read_line(host) == b"TOUCH l_leg up"
    assert wait_for(lambda: emu.settled, 1.0)
    listing = ask(host, b"STATE?", b"OK STATE?")
    assert [line for line in listing if line.startswith(b"TOUCH")] == [
        b"TOUCH head up", b"TOUCH chest down", b"TOUCH l_arm up", b"TOUCH r_arm up", b"TOUCH l_leg up",
        b"TOUCH r_leg up"]
    assert emu.pads["chest"] is True and emu.buttons["approve"] is False  # a pad is no button
    emu.release("chest", pad=True)
    assert read_line(host) == b"TOUCH chest up"


def test_a_box_without_pads_lists_none() -> None:
    with ArduinoEmulator(EmulatorConfig(boot_s=0.01, pads=())) as bare:
        with serial.Serial(bare.port, 115200, timeout=0.05) as ser:
            assert read_line(ser) == HELLO
            assert not any(line.startswith(b"TOUCH") for line in ask(ser, b"STATE?", b"OK STATE?"))
        with pytest.raises(ValueError, match="no pad 'chest' \\(pads: none\\)"):
            bare.press("chest", pad=True)


def test_reset_turns_leds_off_and_says_hello(emu: ArduinoEmulator, host: serial.Serial) -> None:
    ask(host, b"LED approve on", b"OK LED")
    emu.press("reset")
    assert read_line(host) == b"BTN reset down"
    emu.reset()
    assert read_line(host) == HELLO
    assert emu.led("approve") == Led("approve", "off")
    # a button held through the reset is down in STATE? and has no BTN line of its own
    assert ask(host, b"STATE?", b"OK STATE?")[1] == b"BTN reset down"


def test_bytes_during_boot_are_lost(emu: ArduinoEmulator, host: serial.Serial) -> None:
    emu.reset()
    host.write(b"PING\n")
    assert read_line(host) == HELLO
    assert emu.stats.lost_bytes == 5
    assert ask(host, b"PING", b"OK PING") == [b"PONG", b"OK PING"]


def test_garbage_and_forged_lines(emu: ArduinoEmulator, host: serial.Serial) -> None:
    emu.send_garbage(b"\x00\xffnoise\n")
    emu.send_line("BTN nosuch down")
    assert read_line(host) == b"\x00\xffnoise"
    assert read_line(host) == b"BTN nosuch down"


def test_vanish_and_reappear(emu: ArduinoEmulator, host: serial.Serial) -> None:
    emu.vanish()
    assert not os.path.exists(emu.port)
    with pytest.raises(serial.SerialException):
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            host.read(1)
    with pytest.raises(serial.SerialException):
        serial.Serial(emu.port, 115200)
    emu.reappear()
    assert emu.present
    with serial.Serial(emu.port, 115200, timeout=0.05) as ser:
        assert read_line(ser) == HELLO


def test_without_reset_on_open_only_reset_says_hello() -> None:
    with ArduinoEmulator(EmulatorConfig(boot_s=0.01, reset_on_open=False, link=False)) as emu:
        assert emu.port == emu.pty_path
        assert wait_for(lambda: emu.stats.hellos == 1, 1.0)  # the HELLO at start, to nobody
        with serial.Serial(emu.port, 115200, timeout=0.05) as ser:
            assert ask(ser, b"PING", b"OK PING") == [b"PONG", b"OK PING"]  # no HELLO came first
            emu.reset()
            assert read_line(ser) == HELLO


def test_boot_noise_precedes_hello() -> None:
    with ArduinoEmulator(EmulatorConfig(boot_s=0.02, boot_noise=b"\xf0\x00junk\n")) as emu:
        with serial.Serial(emu.port, 115200, timeout=0.05) as ser:
            assert read_line(ser) == b"\xf0\x00junk"
            assert read_line(ser) == HELLO


def test_bad_names_are_value_errors(emu: ArduinoEmulator) -> None:
    with pytest.raises(ValueError, match="no button 'nope'"):
        emu.press("nope")
    with pytest.raises(ValueError, match="no pad 'approve' \\(pads: head, chest"):
        emu.press("approve", pad=True)
    with pytest.raises(ValueError, match="pads"):
        EmulatorConfig(pads=("pad1",))
    with pytest.raises(ValueError, match="no LED 'nope'"):
        emu.led("nope")
    with pytest.raises(ValueError, match="buttons"):
        EmulatorConfig(buttons=("Bad",))


def test_an_echoing_firmware_repeats_the_whole_line_in_its_ok() -> None:
    with ArduinoEmulator(EmulatorConfig(boot_s=0.01, echo_ok=True)) as emu:
        with serial.Serial(emu.port, 115200, timeout=0.05) as ser:
            assert read_line(ser) == HELLO
            assert ask(ser, b"LED approve on", b"OK LED approve on") == [b"OK LED approve on"]
            assert ask(ser, b"PING", b"OK PING") == [b"PONG", b"OK PING"]
            assert ask(ser, b"LED nope on", b"ERR 3 unknown led") == [b"ERR 3 unknown led"]
