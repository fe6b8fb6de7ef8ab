"""``sbd run ui-buttons [--device DEV] [--robot R] [--keyboard] [--home imitate] [--speech [--mic DEV | --wav
FILE]]``: the teaching interaction on the bus.

Button presses (``device/DEV/button`` from the Arduino box or the dashboard, or keys with ``--keyboard``) and
command words (``ui/command``: typed, signed, or spoken with ``--speech``, docs/COMMANDS.md) go through the pure
``TeachingMachine``; its effects become ``mode`` (owned here and republished every second), ``ui/event`` and
``device/DEV/led`` messages, and spoken-back confirmations (``--voice``). A ``mode`` published by someone else
is followed. With ``--robot R`` the box teaches that robot only: it publishes ``mode/R`` and ``ui/event/R`` and
follows both ``mode/R`` and the session-wide ``mode`` (docs/WIRE.md §10.1); of ``ui/command`` it takes those for R
and those for no robot (counting and ignoring those for another robot, ``other_robot_commands``), and what it hears
is published for R.
"""
from __future__ import annotations

import os
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass

from common.config import CommonOptions, ConfigError, option
from common.service import Service
from services.ui_buttons.keyboard import KeyboardInput
from services.ui_buttons.machine import Event, MachineConfig, Say, SetLed, SetMode, TeachingMachine
from services.ui_buttons.words import canonical


@dataclass
class UiButtonsOptions(CommonOptions):
    device: str = option("box", "the button box whose device/<device>/button this follows and whose LEDs it drives",
                         id=True)
    robot: str | None = option(None, "the robot this box teaches alone: publishes mode/<robot> and "
                               "ui/event/<robot> (default: every robot of the session)", id=True)
    keyboard: bool = option(False, "also take the buttons from this terminal's keys (t, a, d, u, h, s, r r, q)")
    rate: float = option(40.0, "Hz of the machine's timers (holds, chords, blinking)", gt=0)
    home: str = option("idle", "the mode at start and after the command `stop` (PRESS: imitate)",
                       choices=("idle", "imitate"))
    speech: bool = option(False, "listen for spoken commands (\"hey record\", \"stop\"; PocketSphinx, offline)")
    mic: str | None = option(None, "with --speech: the microphone (a sounddevice name or index; default input)",
                             metavar="DEV")
    wav: str | None = option(None, "with --speech: listen to this 16 kHz mono WAV file instead of a microphone",
                             metavar="FILE")
    voice: str = option("auto", "say confirmations back (auto: with --speech, festival or espeak-ng if installed)",
                        choices=("auto", "festival", "espeak-ng", "off"))

    def validate(self) -> None:
        super().validate()
        if (self.mic is not None or self.wav is not None) and not self.speech:
            raise ConfigError(f"option {'mic' if self.mic is not None else 'wav'!r}: needs --speech")
        if self.mic is not None and self.wav is not None:
            raise ConfigError("option 'wav': give --mic or --wav, not both")


