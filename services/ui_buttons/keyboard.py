"""The teaching buttons from a terminal: keys become the same button events the Arduino box gives, so the
:class:`~services.ui_buttons.machine.TeachingMachine` decides everything (chords, holds, lights) either way.

Keys (case-insensitive)::

    t   training   toggle record / play (from idle: record)
    a   approve
    d   disapprove
    u   undo        (played as the approve+disapprove chord)
    h   happy       (action)
    s   sad         (action)
    r r reset       r twice within 1 s: the reset button is then held for the machine's hold time (+ a margin),
                    so the training light flashes fast and reset fires; a single r only prints a prompt
    ?   help
    q   quit        (also Ctrl-D or end of input)

A terminal has no key-up, so every key is a tap (down and up at the same time), except reset, which needs a
hold: hence the r-r confirmation and the scheduled release. Since keys are taps, ``a`` then ``d`` within the
chord window (0.15 s) is an undo, exactly as on the box. Escape sequences (arrow keys...) are ignored; an
escape sequence split across two reads may leak characters (terminals send them in one piece).

:class:`KeyMapper` is the pure mapping (time injected); :class:`KeyboardInput` reads a tty file descriptor in
cbreak mode (``termios``; restored on close) and yields the events.
"""
from __future__ import annotations

import os
import select
import sys
import termios
import time
import tty
from dataclasses import dataclass
from typing import Callable, Iterator, TextIO

from common.config import check_fields, option
from services.ui_buttons.machine import ButtonEvent, MachineConfig

HELP = "keys: t training (record/play), a approve, d disapprove, u undo, h happy, s sad, r r reset, q quit"


@dataclass(frozen=True)
class KeyboardConfig:
    reset_confirm_s: float = option(1.0, gt=0)  # the second r must come this soon after the first (our choice)
    # a confirmed reset holds the button this much longer than the machine's hold (our choice)
    reset_margin_s: float = option(0.05, gt=0)
    happy_button: str = "happy"  # the button h taps (docs/DEVICES.md §4)
    sad_button: str = "sad"  # the button s taps (docs/DEVICES.md §4)

    def __post_init__(self) -> None:
        check_fields(self, ValueError, "KeyboardConfig.{}")


class KeyMapper:
    """Pure key -> button-event mapping; ``machine`` gives the button names and the reset hold time."""

    def __init__(self, config: KeyboardConfig | None = None, machine: MachineConfig | None = None) -> None:
        self.config = config or KeyboardConfig()
        self.machine = machine or MachineConfig()
        m = self.machine
        self._taps = {"t": m.training_button, "a": m.approve_button, "d": m.disapprove_button,
                      "h": self.config.happy_button, "s": self.config.sad_button}
        self.quit = False
        self._armed_until: float | None = None  # first r seen, waiting for the second
        self._release_at: float | None = None  # reset is held until then
        self._esc = 0  # 0: normal, 1: after ESC, 2: inside a CSI/SS3 sequence
        self._notices: list[str] = []

    @property
    def reset_hold_s(self) -> float:
        """How long a confirmed r-r holds the reset button."""
        return self.machine.reset_hold_s + self.config.reset_margin_s

    def feed(self, data: bytes | str, now: float) -> list[ButtonEvent]:
        """Bytes read from the terminal (one read), at ``now``."""
        text = data.decode("latin-1") if isinstance(data, (bytes, bytearray)) else data
        self._esc = 0  # a lone ESC at the end of the previous read was the Escape key
        events: list[ButtonEvent] = []
        for ch in text:
            if self._esc == 1:
                self._esc = 2 if ch in "[O" else 0  # ESC x (Alt+x) drops x
                continue
            if self._esc == 2:
                if "\x40" <= ch <= "\x7e":
                    self._esc = 0
                continue
            if ch == "\x1b":
                self._esc = 1
                continue
            events += self.key(ch, now)
        return events

    def key(self, ch: str, now: float) -> list[ButtonEvent]:
        """One key at ``now``."""
        events = self.tick(now)
        if self.quit:
            return events
        k = ch.lower()
        m = self.machine
        if k in self._taps:
            name = self._taps[k]
            events += [ButtonEvent(name, True, now), ButtonEvent(name, False, now)]
        elif k == "u":
            a, d = m.approve_button, m.disapprove_button
            events += [ButtonEvent(a, True, now), ButtonEvent(d, True, now),
                       ButtonEvent(d, False, now), ButtonEvent(a, False, now)]
        elif k == "r":
            events += self._reset_key(now)
        elif k == "q" or ch == "\x04":
            events += self.release_all(now)
            self.quit = True
        elif k == "?":
            self._notices.append(HELP)
        return events

    def _reset_key(self, now: float) -> list[ButtonEvent]:
        if self._release_at is not None:
            return []  # already holding reset
        if self._armed_until is not None and now <= self._armed_until:
            self._armed_until = None
            self._release_at = now + self.reset_hold_s
            self._notices.append(f"reset: holding the reset button for {self.reset_hold_s:g} s")
            return [ButtonEvent(self.machine.reset_button, True, now)]
        self._armed_until = now + self.config.reset_confirm_s
        self._notices.append(f"press r again within {self.config.reset_confirm_s:g} s to reset all training")
        return []

    def tick(self, now: float) -> list[ButtonEvent]:
        """Timers: the end of the r-r window, the release of a held reset."""
        events: list[ButtonEvent] = []
        if self._armed_until is not None and now > self._armed_until:
            self._armed_until = None
            self._notices.append("reset not confirmed")
        if self._release_at is not None and now >= self._release_at:
            self._release_at = None
            events.append(ButtonEvent(self.machine.reset_button, False, now))
        return events

    def release_all(self, now: float) -> list[ButtonEvent]:
        """Let go of anything held (the reset button), e.g. on quit."""
        self._armed_until = None
        if self._release_at is None:
            return []
        self._release_at = None
        return [ButtonEvent(self.machine.reset_button, False, now)]

    def next_deadline(self) -> float | None:
        """When :meth:`tick` has something to do next, or None."""
        times = [t for t in (self._armed_until, self._release_at) if t is not None]
        return min(times) if times else None

    def pop_notices(self) -> list[str]:
        """Messages for the user since the last call (prompts, confirmations, help)."""
        notices, self._notices = self._notices, []
        return notices


