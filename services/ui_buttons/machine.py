"""The teaching state machine: button presses in, mode changes, UI events and LED states out. Pure: no I/O,
time is injected (``now``: any monotonic clock in seconds, the same one for every call, never going back).

Inputs are :meth:`TeachingMachine.button` (a debounced down/up), :meth:`~TeachingMachine.tick` (timers: call
it often, e.g. every 20-50 ms, or at :meth:`~TeachingMachine.next_deadline`), :meth:`~TeachingMachine.follow`
(a ``mode`` someone else published) and :meth:`~TeachingMachine.lost` (the buttons went away). Each returns
a list of effects for the owner to publish:

- :class:`SetMode` -> ``mode`` (``idle``/``record``/``play``)
- :class:`Event` -> ``ui/event`` (``approve``, ``disapprove``, ``undo``, ``reset``, ``action`` + ``action``)
- :class:`SetLed` -> ``device/<dev>/led`` (only changes; :meth:`~TeachingMachine.leds` gives all of them)
- :class:`Say` -> a confirmation for the person (spoken back where a voice is installed, and logged)

Rules (constants in :class:`MachineConfig`):

- Starts in ``home`` (``idle``; PRESS: ``imitate``). The training button (on press) toggles record/play; from idle it goes to record.
- Training light: blinks (0.5 s period) in record, off in play and idle; it flashes fast (0.1 s) while reset is
  held and for 1 s after a reset fires, which overrides the mode's light.
- Approve / disapprove: the event is emitted when the button is up again *and* 0.15 s (``chord_s``) have
  passed since it went down, so that an undo chord can still claim it. Its light goes on at the event and off
  0.3 s later.
- Undo chord: pressing approve while disapprove is held or was pressed less than 0.15 s before (or the other
  way round) emits ``undo`` instead of either event (both lights flash). Holding one and tapping the other
  again gives another undo.
- Reset: only after a 1 s hold (fires while still held); a shorter hold does nothing. The mode is unchanged.
- Happy / sad (``action_buttons``): ``action`` events on press, with the button's name as the action.
- Command words (:meth:`~TeachingMachine.command`, the ``ui/command`` vocabulary of ``words``; PRESS, seed
  003): ``record``, ``edit`` (``feedback``), ``play`` (``replay``) and ``move`` enter their mode; ``stop``
  goes back to ``home``, and so does ``save`` in ``record`` (it ends the recording). The other words (edits,
  undo/redo, next/previous) keep the mode: the motions service applies them. Each accepted word gives a
  :class:`Say`; a word outside the vocabulary is counted (``ignored_commands``) and does nothing.
- Mode republishing: :meth:`~TeachingMachine.republish` returns ``SetMode`` when ``republish_s`` (1 s) have
  passed since the mode was last emitted (or followed), otherwise nothing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Union

from common import buttons
from common.config import check_fields, option
from common.messages import MODES
from services.ui_buttons.words import canonical

IDLE, RECORD, PLAY, IMITATE, EDIT, MOVE = "idle", "record", "play", "imitate", "edit", "move"


@dataclass(frozen=True)
class MachineConfig:
    training_button: str = buttons.TRAINING  # toggles record/play (names: docs/DEVICES.md §4)
    reset_button: str = buttons.RESET  # hold to reset
    approve_button: str = buttons.APPROVE
    disapprove_button: str = buttons.DISAPPROVE
    action_buttons: tuple[str, ...] = buttons.ACTIONS  # buttons that emit `action` events named after them
    training_led: str = buttons.TRAINING  # a button's light has the button's name
    approve_led: str = buttons.APPROVE
    disapprove_led: str = buttons.DISAPPROVE
    record_blink_s: float = option(0.5, gt=0)  # training light blink period while recording (our choice)
    flash_s: float = option(0.3, gt=0)  # approve/disapprove light on-time after their event (our choice)
    chord_s: float = option(0.15, gt=0)  # approve+disapprove pressed this close together is undo (our choice)
    reset_hold_s: float = option(1.0, gt=0)  # hold time before reset fires (our choice: a passing touch does not reset)
    reset_blink_s: float = option(0.1, gt=0)  # training light fast-flash period while reset is held / confirmed (ours)
    reset_confirm_s: float = option(1.0, gt=0)  # fast flash continues this long after reset fired (our choice)
    republish_s: float = option(1.0, gt=0)  # mode republish interval (at least once a second: docs/WIRE.md §7)
    home: str = option(IDLE, choices=MODES)  # the mode at start and after `stop` (idle; PRESS: imitate, seed 003)

    def __post_init__(self) -> None:
        check_fields(self, ValueError, "MachineConfig.{}")
        if self.approve_button == self.disapprove_button:
            raise ValueError("MachineConfig.approve_button and disapprove_button must differ")


@dataclass(frozen=True)
class SetMode:
    """Publish ``mode``."""

    mode: str


@dataclass(frozen=True)
class Event:
    """Publish ``ui/event``; ``action`` only for ``event == "action"``."""

    event: str
    action: str | None = None


@dataclass(frozen=True)
class SetLed:
    """Publish ``device/<dev>/led``; ``period_s`` only for blink."""

    led: str
    state: str
    period_s: float | None = None


@dataclass(frozen=True)
class Say:
    """Confirm to the person what a command did (``text``: a few words, never a command phrase)."""

    text: str


Effect = Union[SetMode, Event, SetLed, Say]

#: The mode each mode word enters (``stop``: the machine's ``home``).
COMMAND_MODES = {"record": RECORD, "edit": EDIT, "play": PLAY, "move": MOVE}


@dataclass(frozen=True)
class ButtonEvent:
    """A debounced button change at time ``t`` (the machine's clock); what the front ends produce."""

    name: str
    pressed: bool
    t: float


@dataclass
class _Vote:
    pressed_at: float  # when the button went down
    pending: bool  # its event is not emitted yet (and was not taken by an undo chord)


class TeachingMachine:
    """See the module docstring."""

    def __init__(self, config: MachineConfig | None = None) -> None:
        self.config = config or MachineConfig()
        c = self.config
        self._mode = c.home
        self._held: set[str] = set()
        self._votes: dict[str, _Vote] = {}  # approve/disapprove presses
        self._reset_down_at: float | None = None
        self._reset_fired = False
        self._reset_flash_until = -math.inf
        self._flash_until = {c.approve_led: -math.inf, c.disapprove_led: -math.inf}
        self._led_out: dict[str, tuple[str, float | None]] = {}  # last emitted LED states
        self._last_mode_at: float | None = None
        self.ignored = 0  # button inputs that did nothing (unknown name, repeated down, up without down)
        self.ignored_commands = 0  # command words outside the vocabulary

    # --- queries -------------------------------------------------------------------------------------------

    @property
    def mode(self) -> str:
        return self._mode

    @property
    def held(self) -> frozenset[str]:
        """Buttons currently down."""
        return frozenset(self._held)

    def leds(self) -> list[SetLed]:
        """The current state of every LED (to re-publish, e.g. when a device service restarts)."""
        return [SetLed(led, state, period) for led, (state, period) in self._led_out.items()]

    def next_deadline(self) -> float | None:
        """The earliest time at which :meth:`tick` (or :meth:`republish`) has something to do, or None."""
        c = self.config
        times = [v.pressed_at + c.chord_s for name, v in self._votes.items() if v.pending and name not in self._held]
        if self._reset_down_at is not None and not self._reset_fired:
            times.append(self._reset_down_at + c.reset_hold_s)
        times += [t for t in (self._reset_flash_until, *self._flash_until.values()) if math.isfinite(t)]
        if self._last_mode_at is not None:
            times.append(self._last_mode_at + c.republish_s)
        return min(times) if times else None

    # --- inputs --------------------------------------------------------------------------------------------

    def start(self, now: float) -> list[Effect]:
        """The initial effects: the mode and every LED (publish them when the owner starts)."""
        self._led_out.clear()
        return [self._mode_effect(now), *self._advance(now), *self._led_effects(now)]

    def button(self, name: str, pressed: bool, now: float) -> list[Effect]:
        """A debounced button change."""
        effects = self._advance(now)
        if pressed:
            effects += self._down(name, now)
        else:
            effects += self._up(name, now)
        effects += self._advance(now)
        return effects + self._led_effects(now)

    def handle(self, event: ButtonEvent) -> list[Effect]:
        """:meth:`button` for a :class:`ButtonEvent`."""
        return self.button(event.name, event.pressed, event.t)

    def tick(self, now: float) -> list[Effect]:
        """Run the timers (pending approve/disapprove, reset hold, light flashes)."""
        return self._advance(now) + self._led_effects(now)

    def republish(self, now: float) -> list[Effect]:
        """``[SetMode(mode)]`` if ``republish_s`` passed since the mode was last emitted, else ``[]``."""
        if self._last_mode_at is None or now >= self._last_mode_at + self.config.republish_s:
            return [self._mode_effect(now)]
        return []

    def follow(self, mode: str, now: float) -> list[Effect]:
        """Someone else published ``mode``: take it over (no SetMode back; republish carries it on)."""
        if mode not in MODES:
            raise ValueError(f"mode {mode!r} is not one of {', '.join(MODES)}")
        self._mode = mode
        self._last_mode_at = now
        return self._advance(now) + self._led_effects(now)

    def command(self, word: str, now: float) -> list[Effect]:
        """A command word (``ui/command``; an alias such as ``feedback`` is taken as its canonical word)."""
        w = canonical(word)
        if w is None:
            self.ignored_commands += 1
            return []
        effects = self._advance(now)
        target = COMMAND_MODES.get(w)
        if w == "stop" or (w == "save" and self._mode == RECORD):
            target = self.config.home
        if target is not None and target != self._mode:
            self._mode = target
            effects += [self._mode_effect(now), Say(f"{target} mode")]
        elif target is None:
            effects.append(Say(w))  # an edit or a program word: the motions service applies it
        return effects + self._led_effects(now)

    def lost(self, now: float) -> list[Effect]:
        """The button source went away: forget held buttons. A held reset is cancelled and a held
        approve/disapprove emits nothing (its release is unknown); completed presses still count."""
        c = self.config
        effects = self._advance(now)
        for name in self._held:
            if name in (c.approve_button, c.disapprove_button) and name in self._votes:
                self._votes[name].pending = False
        self._held.clear()
        self._reset_down_at = None
        return effects + self._led_effects(now)

    # --- internals -------------------------------------------------------------------------------------------

    def _mode_effect(self, now: float) -> SetMode:
        self._last_mode_at = now
        return SetMode(self._mode)

    def _other(self, name: str) -> str:
        c = self.config
        return c.disapprove_button if name == c.approve_button else c.approve_button

    def _led_of(self, button: str) -> str:
        c = self.config
        return c.approve_led if button == c.approve_button else c.disapprove_led

    def _down(self, name: str, now: float) -> list[Effect]:
        c = self.config
        if name in self._held:
            self.ignored += 1
            return []
        known = {c.training_button, c.reset_button, c.approve_button, c.disapprove_button, *c.action_buttons}
        if name not in known:
            self.ignored += 1
            return []
        self._held.add(name)
        if name == c.training_button:
            self._mode = RECORD if self._mode != RECORD else PLAY
            return [self._mode_effect(now)]
        if name == c.reset_button:
            self._reset_down_at, self._reset_fired = now, False
            return []
        if name in (c.approve_button, c.disapprove_button):
            return self._vote(name, now)
        return [Event("action", action=name)]

    def _vote(self, name: str, now: float) -> list[Effect]:
        c = self.config
        other = self._other(name)
        other_vote = self._votes.get(other)
        if other in self._held or (other_vote is not None and other_vote.pending):
            if other_vote is not None:
                other_vote.pending = False
            self._votes[name] = _Vote(now, pending=False)
            for led in (c.approve_led, c.disapprove_led):
                self._flash_until[led] = now + c.flash_s
            return [Event("undo")]
        effects: list[Effect] = []
        previous = self._votes.get(name)
        if previous is not None and previous.pending:  # a second tap of the same button: the first counts now
            effects.append(self._emit_vote(name, now))
        self._votes[name] = _Vote(now, pending=True)
        return effects

    def _emit_vote(self, name: str, now: float) -> Event:
        self._votes[name].pending = False
        self._flash_until[self._led_of(name)] = now + self.config.flash_s
        return Event(name)

    def _up(self, name: str, now: float) -> list[Effect]:
        if name not in self._held:
            self.ignored += 1
            return []
        self._held.discard(name)
        if name == self.config.reset_button:
            self._reset_down_at = None  # fired or not; a short hold just ends here
        return []

    def _advance(self, now: float) -> list[Effect]:
        """Timers up to ``now``: votes whose chord window passed with the button up, the reset hold."""
        c = self.config
        effects: list[Effect] = []
        due = sorted((v.pressed_at, name) for name, v in self._votes.items()
                     if v.pending and name not in self._held and now >= v.pressed_at + c.chord_s)
        for _, name in due:
            effects.append(self._emit_vote(name, now))
        if (self._reset_down_at is not None and not self._reset_fired
                and now >= self._reset_down_at + c.reset_hold_s):  # the same sum as next_deadline()
            self._reset_fired = True
            self._reset_flash_until = now + c.reset_confirm_s
            effects.append(Event("reset"))
        if now >= self._reset_flash_until:  # expired flashes leave no deadline behind
            self._reset_flash_until = -math.inf
        for led, until in self._flash_until.items():
            if now >= until:
                self._flash_until[led] = -math.inf
        return effects

    def _desired_leds(self, now: float) -> dict[str, tuple[str, float | None]]:
        c = self.config
        holding_reset = self._reset_down_at is not None and not self._reset_fired
        if holding_reset or now < self._reset_flash_until:
            training: tuple[str, float | None] = ("blink", c.reset_blink_s)
        elif self._mode == RECORD:
            training = ("blink", c.record_blink_s)
        else:
            training = ("off", None)
        desired = {c.training_led: training}
        for led, until in self._flash_until.items():
            desired[led] = ("on", None) if now < until else ("off", None)
        return desired

    def _led_effects(self, now: float) -> list[Effect]:
        effects: list[Effect] = []
        for led, value in self._desired_leds(now).items():
            if self._led_out.get(led) != value:
                self._led_out[led] = value
                effects.append(SetLed(led, value[0], value[1]))
        return effects
