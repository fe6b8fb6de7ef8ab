"""Driver for the Arduino buttons box (no Zenoh): buttons and touch pads in, LEDs out, over the line protocol
of :mod:`.protocol`.

Typical use (one thread, or several: every call takes one lock around the port)::

    drv = ArduinoButtons("/dev/ttyACM0")      # or a pyserial URL, or an open serial object
    state = drv.open()                        # waits for HELLO (else asks PING), then STATE?; raises ArduinoTimeoutError
    drv.set_led("training", "blink", 0.5)
    while True:
        try:
            for ev in drv.read_events(timeout=0.05):   # [protocol.Button(name, pressed) | protocol.Touch(...), ...]
                ...
        except ArduinoConnectionError:
            ...                                # the port is closed; call drv.reopen() (with a back-off)

Guarantees:

- A board that does not reset when the port opens (a Leonardo, a Micro, DTR reset off) sends no HELLO: after
  ``hello_timeout_s`` the driver asks ``PING`` and carries on when the board answers
  (:attr:`ArduinoButtons.answered_without_reset`; ``hello`` is None then).
- ``OK <cmd> ...``: the command word decides; replies with more after it (a firmware that echoes the whole
  line) are counted in ``stats.ok_extra``.
- Lines before the first HELLO are ignored (an Uno prints bootloader junk; a port can hold stale bytes).
- Garbage lines (unparsable, over 64 characters, non-ASCII) are counted in ``stats.garbage`` and skipped;
  they never raise. Duplicate BTN or TOUCH lines (a state the driver already knows: a ``down`` for a pad
  already down) are absorbed and counted in ``stats.duplicates``.
- Events are changes of the known state, buttons (:class:`Button`) and touch pads (:class:`Touch`) alike: BTN
  and TOUCH lines, and the differences that a ``STATE?`` resync finds (so after a reconnect a button or pad
  held down comes out as one ``pressed=True`` event).
- The LED states asked for with :meth:`set_led` are remembered and re-applied after every reset of the
  device (HELLO in the middle of a session) and every reopen; a redundant ``set_led`` sends nothing.
- A port that fails (unplugged: read/write errors) or a device that stops answering closes the port and
  raises :class:`ArduinoConnectionError` (:class:`ArduinoTimeoutError` for the latter); button and pad states
  become unknown (all up), queued events are dropped, and ``held_when_closed`` / ``pads_held_when_closed``
  list the buttons / pads that were down (a service publishes their release, or tells the state machine
  ``lost()``). :meth:`reopen` opens the same port again, waits for HELLO
  and resyncs.
"""
from __future__ import annotations

import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, NoReturn

import serial

from services.devices.arduino.protocol import (
    CMD_LED, CMD_PING, CMD_STATE, DEVICE_KIND, MAX_LINE, PROTO_VERSION, Button, DeviceLine, Edge, Err, Hello,
    Led, Ok, Pong, ProtocolError, Touch, format_led, format_ping, format_state_query, parse_line, period_to_ms,
)


class ArduinoError(Exception):
    """Something went wrong with the buttons box."""


class ArduinoConnectionError(ArduinoError):
    """The port could not be opened, failed, or the device stopped answering; the port is closed now."""


class ArduinoTimeoutError(ArduinoConnectionError, TimeoutError):
    """No HELLO after opening, or no reply to a command, in time."""


class ArduinoCommandError(ArduinoError):
    """The device answered ``ERR <code> <text>`` to ``command``."""

    def __init__(self, command: str, code: int, text: str) -> None:
        super().__init__(f"device rejected {command!r}: ERR {code} {text}")
        self.command = command
        self.code = code
        self.text = text


