"""``sbd run device --driver arduino --device DEV --port URL``: the Arduino buttons box on the bus.

- Buttons: every debounced change the box reports is published on ``device/DEV/button`` as
  ``{t, button, pressed}``, in order, from one thread.
- LEDs: ``device/DEV/led`` ``{t, led, state, period?}`` is applied to the box (a blink without ``period``
  blinks at ``--blink-period``). An LED the box does not have, a period out of the sketch's range or a device
  ``ERR`` is counted in the status and logged (at most once a second per LED), never fatal.
- Connection: the port is opened and HELLO awaited (an Uno resets when the port opens); a lost port (read or
  write error, a device that stops answering a command or the keep-alive ``PING``) is reported on
  ``state/DEV`` and reopened with a back-off (``--backoff`` doubling to ``--backoff-max``). Buttons that were
  down when the port was lost are published as released; after the reopen the driver's ``STATE?`` resync
  brings the differences as events (a button still held comes back as pressed) and re-applies the LEDs. A
  reset of the box mid-session (a HELLO) is handled the same way by the driver.
- ``state/DEV``: ``{t, ok, connected, hello, garbage, reconnects, resets, error}`` at 1 Hz and at once when
  ``ok``/``connected``/``hello``/``reconnects``/``resets`` change (docs/WIRE-EXTENSIONS.md).
- Garbage lines from the box are skipped by the driver and counted (``garbage`` in state and status).

All serial I/O happens on one thread of its own ("arduino-io"): connect, read events, apply LEDs, ping. The
Zenoh LED callback only stores the newest request per LED; the service loop only publishes ``state``; the
status reply reads counters without taking the driver's lock (which an open waits out for up to
``--hello-timeout``). The id of the service defaults to DEV. Teardown turns the LEDs off and closes the port.
"""
from __future__ import annotations

import threading
import time
from dataclasses import dataclass

from common.config import CommonOptions, ConfigError, option
from common.keys import check_id
from common.log import RateLimitedLog
from common.service import Service
from services.devices.arduino.driver import (
    ArduinoButtons, ArduinoCommandError, ArduinoConnectionError, ArduinoError, DriverConfig,
)
from services.devices.arduino.protocol import Hello, ProtocolError, format_led, format_line

STATE_PERIOD_S = 1.0  # state/<dev> republish period (brief: 1 Hz, and on change)
READ_SLICE_S = 0.02  # longest wait for button lines before pending LED requests are looked at (our choice)


@dataclass
class ArduinoOptions(CommonOptions):
    driver: str = option("arduino", "device driver")
    device: str = option("box", "device id: device/<device>/button, device/<device>/led, state/<device> "
                                "(compose.yaml's box)")
    port: str = option("/dev/ttyACM0", "serial port: a device path (a pseudo-terminal works) or a pyserial URL "
                                       "(an Uno's usual path)")
    hello_timeout: float = option(3.0, "s to wait for HELLO after opening the port (an Uno boots in ~1.6 s; "
                                       "DriverConfig)")
    reply_timeout: float = option(0.5, "s to wait for OK/ERR to a command before the port counts as lost "
                                       "(DriverConfig)")
    backoff: float = option(0.2, "s before the first reconnect try; doubles after each failed one (brief)")
    backoff_max: float = option(5.0, "longest s between reconnect tries (brief)")
    keepalive: float = option(2.0, "s between PINGs that check that the box still answers; 0: never (our choice)")
    blink_period: float = option(0.5, "blink period, s, of a blink LED message without a period "
                                      "(ui_buttons' record blink)")

    def validate(self) -> None:
        super().validate()
        check_id(self.device, "device")
        if not self.port:
            raise ConfigError("option 'port': must not be empty")
        for name in ("hello_timeout", "reply_timeout", "backoff", "backoff_max", "blink_period"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"option {name!r}: must be > 0")
        if self.backoff_max < self.backoff:
            raise ConfigError("option 'backoff_max': must be >= backoff")
        if self.keepalive < 0:
            raise ConfigError("option 'keepalive': must be >= 0")