class KeyboardInput:
    """Button events from the keys typed on the terminal ``fd`` (e.g. ``sys.stdin.fileno()``), which is put in
    cbreak mode (no echo, no line buffering; Ctrl-C still interrupts) by :meth:`start` / ``with`` and restored
    by :meth:`close`. ``out``: where prompts go (None: nowhere). ``clock``: the machine's clock."""

    def __init__(self, fd: int, config: KeyboardConfig | None = None, machine: MachineConfig | None = None, *,
                 out: TextIO | None = None, clock: Callable[[], float] = time.monotonic) -> None:
        self.fd = fd
        self.mapper = KeyMapper(config, machine)
        self.out = out
        self.clock = clock
        self._saved: list | None = None

    def start(self) -> None:
        """Enter cbreak mode (if ``fd`` is a terminal)."""
        if self._saved is None and os.isatty(self.fd):
            self._saved = termios.tcgetattr(self.fd)
            tty.setcbreak(self.fd)
        self._say([HELP])

    def close(self) -> None:
        """Restore the terminal settings."""
        if self._saved is not None:
            try:
                termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            except termios.error:
                pass  # the terminal is gone
            self._saved = None

    def __enter__(self) -> KeyboardInput:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def quit(self) -> bool:
        """True once q, Ctrl-D or the end of input was read."""
        return self.mapper.quit

    def read_events(self, timeout: float) -> list[ButtonEvent]:
        """Button events, waiting up to ``timeout`` s for the first; ``[]`` on timeout or after quit."""
        deadline = self.clock() + max(0.0, timeout)
        while True:
            now = self.clock()
            events = self.mapper.tick(now)
            self._say(self.mapper.pop_notices())
            if events or self.quit:
                return events
            until = deadline
            timer = self.mapper.next_deadline()
            if timer is not None:
                until = min(until, timer)
            readable, _, _ = select.select([self.fd], [], [], max(0.0, until - now))
            if readable:
                try:
                    data = os.read(self.fd, 1024)
                except OSError:
                    data = b""  # EIO: the terminal went away
                now = self.clock()
                events = self.mapper.feed(data, now) if data else self.mapper.key("\x04", now)
                self._say(self.mapper.pop_notices())
                if events or self.quit:
                    return events
            if self.clock() >= deadline:
                return []

    def events(self) -> Iterator[ButtonEvent]:
        """Every button event until quit (blocking)."""
        while not self.quit:
            yield from self.read_events(1.0)

    def _say(self, lines: list[str]) -> None:
        if self.out is not None and lines:
            for line in lines:
                self.out.write(line + "\n")
            self.out.flush()


if __name__ == "__main__":  # try the mapping: python -m services.ui_buttons.keyboard
    with KeyboardInput(sys.stdin.fileno(), out=sys.stdout) as kb:
        for ev in kb.events():
            print(f"{ev.t:.3f} {ev.name} {'down' if ev.pressed else 'up'}", flush=True)