@dataclass(frozen=True)
class DriverConfig:
    baudrate: int = 115200  # 115200 8N1 (docs/DEVICES.md §4)
    hello_timeout_s: float = 3.0  # open -> HELLO: an Uno's bootloader takes ~1.6 s after the DTR reset (our margin)
    reply_timeout_s: float = 0.5  # command -> OK/ERR; the sketch answers in ms (our choice)
    poll_s: float = 0.02  # serial read timeout, the granularity of waits (our choice)
    reopen_pause_s: float = 0.05  # pause between closing and reopening a port (lets the device see the close; our choice)
    exclusive: bool = True  # lock the port against a second process opening it (pyserial, POSIX; our choice)
    max_buffer: int = 1024  # bytes without a newline before they are dropped as garbage (our choice)

    def __post_init__(self) -> None:
        for name in ("hello_timeout_s", "reply_timeout_s", "poll_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DriverConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if self.reopen_pause_s < 0:
            raise ValueError(f"DriverConfig.reopen_pause_s must be >= 0, got {self.reopen_pause_s!r}")
        if self.max_buffer <= MAX_LINE:
            raise ValueError(f"DriverConfig.max_buffer must exceed {MAX_LINE}, got {self.max_buffer!r}")


@dataclass
class DriverStats:
    garbage: int = 0  # device lines that did not parse (skipped)
    pre_hello: int = 0  # lines ignored while waiting for HELLO
    unexpected: int = 0  # valid lines out of place (a PONG or OK nobody waited for)
    duplicates: int = 0  # BTN or TOUCH lines that repeated the known state (a down for a pad already down)
    resets: int = 0  # HELLOs in the middle of a session (the device reset by itself)
    reconnects: int = 0  # successful reopen() calls
    no_reset_opens: int = 0  # opens where no HELLO came and the board answered PING (it did not reset)
    ok_extra: int = 0  # OK replies with more after the command word (a firmware echoing the host line)
    command_errors: int = 0  # ERR replies met while re-applying LED states (skipped)
    last_garbage: str = ""  # the last garbage line (repr, truncated) and why, for diagnostics


@dataclass(frozen=True)
class DeviceState:
    """What ``STATE?`` reported (button -> pressed, LED name -> Led, pad -> touched), after LED states were
    re-applied."""

    hello: Hello | None  # None: the board answered without resetting (no HELLO on this connection)
    buttons: dict[str, bool]
    leds: dict[str, Led]
    pads: dict[str, bool] = field(default_factory=dict)  # empty: a box without touch pads


class ArduinoButtons:
    """The buttons box on ``port``: a device path, a pyserial URL, or a serial object (already open or not;
    its read timeout is set to ``poll_s``). Call :meth:`open` (or use ``with``) before anything else."""

    def __init__(self, port: str | Any, config: DriverConfig | None = None) -> None:
        self.config = config or DriverConfig()
        self.stats = DriverStats()
        self._lock = threading.RLock()
        self._url: str | None = port if isinstance(port, str) else None
        self._ser: Any = None if isinstance(port, str) else port
        self._name = self._url if self._url is not None else str(getattr(port, "port", None) or repr(port))
        self._connected = False
        self._buf = bytearray()
        self._hello: Hello | None = None
        self._buttons: dict[str, bool] = {}  # known debounced states
        self._button_names: list[str] = []  # from the last STATE?
        self._pads: dict[str, bool] = {}  # known debounced touch pad states
        self._pad_names: list[str] = []  # from the last STATE?
        self._device_leds: dict[str, Led] = {}  # what the device shows, as far as we know
        self._wanted: dict[str, tuple[str, int | None]] = {}  # set_led() calls: name -> (state, period_ms)
        self._events: deque[Edge] = deque()
        self._reset_seen = False
        self._recovering = False
        self._listing = False  # inside a STATE? reply
        self._discarding = False  # dropping the rest of an overlong line
        self.held_when_closed: list[str] = []  # buttons that were down when the port last closed or was lost
        self.pads_held_when_closed: list[str] = []  # the same for touch pads
        self.answered_without_reset = False  # the last open got no HELLO and the board answered PING instead

    # --- life cycle ----------------------------------------------------------------------------------------

    def open(self) -> DeviceState:
        """Open the port (if needed), wait for HELLO (or, after the HELLO timeout, for an answer to PING), resync
        and re-apply remembered LED states."""
        with self._lock:
            if self._connected:
                return self._snapshot()
            self._open_port()
            self._connected = True
            try:
                self._greet()
                return self._recover()
            except BaseException:
                self._close_port()  # idempotent: a lost port is closed already
                raise

    def reopen(self) -> DeviceState:
        """Close (if open) and open the same port again: after an unplug, or to recover from an error."""
        with self._lock:
            self._close_port()
            if self.config.reopen_pause_s:
                time.sleep(self.config.reopen_pause_s)
            state = self.open()
            self.stats.reconnects += 1
            return state

    def close(self) -> None:
        """Close the port (idempotent). Remembered LED states are kept for a later open()."""
        with self._lock:
            self._close_port()

    def __enter__(self) -> ArduinoButtons:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._connected

    @property
    def port(self) -> str:
        """The port's name, for messages."""
        return self._name

    @property
    def hello(self) -> Hello | None:
        """The last HELLO (None before the first)."""
        return self._hello

    @property
    def buttons(self) -> dict[str, bool]:
        """Known button states (empty while closed: unknown)."""
        with self._lock:
            return dict(self._buttons)

    @property
    def button_names(self) -> list[str]:
        """The device's buttons, from the last STATE?."""
        return list(self._button_names)

    @property
    def pads(self) -> dict[str, bool]:
        """Known touch pad states (empty while closed: unknown)."""
        with self._lock:
            return dict(self._pads)

    @property
    def pad_names(self) -> list[str]:
        """The device's touch pads, from the last STATE? (empty: a box without pads)."""
        return list(self._pad_names)

    @property
    def led_names(self) -> list[str]:
        """The device's LEDs, from the last STATE?."""
        return list(self._device_leds)

    @property
    def leds(self) -> dict[str, Led]:
        """What the LEDs show, as far as the driver knows (the last STATE? plus acknowledged LED commands)."""
        with self._lock:
            return dict(self._device_leds)

    # --- commands ------------------------------------------------------------------------------------------

    def set_led(self, name: str, state: str, period_s: float | None = None) -> None:
        """``LED <name> on|off|blink <ms>``: ``period_s`` (a whole on+off cycle) is required for blink and
        ignored otherwise. Bad arguments raise :class:`protocol.ProtocolError` (a ValueError) before anything is
        sent; a device ``ERR`` raises :class:`ArduinoCommandError`. The state is remembered even when the port
        is closed (then :class:`ArduinoConnectionError`) and applied on the next open."""
        line = format_led(name, state, period_s)  # validates
        period_ms = period_to_ms(period_s) if state == "blink" else None
        with self._lock:
            self._wanted[name] = (state, period_ms)
            self._require_open()
            self._apply_led(name, state, period_ms, line)
            self._maybe_recover()

    def resync(self) -> DeviceState:
        """``STATE?``: refresh every button, pad and LED state; changed ones become events for read_events()."""
        with self._lock:
            self._require_open()
            state = self._resync()
            if self._reset_seen:  # the device reset meanwhile: re-apply the LEDs, report the state after it
                return self._recover()
            return state

    def ping(self) -> float:
        """``PING``; returns the round-trip time in seconds."""
        with self._lock:
            self._require_open()
            rtt = self._ping()
            self._maybe_recover()
            return rtt

    def read_events(self, timeout: float) -> list[Edge]:
        """Button and touch pad events (changes, in the box's order), waiting up to ``timeout`` s for the
        first; more that arrived together come in the same list. ``[]`` when nothing happened."""
        deadline = time.monotonic() + max(0.0, timeout)
        while True:
            with self._lock:  # released between polls so other threads can send LED commands
                self._require_open()
                while (raw := self._next_line()) is not None:
                    self._dispatch(raw)
                self._maybe_recover()
                if self._events:
                    events = list(self._events)
                    self._events.clear()
                    return events
                if time.monotonic() >= deadline:
                    return []
                self._fill(block=True)

    # --- internals: port -------------------------------------------------------------------------------------

    def _open_port(self) -> None:
        try:
            if self._url is not None:
                ser = serial.serial_for_url(self._url, baudrate=self.config.baudrate, timeout=self.config.poll_s,
                                            exclusive=self.config.exclusive, do_not_open=True)
                ser.open()
                self._ser = ser
            else:
                if self._ser.timeout != self.config.poll_s:
                    self._ser.timeout = self.config.poll_s
                if not self._ser.is_open:
                    self._ser.open()
        except (serial.SerialException, OSError, ValueError) as exc:
            if self._url is not None:
                self._ser = None
            raise ArduinoConnectionError(f"cannot open {self._name}: {exc}") from exc
        self._buf.clear()

    def _close_port(self) -> None:
        if self._connected:
            self.held_when_closed = [name for name, pressed in self._buttons.items() if pressed]
            self.pads_held_when_closed = [name for name, pressed in self._pads.items() if pressed]
        self._connected = False
        self._buttons.clear()
        self._pads.clear()
        self._device_leds.clear()
        self._events.clear()
        self._buf.clear()
        self._discarding = False
        self._reset_seen = False
        if self._ser is not None:
            try:
                self._ser.close()
            except Exception:  # closing a dead port may fail in many ways; it is closed either way
                pass
            if self._url is not None:
                self._ser = None

    def _require_open(self) -> None:
        if not self._connected:
            raise ArduinoConnectionError(f"{self._name} is not open (call open() or reopen())")

    def _lost(self, exc: BaseException, kind: type[ArduinoConnectionError] = ArduinoConnectionError,
              what: str = "") -> NoReturn:
        self._close_port()
        raise kind(f"lost {self._name}: {what or exc}") from exc

    def _fill(self, block: bool) -> None:
        try:
            waiting = self._ser.in_waiting
            if waiting:
                data = self._ser.read(waiting)
            elif block:
                data = self._ser.read(1)  # waits up to poll_s
            else:
                return
        except (serial.SerialException, OSError) as exc:
            self._lost(exc)
            return
        if data and self._discarding:
            end = data.find(b"\n")
            if end < 0:
                return
            data, self._discarding = data[end + 1:], False
        if data:
            self._buf += data

    def _next_line(self) -> bytes | None:
        """A complete line from the buffer (after a non-blocking read), or None."""
        if b"\n" not in self._buf:
            self._fill(block=False)
        i = self._buf.find(b"\n")
        if i < 0:
            if len(self._buf) > self.config.max_buffer:
                self._garbage(bytes(self._buf[:40]), f"over {self.config.max_buffer} bytes without a newline")
                self._buf.clear()
                self._discarding = True  # up to the next newline: the same garbage line
            return None
        line = bytes(self._buf[:i])
        del self._buf[:i + 1]
        return line

    def _read_line(self, deadline: float) -> bytes | None:
        """The next line, waiting until ``deadline`` (monotonic); None at the deadline."""
        while True:
            line = self._next_line()
            if line is not None:
                return line
            if time.monotonic() >= deadline:
                return None
            self._fill(block=True)

    def _write(self, line: str) -> None:
        try:
            self._ser.write(line.encode("ascii") + b"\n")
            self._ser.flush()
        except (serial.SerialException, OSError) as exc:
            self._lost(exc)

    # --- internals: lines ----------------------------------------------------------------------------------------

    def _garbage(self, raw: bytes, why: str) -> None:
        self.stats.garbage += 1
        self.stats.last_garbage = f"{raw[:40]!r}: {why}"

    def _greet(self) -> None:
        """The board's HELLO after the reset that opening the port causes; a board that does not reset then
        says nothing, so after the HELLO timeout it is asked (``PING``) and counts when it answers."""
        ignored = self._wait_hello()
        self.answered_without_reset = False
        if ignored is None:
            return
        self._write("")  # a blank line ends any half line the board holds from before; it gets no reply
        try:
            self._ping()
        except ArduinoTimeoutError as exc:
            raise ArduinoTimeoutError(
                f"no HELLO from {self._name} within {self.config.hello_timeout_s} s ({ignored} other lines) and "
                f"no answer to PING (is the buttons sketch flashed, and the port at {self.config.baudrate} "
                f"baud?)") from exc
        if self._hello is None:  # else a late HELLO came meanwhile: it did reset
            self.answered_without_reset = True
            self.stats.no_reset_opens += 1

    def _ping(self) -> float:
        """``PING`` -> ``PONG``, ``OK PING``: the round trip in seconds."""
        t0 = time.monotonic()
        seen = self._command(format_ping(), CMD_PING)
        if not any(isinstance(m, Pong) for m in seen):
            raise ArduinoError(f"{self._name}: OK PING without PONG")
        return time.monotonic() - t0

    def _wait_hello(self) -> int | None:
        """Wait up to the HELLO timeout: None once a HELLO came, else the number of other lines seen."""
        deadline = time.monotonic() + self.config.hello_timeout_s
        self._hello = None
        ignored = 0
        while True:
            raw = self._read_line(deadline)
            if raw is None:
                return ignored
            start = raw.rfind(b"HELLO ")  # bootloader junk may precede HELLO on the same line
            try:
                message = parse_line(raw[start:] if start > 0 else raw)
            except ProtocolError:
                message = None
            if isinstance(message, Hello):
                break
            ignored += 1
            self.stats.pre_hello += 1
        if message.device != DEVICE_KIND or message.proto != PROTO_VERSION:
            self._close_port()
            raise ArduinoError(f"{self._name} says {raw.decode('ascii', 'replace')!r}: expected a {DEVICE_KIND!r} device "
                               f"speaking proto={PROTO_VERSION}")
        self._hello = message
        self._reset_seen = False
        return None

    def _dispatch(self, raw: bytes) -> DeviceLine | None:
        """Apply one line to the known state; returns the message (None for garbage)."""
        try:
            message = parse_line(raw)
        except ProtocolError as exc:
            self._garbage(raw, str(exc))
            return None
        if isinstance(message, (Button, Touch)):
            states = self._buttons if isinstance(message, Button) else self._pads
            if states.get(message.name, False) == message.pressed:
                states[message.name] = message.pressed
                if not self._listing:
                    self.stats.duplicates += 1
            else:
                states[message.name] = message.pressed
                self._events.append(message)
        elif isinstance(message, Led):
            self._device_leds[message.name] = message
        elif isinstance(message, Ok) and message.rest:
            self.stats.ok_extra += 1
        elif isinstance(message, Hello):
            self.stats.resets += 1
            self._hello = message
            self._reset_seen = True
            self._device_leds = {name: Led(name, "off") for name in self._device_leds}  # a reset turns them off
        return message

    def _command(self, line: str, word: str) -> list[DeviceLine]:
        """Send ``line``, wait for ``OK <word>`` (returns the lines seen meanwhile) or ``ERR`` (raises). A HELLO
        meanwhile means the device reset and lost the line: it is sent once more."""
        self._write(line)
        deadline = time.monotonic() + self.config.reply_timeout_s
        seen: list[DeviceLine] = []
        resent = False
        while True:
            raw = self._read_line(deadline)
            if raw is None:
                self._lost(TimeoutError(line), ArduinoTimeoutError,
                           f"no reply to {line!r} within {self.config.reply_timeout_s} s")
            message = self._dispatch(raw)
            if message is None:
                continue
            if isinstance(message, Hello) and not resent:
                resent = True
                seen.clear()
                self._write(line)
                deadline = time.monotonic() + self.config.reply_timeout_s
                continue
            if isinstance(message, Ok):
                if message.cmd == word:
                    return seen
                self.stats.unexpected += 1
                continue
            if isinstance(message, Err):
                raise ArduinoCommandError(line, message.code, message.text)
            if isinstance(message, Pong) and word != CMD_PING:
                self.stats.unexpected += 1
            seen.append(message)

    def _resync(self) -> DeviceState:
        self._listing = True
        try:
            seen = self._command(format_state_query(), CMD_STATE)
        finally:
            self._listing = False
        buttons = {m.name: m.pressed for m in seen if isinstance(m, Button)}
        self._button_names = list(buttons)
        pads = {m.name: m.pressed for m in seen if isinstance(m, Touch)}
        self._pad_names = list(pads)
        leds = {m.name: m for m in seen if isinstance(m, Led)}
        self._device_leds = dict(leds)
        return DeviceState(self._hello, dict(buttons), dict(leds), dict(pads))  # type: ignore[arg-type]

    def _apply_led(self, name: str, state: str, period_ms: int | None, line: str) -> None:
        current = self._device_leds.get(name)
        if current is not None and current.state == state and (
                state != "blink" or period_to_ms(current.period_s) == period_ms):
            return  # already so
        self._command(line, CMD_LED)
        self._device_leds[name] = Led(name, state, period_ms / 1000.0 if period_ms is not None else None)

    def _recover(self) -> DeviceState:
        """After a HELLO: learn the state (STATE?), then re-apply the LED states asked for."""
        self._recovering = True
        try:
            for _ in range(3):  # a reset during the recovery starts it again
                self._reset_seen = False
                self._resync()
                for name, (state, period_ms) in self._wanted.items():
                    if name not in self._device_leds:
                        continue  # an LED this device does not have
                    line = format_led(name, state, period_ms / 1000.0 if period_ms is not None else None)
                    try:
                        self._apply_led(name, state, period_ms, line)
                    except ArduinoCommandError:
                        self.stats.command_errors += 1
                if not self._reset_seen:
                    break
            return self._snapshot()
        finally:
            self._recovering = False

    def _maybe_recover(self) -> None:
        if self._reset_seen and not self._recovering:
            self._recover()

    def _snapshot(self) -> DeviceState:
        return DeviceState(self._hello, {n: self._buttons.get(n, False) for n in self._button_names},  # type: ignore[arg-type]
                           dict(self._device_leds), {n: self._pads.get(n, False) for n in self._pad_names})