class ArduinoService(Service):
    """The teaching box: buttons to ``device/<dev>/button``, ``device/<dev>/led`` to its lights."""

    name = "device"
    Options = ArduinoOptions
    rate_hz = 10.0  # the loop only publishes state/<dev> (woken at once on a change)

    def __init__(self, options: ArduinoOptions) -> None:
        super().__init__(options)
        self.opts = options
        self.driver = ArduinoButtons(options.port, DriverConfig(hello_timeout_s=options.hello_timeout,
                                                                reply_timeout_s=options.reply_timeout))
        self._warn = RateLimitedLog(self.log)
        self._lock = threading.Lock()  # guards the fields below that two threads touch
        self._pending: dict[str, tuple[str, float | None]] = {}  # LED -> newest (state, period_s) not yet sent
        self._down: set[str] = set()  # buttons last published as pressed
        self._ready = False  # HELLO received and resynced on the current connection
        self._led_names: list[str] | None = None  # the box's LEDs from the last STATE? (None: never connected)
        self._stop_io = threading.Event()
        self._io: threading.Thread | None = None
        self._last_state_key: tuple | None = None
        self._last_state_at = -float("inf")
        # counters (status)
        self.events = 0  # button messages published (releases after a loss included)
        self.led_messages = 0  # device/<dev>/led messages received
        self.leds_applied = 0  # LED requests handed to the driver (sent, or already so)
        self.led_unknown = 0  # requests for an LED the box does not have
        self.led_rejected = 0  # requests the protocol cannot express (blink period out of range, bad name)
        self.led_errors = 0  # requests the box answered with ERR
        self.failed_connects = 0  # open/reopen tries that failed
        self.losses = 0  # times a working connection was lost
        self.pings = 0  # keep-alive PINGs answered
        self.error = ""  # why the last open failed or the connection was lost ("" once connected)
        self.retry_s = 0.0  # the reconnect delay being waited out (0 while connected)
        self._delay = options.backoff  # the next reconnect delay: doubles after each failed try
        self._next_try = 0.0  # monotonic time of the next connect try (the first one: at once)

    def default_id(self) -> str:
        return self.options.device  # type: ignore[attr-defined]

    # -- life cycle -------------------------------------------------------------------------------------------

    def setup(self) -> None:
        dev = self.opts.device
        self.button_pub = self.publisher("device/button", dev)
        self.state_pub = self.publisher("state", dev)
        self.bus.subscribe("device/led", self._on_led, dev)
        self._io = threading.Thread(target=self._io_main, name="arduino-io", daemon=True)
        self._io.start()

    def teardown(self) -> None:
        self._stop_io.set()
        if self._io is not None:
            self._io.join(self.opts.hello_timeout + self.opts.reply_timeout + 1.0)
        try:
            if self.driver.is_open:
                for name in self.driver.led_names:
                    self.driver.set_led(name, "off")
        except (ArduinoError, ValueError) as exc:
            self.log.warning("could not turn the LEDs off: %s", exc)
        finally:
            self.driver.close()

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

    def tick(self, now: float) -> None:
        state = self._state(now)
        key = tuple(state[k] for k in ("ok", "connected", "hello", "reconnects", "resets"))
        mono = time.monotonic()
        if key != self._last_state_key or mono - self._last_state_at >= STATE_PERIOD_S:
            self.state_pub.put(state)
            self._last_state_key, self._last_state_at = key, mono

    def _state(self, now: float) -> dict:
        connected = self.driver.is_open
        ok = connected and self._ready
        hello = self.driver.hello
        stats = self.driver.stats
        return {"t": now, "ok": ok, "connected": connected,
                "hello": format_line(hello) if ok and isinstance(hello, Hello) else "",
                "garbage": stats.garbage, "reconnects": stats.reconnects, "resets": stats.resets,
                "error": "" if ok else self.error}

    def status(self) -> dict:
        with self._lock:
            down = sorted(self._down)
            pending = len(self._pending)
        stats = self.driver.stats
        state = self._state(time.time())
        return {"driver": "arduino", "device": self.opts.device, "port": self.opts.port,
                "ok": state["ok"], "connected": state["connected"], "hello": state["hello"],
                "garbage": stats.garbage, "last_garbage": stats.last_garbage, "pre_hello": stats.pre_hello,
                "duplicates": stats.duplicates, "unexpected": stats.unexpected, "reconnects": stats.reconnects,
                "resets": stats.resets, "losses": self.losses, "failed_connects": self.failed_connects,
                "retry_s": self.retry_s, "error": self.error, "events": self.events, "down": down,
                "led_messages": self.led_messages, "leds_applied": self.leds_applied,
                "led_pending": pending, "led_unknown": self.led_unknown, "led_rejected": self.led_rejected,
                "led_errors": self.led_errors + stats.command_errors, "pings": self.pings}

    def _publish_button(self, name: str, pressed: bool) -> None:
        self.button_pub.put({"t": time.time(), "button": name, "pressed": pressed})
        with self._lock:
            (self._down.add if pressed else self._down.discard)(name)
        self.events += 1

    # -- the I/O thread -------------------------------------------------------------------------------------

    def _io_main(self) -> None:
        while not self._stop_io.is_set():
            try:
                self._io_loop()
            except Exception as exc:  # a bug must not leave the box unserved: count it, close, start over
                self.bus.error("arduino-io", exc)
                self.driver.close()
                if self._ready:
                    self._lost(exc)
                else:
                    self._retry_later()

    def _io_loop(self) -> None:
        last_ok = time.monotonic()  # the last time the box proved it answers (for the keep-alive)
        resets = self.driver.stats.resets
        while not self._stop_io.is_set():
            if not self._ready:
                if self._stop_io.wait(max(0.0, self._next_try - time.monotonic())):
                    return
                if self._connect():
                    last_ok = time.monotonic()
                else:
                    self._retry_later()
                continue
            try:
                if self._apply_pending():
                    last_ok = time.monotonic()
                events = self.driver.read_events(timeout=READ_SLICE_S)
                for ev in events:
                    self._publish_button(ev.name, ev.pressed)
                if events:
                    last_ok = time.monotonic()
                if self.opts.keepalive and time.monotonic() - last_ok >= self.opts.keepalive:
                    self.driver.ping()
                    self.pings += 1
                    last_ok = time.monotonic()
            except ArduinoConnectionError as exc:
                self._lost(exc)
            except ArduinoError as exc:  # a confused reply (PONG missing): not fatal, the next ping tells
                self.bus.error("arduino", exc)
            if self.driver.stats.resets != resets:  # the box reset mid-session (the driver recovered)
                resets = self.driver.stats.resets
                self.log.info("%s reset by itself; LEDs re-applied", self.opts.device)
                self.wake.set()  # publish the state now

    def _connect(self) -> bool:
        """One open (first time) or reopen (after a loss); True when the box said HELLO and was resynced."""
        self._apply_pending()  # requests made while away are remembered by the driver and applied on open
        try:  # reopen() counts a reconnect: only after a connection that worked
            state = self.driver.open() if self._led_names is None else self.driver.reopen()
        except ArduinoError as exc:  # no such port, no HELLO, a wrong device...
            self.failed_connects += 1
            self.error = str(exc)
            self._warn.warning("connect", f"{exc}; retrying in {self._delay:.1f} s")
            self.wake.set()
            return False
        self._led_names = list(state.leds)
        self._ready = True
        self.error = ""
        self._delay = self.opts.backoff
        self.retry_s = 0.0
        self.log.info("%s: %s, buttons %s, LEDs %s", self.opts.port, format_line(state.hello),
                      ",".join(state.buttons), ",".join(state.leds))
        self.wake.set()
        return True

    def _retry_later(self) -> None:
        """Schedule the next connect try: the current delay, then double it (``--backoff`` .. ``--backoff-max``)."""
        self.retry_s = self._delay
        self._next_try = time.monotonic() + self._delay
        self._delay = min(self._delay * 2, self.opts.backoff_max)

    def _lost(self, exc: BaseException) -> None:
        """The port is closed now: say so, and release on the bus every button that was down."""
        self._ready = False
        self.losses += 1
        self.error = str(exc)
        self.log.warning("%s; reconnecting in %.1f s", exc, self._delay)
        self._retry_later()
        self.wake.set()
        with self._lock:
            down = sorted(self._down)
        for name in down:  # their release is unknown: nobody should think they are still held
            self._publish_button(name, False)

    def _apply_pending(self) -> bool:
        """Hand the newest LED requests to the driver; True if the box answered one. Requests that arrive
        before the box's LEDs are known wait; while the port is down the driver remembers them."""
        if self._led_names is None:
            return False
        with self._lock:
            pending, self._pending = self._pending, {}
        answered = False
        lost: ArduinoConnectionError | None = None
        for name, (state, period) in pending.items():
            if name not in self._led_names:
                self.led_unknown += 1
                self._warn.warning(f"led:{name}", f"no LED {name!r} on {self.opts.device} "
                                                  f"(LEDs: {', '.join(self._led_names)}); request dropped")
                continue
            try:
                self.driver.set_led(name, state, period)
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
        if lost is not None and self._ready:
            raise lost  # the port failed under a command: a loss (the other requests are remembered)
        return answered