class UiButtonsService(Service):
    """Owns the session's mode; turns button presses into modes, events and lights (seeds 000, 001)."""

    name = "ui-buttons"
    Options = UiButtonsOptions

    def __init__(self, options: UiButtonsOptions) -> None:
        self.rate_hz = options.rate
        super().__init__(options)
        self.machine = TeachingMachine(MachineConfig(home=options.home))
        # the machine is fed from Zenoh's threads and the loop; reentrant because a put can deliver our own
        # message to our own mode subscriber on the same thread
        self._lock = threading.RLock()
        self._last_change_t = -float("inf")  # the stamp of the newest mode change, ours or followed (no republish)
        self._said: deque[float] = deque(maxlen=64)  # the stamps of our latest mode messages: their echoes
        self.keyboard: KeyboardInput | None = None
        self._started = False  # setup published the first mode and lights: effects can be published
        self.counts = {"buttons": 0, "events": 0, "modes": 0, "leds": 0, "commands": 0, "unknown_commands": 0,
                       "other_robot_commands": 0, "heard": 0, "heard_rejected": 0}
        self.listener = None  # speech.Listener with --speech
        self.voice = None  # speech.Voice when confirmations are spoken
        self.speech_error: str | None = None

    def default_id(self) -> str:
        return self.options.device

    def setup(self) -> None:
        dev = self.options.device
        scope = (self.robot,) if self.robot is not None else ()
        self.mode_pub = self.publisher("mode", *scope)
        self.event_pub = self.publisher("ui/event", *scope)
        self.led_pub = self.publisher("device/led", dev)
        self.bus.subscribe("device/button", self._on_button, dev)
        self.command_pub = self.publisher("ui/command")
        self.bus.subscribe("ui/command", self._on_command)
        if self.options.voice != "off" and (self.options.speech or self.options.voice != "auto"):
            from services.ui_buttons.speech import Voice

            self.voice = Voice(self.options.voice)
            self.log.info("confirmations: %s", self.voice.engine or "no voice installed (festival, espeak-ng)")
        if self.options.speech:
            self._start_speech()
        if self.options.keyboard:
            if not os.isatty(sys.stdin.fileno()):
                raise ConfigError("option 'keyboard': standard input is not a terminal")
            self.keyboard = KeyboardInput(sys.stdin.fileno(), machine=self.machine.config, out=sys.stderr)
            self.keyboard.start()
        self._joined = threading.Event()  # a service came up: tell it the mode now, not within a second
        self.bus.watch_alive(lambda service, instance, present: present and self._joined.set())
        running = self._running_mode()
        with self._lock:
            if running is not None:  # restarted mid-session: carry on in the session's mode, do not reset it
                self.machine.follow(running, time.monotonic())
                self.log.info("the session is in %s: keeping it", running)
            self._apply(self.machine.start(time.monotonic()))
            self._started = True

    def _running_mode(self) -> str | None:
        """The mode the other services of the session are in (the most common one), if any is not idle."""
        # with --robot, only that robot's services (their ids are the robot's)
        selector = self.bus.keys.channel_key("srv", "*", self.robot or "*", "status", wildcards=True)
        modes = [reply.get("mode") for key, reply in self.bus.query(selector, timeout=0.5) if key]
        modes = [m for m in modes if m in ("record", "play")]
        return max(set(modes), key=modes.count) if modes else None

    def _on_button(self, key: str, msg: dict) -> None:
        with self._lock:
            self.counts["buttons"] += 1
            before = self.machine.mode
            self._apply(self.machine.button(msg["button"], msg["pressed"], time.monotonic()))
            if self.machine.mode != before:
                self.log.info("%s pressed: mode %s -> %s", msg["button"], before, self.machine.mode)

    def _start_speech(self) -> None:
        """--speech: a listening thread (microphone or WAV) publishing ``ui/command``; --voice speaks back."""
        from services.ui_buttons import speech  # pocketsphinx is loaded only when speech is asked for

        o = self.options
        try:
            if o.wav is not None:
                source = speech.wav_chunks(o.wav)
            else:
                source = lambda stop: speech.microphone(o.mic, stop)  # noqa: E731
            self.listener = speech.Listener(source, self._on_heard, self._on_speech_end)
        except speech.SpeechError as exc:
            raise ConfigError(f"option {'wav' if o.wav is not None else 'speech'!r}: {exc}") from None
        self.listener.start()
        self.log.info("listening to %s", o.wav or o.mic or "the default microphone")

    def _on_heard(self, heard) -> None:
        """The listening thread decided an utterance: a command is published as ``ui/command``."""
        with self._lock:
            self.counts["heard" if heard.command is not None else "heard_rejected"] += 1
        if heard.command is None:
            self.log.debug("heard %r: not a command (%s)", heard.text, heard.reason)
            return
        self.log.info("heard %r (confidence %.2f)", heard.text, heard.confidence)
        self.command_pub.put(heard.command.message(time.time(), "speech", robot=self.robot,
                                                   confidence=heard.confidence))

    def _on_speech_end(self, error: Exception | None) -> None:
        if error is not None:
            self.speech_error = str(error)
            self.log.error("speech stopped: %s", error)
        else:
            self.log.info("speech input ended")

    def _on_command(self, key: str, msg: dict) -> None:
        robot = msg.get("robot")
        if self.robot is not None and robot is not None and robot != self.robot:
            with self._lock:  # another robot's box (or its motions service) takes it
                self.counts["other_robot_commands"] += 1
            return
        with self._lock:
            self.counts["commands"] += 1
            if canonical(msg["command"]) is None:
                self.counts["unknown_commands"] += 1
                self.log.info("command %r from %s: unknown, ignored", msg["command"], msg["source"])
                return
            before = self.machine.mode
            self._apply(self.machine.command(msg["command"], time.monotonic()))
            if self.machine.mode != before:
                self.log.info("%s %r: mode %s -> %s", msg["source"], msg["command"], before, self.machine.mode)

    def _on_mode_message(self, key: str, msg: dict) -> None:
        # Followed here, under the lock, not deferred to the loop as other services do: a mode deferred there
        # could be applied after a press that came later and undo it.
        # a key this box does not own (the session-wide one, for a box of one robot) counts only when its
        # value changes: its owner's republishes must not undo this box's presses (ModeKeys)
        news = self.mode_keys.heard(key, msg["mode"], time.monotonic())
        if key != self.bus.keys.mode(self.robot) and not news:
            return
        with self._lock:
            if msg["t"] in self._said or msg["t"] <= self._last_change_t or msg["mode"] == self.machine.mode:
                # our own echo, or older than the last change. Only a change counts: a mode another client
                # stamped just before one of our republishes is still newer than what we decided
                return
            self._last_change_t = msg["t"]
            self.log.info("mode %s -> %s (published by another client)", self.machine.mode, msg["mode"])
            self.mode = msg["mode"]
            effects = self.machine.follow(msg["mode"], time.monotonic())
            if self._started:  # before that, start() publishes the lights of the mode followed here
                self._apply(effects)

    def tick(self, now: float) -> None:
        mono = time.monotonic()
        if self.keyboard is not None:
            events = self.keyboard.read_events(0.0)
            with self._lock:
                for event in events:
                    self.counts["buttons"] += 1
                    self._apply(self.machine.handle(event))
            if self.keyboard.quit:
                self.stop()
        with self._lock:
            effects = self.machine.tick(mono)
            republish = self.machine.republish(mono)
            if self._joined.is_set():
                self._joined.clear()
                republish = [SetMode(self.machine.mode)]
            if republish:  # once a second: the mode, and every light (a restarted box service gets them back)
                effects += republish + self.machine.leds()
            self._apply(effects)

    def _apply(self, effects: list) -> None:
        """Publish the machine's effects (caller holds the lock)."""
        for effect in effects:
            t = time.time()
            if isinstance(effect, SetMode):
                if effect.mode != self.mode:
                    self._last_change_t = t
                self.mode = effect.mode
                self._said.append(t)
                self.mode_pub.put({"t": t, "mode": effect.mode})
                self.counts["modes"] += 1
            elif isinstance(effect, Event):
                msg = {"t": t, "event": effect.event}
                if effect.action is not None:
                    msg["action"] = effect.action
                self.event_pub.put(msg)
                self.counts["events"] += 1
            elif isinstance(effect, SetLed):
                msg = {"t": t, "led": effect.led, "state": effect.state}
                if effect.period_s is not None:
                    msg["period"] = effect.period_s
                self.led_pub.put(msg)
                self.counts["leds"] += 1
            elif isinstance(effect, Say) and self.voice is not None:
                self.voice.say(effect.text)

    def teardown(self) -> None:
        if self.keyboard is not None:
            self.keyboard.close()
        if self.listener is not None:
            self.listener.stop()
        if self.voice is not None:
            self.voice.close()

    def status(self) -> dict:
        with self._lock:
            extra = {}
            if self.listener is not None:
                extra = {"speech": self.options.wav or self.options.mic or "default", "speech_error": self.speech_error,
                         "voice": self.voice.engine if self.voice is not None else None}
            return {"device": self.options.device, "robot": self.robot, "held": sorted(self.machine.held), **self.counts, **extra}
