"""``sbd run device --driver arduino --robot BOX --port URL``: the Arduino buttons box on the bus. ``--robot``
is the box id (every device takes ``--robot``); ``--device BOX`` is the same option under its old name.

- Buttons: every debounced change the box reports is published on ``device/BOX/button`` as
  ``{t, button, pressed}``, in order, from one thread.
- Touch pads (``TOUCH <name> down|up``): every edge is published on ``touch/R`` as ``{t, sensor, pressed}``
  (docs/WIRE.md §10; the receiver measures the durations), ``R`` the ``--touch-robot`` (default: the box's own
  id) and ``sensor`` the pad's name, or what ``--touch-map PAD=SENSOR,...`` names it (a ``<link>/<face>`` of
  the robot's body, docs/TOUCH.md §1). Buttons and pads share one thread, one order and one release path.
- LEDs: ``device/BOX/led`` ``{t, led, state, period?}`` is applied to the box (a blink without ``period``
  blinks at ``--blink-period``). An LED the box does not have, a period out of the sketch's range or a device
  ``ERR`` is counted in the status and logged (at most once a second per LED), never fatal.
- Connection: the port is opened and HELLO awaited (an Uno resets when the port opens); a board that does not
  reset then (a Leonardo, a Micro, DTR reset off) is asked ``PING`` after ``--hello-timeout`` and served when it
  answers (the log says which it was; ``hello`` stays empty). ``OK <cmd> ...`` replies (a firmware that echoes
  the line) are understood and counted (``ok_extra``). A lost port (read or
  write error, a device that stops answering a command or the keep-alive ``PING``) is reported on
  ``state/BOX`` and reopened with a back-off (``--reconnect-min`` doubling to ``--reconnect-max``). Buttons and
  pads that were down when the port was lost are published as released; after the reopen the driver's
  ``STATE?`` resync brings the differences as events (one still held comes back as pressed) and re-applies
  the LEDs. A
  reset of the box mid-session (a HELLO) is handled the same way by the driver.
- ``state/BOX``: ``{t, ok, connected, hello, garbage, reconnects, resets, error}`` at 1 Hz and at once when
  ``ok``/``connected``/``hello``/``reconnects``/``resets`` change (docs/WIRE.md §9.5).
- Garbage lines from the box (a pad name that is not ``[a-z_]+`` included) are skipped by the driver and
  counted (``garbage`` in state and status); a ``down`` for a pad or button already down is counted
  (``duplicates``) and changes nothing.

All serial I/O happens on the base's link thread ("arduino-link"): connect, read events, apply LEDs, ping.
The Zenoh LED callback only stores the newest request per LED; the service loop only publishes ``state``; the
status reply reads counters without taking the driver's lock (which an open waits out for up to
``--hello-timeout``). Teardown turns the LEDs off and closes the port. Reconnection and the connection
counters are ``services.devices.base.DeviceService``'s.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass, replace

from common.config import ConfigError, option
from services.devices.arduino.driver import (
    ArduinoButtons, ArduinoCommandError, ArduinoConnectionError, ArduinoError, DriverConfig,
)
from services.devices.arduino.protocol import (
    Button, Edge, Hello, ProtocolError, Touch, check_name, format_led, format_line,
)
from services.devices.base import DeviceOptions, DeviceService

STATE_PERIOD_S = 1.0  # state/<dev> republish period (1 Hz, and at once on a change: docs/WIRE.md §9.5)
READ_SLICE_S = 0.02  # longest wait for button lines before pending LED requests are looked at (our choice)


@dataclass
class ArduinoOptions(DeviceOptions):
    robot: str = option("box", "box id: device/<robot>/button, device/<robot>/led, state/<robot> "
                               "(compose.yaml's box)", id=True)
    device: str | None = option(None, "the box id under its old name: the same as --robot, and wins over it "
                                      "(compose.yaml gives --device box)", metavar="BOX", id=True)
    port: str = option("/dev/ttyACM0", "serial port: a device path (a pseudo-terminal works) or a pyserial URL "
                                       "(an Uno's usual path)", metavar="URL")
    hello_timeout: float = option(3.0, "s to wait for HELLO after opening the port (an Uno boots in ~1.6 s; "
                                       "DriverConfig)", gt=0)
    reply_timeout: float = option(0.5, "s to wait for OK/ERR to a command before the port counts as lost "
                                       "(DriverConfig)", gt=0)
    keepalive: float = option(2.0, "s between PINGs that check that the box still answers; 0: never (our choice)",
                              ge=0)
    blink_period: float = option(0.5, "blink period, s, of a blink LED message without a period "
                                      "(ui_buttons' record blink)", gt=0)
    touch_robot: str | None = option(None, "the robot whose touch/<robot> the pads' edges go to (default: the "
                                           "box's own id)", metavar="R", id=True)
    touch_map: list[str] = option([], "PAD=SENSOR,...: the sensor name a pad's edges carry on touch/<robot>, "
                                      "e.g. chest=body_link/front (a face of the robot's body); others carry "
                                      "the pad's name")

    def validate(self) -> None:
        if self.device is not None:
            self.robot = self.device
        self.device = self.robot
        if self.touch_robot is None:
            self.touch_robot = self.robot
        super().validate()
        if not self.port:
            raise ConfigError("option 'port': must not be empty")
        pad_sensors(self.touch_map)


def pad_sensors(items: list[str]) -> dict[str, str]:
    """``--touch-map`` items ``PAD=SENSOR`` to {pad: sensor}; ConfigError naming the bad item. Two pads may not
    carry one sensor name (its edges would interleave: a down for a sensor already down)."""
    sensors: dict[str, str] = {}
    for item in items:
        pad, sep, sensor = item.partition("=")
        try:
            check_name(pad, "pad")
        except ProtocolError as exc:
            raise ConfigError(f"option 'touch_map': {item!r}: {exc}") from None
        if not sep or not sensor or sensor != sensor.strip() or " " in sensor:
            raise ConfigError(f"option 'touch_map': {item!r} is not PAD=SENSOR (a sensor name without spaces)")
        if pad in sensors:
            raise ConfigError(f"option 'touch_map': pad {pad!r} is mapped twice")
        if sensor in sensors.values():
            raise ConfigError(f"option 'touch_map': sensor {sensor!r} is named by two pads")
        sensors[pad] = sensor
    return sensors


class ArduinoService(DeviceService[ArduinoButtons]):
    """The teaching box: buttons to ``device/<box>/button``, touch pads to ``touch/<touch robot>``,
    ``device/<box>/led`` to its lights."""

    Options = ArduinoOptions
    rate_hz = 10.0  # the loop only publishes state/<box> (woken at once on a change)

    def __init__(self, options: ArduinoOptions) -> None:
        self.opts = options
        super().__init__(options)
        # one driver object for the whole run: it remembers the LED states across reopens
        self.box = ArduinoButtons(options.port, DriverConfig(hello_timeout_s=options.hello_timeout,
                                                             reply_timeout_s=options.reply_timeout))
        self._lock = threading.Lock()  # guards the fields below that two threads touch
        self._pending: dict[str, tuple[str, float | None]] = {}  # LED -> newest (state, period_s) not yet sent
        self._down: set[Edge] = set()  # the presses (Button or Touch, pressed) last published and not released
        self._sensors = pad_sensors(options.touch_map)  # pad -> the sensor name its touch/<robot> edges carry
        self._led_names: list[str] | None = None  # the box's LEDs from the last STATE? (None: never connected)
        self._last_ok = 0.0  # link thread: the last time the box proved it answers (for the keep-alive)
        self._resets = 0  # link thread: the driver's resets count already logged
        self._last_state_key: tuple | None = None
        self._last_state_at = -float("inf")
        # counters (status)
        self.events = 0  # button messages published (releases after a loss included)
        self.touches = 0  # touch/<robot> messages published (releases after a loss included)
        self.led_messages = 0  # device/<box>/led messages received
        self.leds_applied = 0  # LED requests handed to the driver (sent, or already so)
        self.led_unknown = 0  # requests for an LED the box does not have
        self.led_rejected = 0  # requests the protocol cannot express (blink period out of range, bad name)
        self.led_errors = 0  # requests the box answered with ERR
        self.pings = 0  # keep-alive PINGs answered

    def join_s(self) -> float:
        return self.opts.hello_timeout + self.opts.reply_timeout + 1.0  # an open in progress finishes first

    # -- life cycle -------------------------------------------------------------------------------------------

    def declare(self) -> None:
        box = self.opts.robot
        self.button_pub = self.publisher("device/button", box)
        self.touch_pub = self.publisher("touch", self.opts.touch_robot)
        self.state_pub = self.publisher("state", box)
        self.bus.subscribe("device/led", self._on_led, box)

    def teardown_device(self) -> None:
        self.box.close()  # closed already unless the link thread is still stuck in an open

    # -- bus side ---------------------------------------------------------------------------------------------

    def _on_led(self, key: str, msg: dict) -> None:
        """Zenoh's thread: check the request and keep the newest one per LED for the I/O thread."""
        name, state = msg["led"], msg["state"]
        period = msg.get("period", self.opts.blink_period) if state == "blink" else None
        try:
            format_led(name, state, period)  # what the protocol cannot say is dropped here, not queued
        except ProtocolError as exc:
            with self._lock:
                self.led_messages += 1
                self.led_rejected += 1
            self._warn.warning(f"led:{name}", f"LED request {name!r} {state}: {exc}; dropped")
            return
        with self._lock:
            self.led_messages += 1
            self._pending[name] = (state, period)

    def control(self, now: float, mono: float, driver: ArduinoButtons | None) -> None:
        state = self._state(now)
        key = tuple(state[k] for k in ("ok", "connected", "hello", "reconnects", "resets"))
        if key != self._last_state_key or mono - self._last_state_at >= STATE_PERIOD_S:
            self.state_pub.put(state)
            self._last_state_key, self._last_state_at = key, mono

    def _state(self, now: float) -> dict:
        connected = self.box.is_open  # open: also while HELLO is awaited
        ok = connected and self.link.connected  # HELLO received and resynced on the current connection
        hello = self.box.hello
        stats = self.box.stats
        return {"t": now, "ok": ok, "connected": connected,
                "hello": format_line(hello) if ok and isinstance(hello, Hello) else "",
                "garbage": stats.garbage, "reconnects": stats.reconnects, "resets": stats.resets,
                "error": "" if ok else self.link.last_error or ""}

    def device_status(self) -> dict:
        with self._lock:
            down = sorted(ev.name for ev in self._down if isinstance(ev, Button))
            pads_down = sorted(ev.name for ev in self._down if isinstance(ev, Touch))
            pending = len(self._pending)
        stats = self.box.stats
        state = self._state(time.time())
        return {"device": self.opts.robot, "ok": state["ok"], "connected": state["connected"],
                "hello": state["hello"], "garbage": stats.garbage, "last_garbage": stats.last_garbage,
                "pre_hello": stats.pre_hello, "duplicates": stats.duplicates, "unexpected": stats.unexpected,
                "resets": stats.resets, "no_reset_opens": stats.no_reset_opens,
                "ok_extra": stats.ok_extra, "events": self.events, "down": down,
                "touch_robot": self.opts.touch_robot, "touches": self.touches, "pads_down": pads_down,
                "led_messages": self.led_messages, "leds_applied": self.leds_applied,
                "led_pending": pending, "led_unknown": self.led_unknown, "led_rejected": self.led_rejected,
                "led_errors": self.led_errors + stats.command_errors, "pings": self.pings}

    def _publish(self, ev: Edge) -> None:
        """A button's edge on device/<box>/button, a pad's on touch/<robot>; remembers what is held (first:
        whoever hears the message and asks the status sees it counted)."""
        with self._lock:
            (self._down.add if ev.pressed else self._down.discard)(replace(ev, pressed=True))
        if isinstance(ev, Touch):
            self.touches += 1
            self.touch_pub.put({"t": time.time(), "sensor": self._sensors.get(ev.name, ev.name),
                                "pressed": ev.pressed})
        else:
            self.events += 1
            self.button_pub.put({"t": time.time(), "button": ev.name, "pressed": ev.pressed})

    # -- the link thread ------------------------------------------------------------------------------------

    def open_driver(self) -> ArduinoButtons:
        """One open (first time) or reopen (after a loss): the box said HELLO and was resynced, or raise."""
        self._apply_pending(connected=False)  # requests made while away: the driver applies them on open
        # reopen() counts a reconnect: only after a connection that worked
        state = self.box.open() if self._led_names is None else self.box.reopen()
        self._led_names = list(state.leds)
        self._last_ok = time.monotonic()
        self._resets = self.box.stats.resets
        if state.hello is None:
            greeting = (f"no HELLO within {self.opts.hello_timeout} s: the box answered PING without resetting "
                        "(a board that does not reset when the port opens)")
        else:
            greeting = f"{format_line(state.hello)} (a HELLO after the reset that opening the port causes)"
        self.log.info("%s: %s; buttons %s, pads %s, LEDs %s", self.opts.port, greeting, ",".join(state.buttons),
                      ",".join(state.pads) or "none", ",".join(state.leds))
        return self.box

    def exchange(self, box: ArduinoButtons) -> str | None:
        """One slice of I/O: pending LEDs, button events (waiting up to ``READ_SLICE_S``), the keep-alive."""
        try:
            if self._apply_pending(connected=True):
                self._last_ok = time.monotonic()
            events = box.read_events(timeout=READ_SLICE_S)
            for ev in events:
                self._publish(ev)
            if events:
                self._last_ok = time.monotonic()
            if self.opts.keepalive and time.monotonic() - self._last_ok >= self.opts.keepalive:
                box.ping()
                self.pings += 1
                self._last_ok = time.monotonic()
        except ArduinoConnectionError as exc:
            return str(exc)
        except ArduinoError as exc:  # a confused reply (PONG missing): not fatal, the next ping tells
            self.bus.error("arduino", exc)
        if box.stats.resets != self._resets:  # the box reset mid-session (the driver recovered)
            self._resets = box.stats.resets
            self.log.info("%s reset by itself; LEDs re-applied", self.opts.robot)
            self.wake.set()  # publish the state now
        return None

    def close_driver(self, box: ArduinoButtons, lost: bool) -> None:
        if not lost:  # the way out: lights off, then close
            try:
                if box.is_open:
                    for name in box.led_names:
                        box.set_led(name, "off")
            except (ArduinoError, ValueError) as exc:
                self.log.warning("could not turn the LEDs off: %s", exc)
        box.close()
        if lost:
            self.wake.set()  # state/<box> says so now
            with self._lock:
                down = sorted(self._down, key=lambda ev: (isinstance(ev, Touch), ev.name))
            for ev in down:  # their release is unknown: nobody should think they are still held
                self._publish(replace(ev, pressed=False))

    def _apply_pending(self, connected: bool) -> bool:
        """Hand the newest LED requests to the driver; True if the box answered one. Requests that arrive
        before the box's LEDs are known wait; while the port is down the driver remembers them. ``connected``:
        a port that fails under a command is a loss (raised)."""
        if self._led_names is None:
            return False
        with self._lock:
            pending, self._pending = self._pending, {}
        answered = False
        lost: ArduinoConnectionError | None = None
        for name, (state, period) in pending.items():
            if name not in self._led_names:
                self.led_unknown += 1
                self._warn.warning(f"led:{name}", f"no LED {name!r} on {self.opts.robot} "
                                                  f"(LEDs: {', '.join(self._led_names)}); request dropped")
                continue
            try:
                self.box.set_led(name, state, period)
            except ArduinoCommandError as exc:
                self.led_errors += 1
                self._warn.warning(f"led:{name}", f"LED {name!r}: {exc}")
                continue
            except ProtocolError as exc:  # checked in _on_led already; kept so that a slip cannot kill the thread
                with self._lock:
                    self.led_rejected += 1
                self._warn.warning(f"led:{name}", f"LED {name!r} {state}: {exc}; request dropped")
                continue
            except ArduinoConnectionError as exc:
                self.leds_applied += 1  # remembered by the driver, applied after the reconnect
                lost = lost or exc
                continue
            self.leds_applied += 1
            answered = True
        if lost is not None and connected:
            raise lost  # the port failed under a command: a loss (the other requests are remembered)
        return answered
