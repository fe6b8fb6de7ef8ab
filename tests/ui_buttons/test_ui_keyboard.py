from __future__ import annotations

import io
import os
import termios
import time
from collections.abc import Iterator

import pytest

from services.ui_buttons.keyboard import HELP, KeyboardConfig, KeyboardInput, KeyMapper
from services.ui_buttons.machine import ButtonEvent, Event, MachineConfig, SetMode, TeachingMachine

T0 = 50.0


def names(events: list[ButtonEvent]) -> list[tuple[str, bool]]:
    return [(e.name, e.pressed) for e in events]


@pytest.mark.parametrize("key, button", [("t", "training"), ("a", "approve"), ("d", "disapprove"),
                                         ("h", "happy"), ("s", "sad"), ("T", "training")])
def test_keys_are_taps(key: str, button: str) -> None:
    events = KeyMapper().key(key, T0)
    assert events == [ButtonEvent(button, True, T0), ButtonEvent(button, False, T0)]


def test_u_is_the_undo_chord() -> None:
    assert names(KeyMapper().key("u", T0)) == [("approve", True), ("disapprove", True),
                                               ("disapprove", False), ("approve", False)]


def test_r_twice_holds_reset_long_enough() -> None:
    k = KeyMapper()
    assert k.key("r", T0) == []
    assert "press r again within 1 s" in k.pop_notices()[0]
    assert names(k.key("r", T0 + 0.6)) == [("reset", True)]
    assert k.key("r", T0 + 0.7) == []  # already holding
    assert k.next_deadline() == pytest.approx(T0 + 0.6 + 1.05)
    assert k.tick(T0 + 1.6) == []
    assert k.tick(T0 + 1.65) == [ButtonEvent("reset", False, T0 + 1.65)]
    assert k.next_deadline() is None


def test_single_r_expires() -> None:
    k = KeyMapper()
    k.key("r", T0)
    k.tick(T0 + 1.01)
    assert k.pop_notices()[-1] == "reset not confirmed"
    assert k.key("r", T0 + 1.2) == []  # a new first r, not a confirmation


def test_keys_drive_the_machine() -> None:
    k, m = KeyMapper(), TeachingMachine()
    m.start(T0)
    effects: list = []

    def press(key: str, t: float) -> None:
        nonlocal effects
        for ev in k.key(key, t):
            effects += m.handle(ev)

    def until(t_end: float) -> None:
        nonlocal effects
        t = T0
        while t <= t_end:
            for ev in k.tick(t):
                effects += m.handle(ev)
            effects += m.tick(t)
            t += 0.01

    press("t", T0)
    press("a", T0 + 0.5)
    press("u", T0 + 1.0)
    press("h", T0 + 1.5)
    press("r", T0 + 2.0)
    press("r", T0 + 2.5)
    until(T0 + 4.0)
    got = [e for e in effects if isinstance(e, (Event, SetMode)) and e != SetMode("idle")]
    assert got == [SetMode("record"), Event("approve"), Event("undo"), Event("action", "happy"), Event("reset")]


def test_escape_sequences_and_quit() -> None:
    k = KeyMapper()
    assert k.feed(b"\x1b[A\x1b[1;5C\x1bOP", T0) == []  # arrows, ctrl-arrow, F1: nothing (no 'a' leaks)
    assert k.feed(b"x", T0) == []
    k.key("?", T0)
    assert k.pop_notices() == [HELP]
    k.key("r", T0)
    k.key("r", T0 + 0.1)
    assert names(k.feed(b"q", T0 + 0.2)) == [("reset", False)]  # let go of reset on quit
    assert k.quit and k.key("t", T0 + 0.3) == []


def test_margin_follows_the_machine_hold() -> None:
    k = KeyMapper(KeyboardConfig(reset_margin_s=0.1), MachineConfig(reset_hold_s=2.0))
    assert k.reset_hold_s == pytest.approx(2.1)


@pytest.fixture
def pty() -> Iterator[tuple[int, int]]:
    master, slave = os.openpty()
    yield master, slave
    for fd in (master, slave):
        try:
            os.close(fd)
        except OSError:
            pass


def read_until(kb: KeyboardInput, n: int, timeout: float = 2.0) -> list[ButtonEvent]:
    out: list[ButtonEvent] = []
    deadline = time.monotonic() + timeout
    while len(out) < n and time.monotonic() < deadline and not kb.quit:
        out += kb.read_events(deadline - time.monotonic())
    return out


def test_keyboard_input_through_a_pty(pty: tuple[int, int]) -> None:
    master, slave = pty
    before = termios.tcgetattr(slave)
    out = io.StringIO()
    with KeyboardInput(slave, out=out) as kb:
        lflag = termios.tcgetattr(slave)[3]
        assert not lflag & termios.ICANON and not lflag & termios.ECHO  # cbreak: key by key, no echo
        assert lflag & termios.ISIG  # Ctrl-C still interrupts
        os.write(master, b"t")  # no newline needed
        assert names(read_until(kb, 2)) == [("training", True), ("training", False)]
        os.write(master, b"ad")
        assert names(read_until(kb, 4)) == [("approve", True), ("approve", False),
                                            ("disapprove", True), ("disapprove", False)]
        assert kb.read_events(0.02) == []
        os.write(master, b"q")
        assert read_until(kb, 1) == [] and kb.quit
    assert termios.tcgetattr(slave) == before  # restored
    assert out.getvalue().startswith(HELP)


def test_keyboard_reset_release_comes_on_time(pty: tuple[int, int]) -> None:
    master, slave = pty
    machine = MachineConfig(reset_hold_s=0.1)
    with KeyboardInput(slave, KeyboardConfig(reset_margin_s=0.02), machine) as kb:
        os.write(master, b"r")
        assert kb.read_events(0.05) == []
        os.write(master, b"r")
        down = read_until(kb, 1)
        up = read_until(kb, 1)
        assert names(down + up) == [("reset", True), ("reset", False)]
        assert up[0].t - down[0].t >= 0.12


def test_keyboard_end_of_input_quits(pty: tuple[int, int]) -> None:
    master, slave = pty
    with KeyboardInput(slave) as kb:
        os.write(master, b"\x04")
        assert read_until(kb, 1) == [] and kb.quit
    kb2 = KeyboardInput(slave)
    os.close(master)  # the terminal goes away: EIO
    assert kb2.read_events(1.0) == [] and kb2.quit
