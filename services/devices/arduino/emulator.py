"""A Python twin of ``sketch/buttons/buttons.ino`` on a pseudo-terminal, for tests and for running without
the box. The real driver opens ``emulator.port`` exactly as it opens ``/dev/ttyACM0``.

Behaviour, as the sketch:

- ``HELLO buttons proto=1 fw=<fw>`` after every reset, ``boot_s`` after it (a real Uno: ~1.6 s of
  bootloader). During the boot, host bytes are lost, as they are on the board.
- Reset when the port opens: an Uno resets when the host opens the port (DTR). A pty has no DTR, so with
  ``reset_on_open=True`` (the default) the emulator does not hold the pty's slave end open itself and
  watches the master for the hang-up that Linux reports while no process has the slave open: when that
  clears, a host has opened the port, and the emulator resets (then HELLO). pyserial flushes its input when it
  opens a port, so a HELLO sent before the open would be lost; this is what makes the HELLO arrive after it.
  It also sends HELLO at start (to nobody, usually). With ``reset_on_open=False`` (a Leonardo, a Micro, a board with DTR reset off) the emulator keeps the slave
  open, sends HELLO at start only, and :meth:`reset` is the only other way to get one.
- Debounced ``BTN <name> down|up`` (``debounce_s``, 15 ms): :meth:`press` / :meth:`release` move the raw
  "pin"; with ``bounce=N`` the contact chatters N extra times, ``bounce_interval_s`` apart, and the debounce
  must filter it (one BTN line). :meth:`glitch` is a spike shorter than the debounce: no BTN line at all.
  Touch pads are the same inputs with ``pad=True`` (``press("chest", pad=True)``): debounced alike, reported
  as ``TOUCH <name> down|up``; ``STATE?`` lists them between the buttons and the LEDs.
- Host lines answered by :func:`protocol.parse_command`, the Python statement of the sketch's parser: the
  same ``OK``/``ERR``/``PONG``/``STATE?`` lines, the same 64-character limit, blank lines ignored.
- LEDs: state (on/off/blink + period) kept and queryable (:meth:`led`, :meth:`led_lit` computes the blink
  phase like ``updateLeds()``). A reset turns them off.
- ``echo_ok=True``: a firmware that echoes the whole host line in its ``OK`` (``OK LED approve on``; cut to
  the 64-character line limit).
- Faults: :meth:`send_garbage` (raw bytes to the host), :meth:`send_line`, ``boot_noise`` (junk before
  every HELLO), :meth:`reset` (``boot_s=`` a long one: a board that hangs and answers nothing),
  :meth:`vanish` (the USB cable is pulled: the pty closes, the host's port fails, the path disappears) and
  :meth:`reappear` (plugged back: a new pty behind the same :attr:`port` path, powered up = reset).
- For tests: :attr:`settled` (every scheduled contact change debounced and reported), :attr:`host_lines`,
  :attr:`sent_lines`, :attr:`stats`, and :func:`wait_for` (poll a predicate with a deadline).

The open detection relies on Linux pty semantics (POLLHUP on the master while the slave is closed).

:attr:`port` is a stable path (a symlink in a private temporary folder) to the current pty slave, so a
driver can reopen the same path after :meth:`reappear`; :attr:`pty_path` is the ``/dev/pts/N`` behind it.
All of it runs in one daemon thread; :meth:`close` stops it. ``python -m services.devices.arduino.emulator``
runs one until Ctrl-C.
"""
from __future__ import annotations

import argparse
import heapq
import itertools
import os
import select
import shutil
import sys
import tempfile
import threading
import time
import tty
from dataclasses import dataclass
from typing import Callable

from common import timing
from services.devices.arduino.protocol import (
    CMD_LED, CMD_PING, CMD_STATE, DEVICE_KIND, MAX_LINE, PROTO_VERSION, Button, CommandError, ErrCode,
    Hello, Led, LedCommand, Ok, Ping, Pong, StateQuery, Touch, format_line, parse_command,
)

DEFAULT_BUTTONS = ("training", "reset", "approve", "disapprove", "happy", "sad")  # docs/DEVICES.md §4
DEFAULT_LEDS = ("training", "approve", "disapprove")  # docs/DEVICES.md §4
DEFAULT_PADS = ("head", "chest", "l_arm", "r_arm", "l_leg", "r_leg")  # the sketch's PAD_PINS (docs/DEVICES.md §4)


@dataclass(frozen=True)
class EmulatorConfig:
    buttons: tuple[str, ...] = DEFAULT_BUTTONS  # button names in the sketch's table order
    leds: tuple[str, ...] = DEFAULT_LEDS  # LED names in the sketch's table order
    pads: tuple[str, ...] = DEFAULT_PADS  # touch pad names in the sketch's table order (() : a box without pads)
    fw: str = "1.1.0-emu"  # firmware version in HELLO (the sketch's FW_VERSION, marked as emulated)
    debounce_s: float = 0.015  # the sketch's DEBOUNCE_MS
    boot_s: float = 0.05  # reset -> HELLO delay (real Uno ~1.6 s; short for tests, our choice)
    reset_on_open: bool = True  # reset when a host opens the port, like an Uno's DTR reset (see module doc)
    boot_noise: bytes = b""  # bytes sent just before HELLO (a bootloader's junk; our choice: none)
    open_poll_s: float = 0.005  # how often to look for a host opening the port (our choice)
    link: bool = True  # expose a stable symlink as .port (False: .port is the /dev/pts/N path itself)
    echo_ok: bool = False  # OK replies repeat the whole host line (`OK LED approve on`), as some firmwares do

    def __post_init__(self) -> None:
        for what, names in (("buttons", self.buttons), ("leds", self.leds), ("pads", self.pads)):
            for name in names:
                if not name or not all("a" <= c <= "z" or c == "_" for c in name):
                    raise ValueError(f"EmulatorConfig.{what}: name {name!r} is not [a-z_]+")
        for what in ("debounce_s", "boot_s", "open_poll_s"):
            if not getattr(self, what) >= 0:
                raise ValueError(f"EmulatorConfig.{what} must be >= 0, got {getattr(self, what)!r}")


@dataclass
class _Pin:
    raw: bool = False  # current raw level (True = pressed), after the transitions applied so far
    last_raw: bool = False  # the sketch's lastRaw
    last_change: float = 0.0  # the sketch's lastChange (monotonic s)
    stable: bool = False  # the sketch's stable (debounced, reported)
    planned: bool = False  # the level after every scheduled transition (for chaining press/release)


@dataclass
class _LedOut:
    mode: str = "off"  # on|off|blink
    period_ms: int = 0
    start: float = 0.0  # phase origin (monotonic s)


@dataclass
class EmulatorStats:
    hellos: int = 0  # HELLO lines sent
    host_opens: int = 0  # times a host opened the port (reset_on_open only)
    resets: int = 0  # resets (start, open, reset(), reappear)
    lost_bytes: int = 0  # host bytes dropped during a boot


def wait_for(predicate: Callable[[], bool], timeout: float, interval: float = 0.002) -> bool:
    """``common.timing.wait_for`` as a yes/no: True once ``predicate`` holds, False after ``timeout`` seconds."""
    try:
        timing.wait_for(predicate, timeout, interval=interval)
    except TimeoutError:
        return False
    return True


class ArduinoEmulator:
    """The buttons sketch on a pty; see the module docstring. Use as a context manager or call close()."""

    def __init__(self, config: EmulatorConfig | None = None, *, start: bool = True) -> None:
        self.config = config or EmulatorConfig()
        self.stats = EmulatorStats()
        self._lock = threading.RLock()
        # every input, keyed by its line's kind (Button, Touch) and name, in the sketch's polling order
        self._pins: dict[tuple[type, str], _Pin] = {
            **{(Button, name): _Pin() for name in self.config.buttons},
            **{(Touch, name): _Pin() for name in self.config.pads}}
        self._leds = {name: _LedOut() for name in self.config.leds}
        self._schedule: list[tuple[float, int, tuple[type, str], bool]] = []  # (time, seq, input, raw level)
        self._seq = itertools.count()
        self._master: int | None = None
        self._slave: int | None = None
        self._pty_path = ""
        self._host_open = False
        self._boot_at: float | None = None
        self._inbuf = bytearray()
        self._overflow = False
        self._host_lines: list[str] = []
        self._sent_lines: list[str] = []
        self._dir = tempfile.mkdtemp(prefix="arduino-emu-")
        self._link = os.path.join(self._dir, "ttyEMU0")
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_w, False)
        self._stop = False
        self._closed = False
        self._thread: threading.Thread | None = None
        if start:
            self.start()

    # --- life cycle ---------------------------------------------------------------------------------------

    def start(self) -> None:
        """Create the pty, power up (reset: HELLO after ``boot_s``) and start the thread."""
        with self._lock:
            if self._thread is not None:
                return
            self._open_pty()
            self._reset_locked(time.monotonic())
            self._thread = threading.Thread(target=self._run, name="arduino-emulator", daemon=True)
            self._thread.start()

    def close(self) -> None:
        """Stop the thread, close the pty and remove the port path."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            self._stop = True
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with self._lock:
            self._close_pty()
        os.close(self._wake_r)
        os.close(self._wake_w)
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> ArduinoEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def port(self) -> str:
        """The path a driver opens: a stable symlink to the current pty (or the pty itself if link=False)."""
        return self._link if self.config.link else self._pty_path

    @property
    def pty_path(self) -> str:
        """The current ``/dev/pts/N`` (changes on :meth:`reappear`)."""
        return self._pty_path

    @property
    def present(self) -> bool:
        """False between :meth:`vanish` and :meth:`reappear`."""
        return self._master is not None

    @property
    def host_connected(self) -> bool:
        """Whether a host has the port open (only tracked with reset_on_open)."""
        return self._host_open

    @property
    def booting(self) -> bool:
        """True from a reset until its HELLO is sent."""
        return self._boot_at is not None

    # --- the physical side: buttons and touch pads ------------------------------------------------------------

    def press(self, name: str, bounce: int = 0, bounce_interval_s: float = 0.001, *, pad: bool = False) -> None:
        """Push a button (``pad=True``: touch a pad) now; ``bounce`` extra down/up chatters
        ``bounce_interval_s`` apart precede the final down (the debounce makes one ``BTN <name> down`` of them,
        ``debounce_s`` after the last)."""
        self._schedule_level(self._key(name, pad), True, bounce, bounce_interval_s, 0.0)

    def release(self, name: str, bounce: int = 0, bounce_interval_s: float = 0.001, *, pad: bool = False) -> None:
        """Let a button (a pad) go now, with optional bounce like :meth:`press`."""
        self._schedule_level(self._key(name, pad), False, bounce, bounce_interval_s, 0.0)

    def tap(self, name: str, hold_s: float = 0.05, bounce: int = 0, bounce_interval_s: float = 0.001, *,
            pad: bool = False) -> None:
        """Press now and release ``hold_s`` later (scheduled; returns at once)."""
        key = self._key(name, pad)
        self._schedule_level(key, True, bounce, bounce_interval_s, 0.0)
        self._schedule_level(key, False, bounce, bounce_interval_s, hold_s)

    def glitch(self, name: str, width_s: float = 0.004, *, pad: bool = False) -> None:
        """A spike of the raw level lasting ``width_s`` (shorter than the debounce: no BTN/TOUCH line)."""
        key = self._key(name, pad)
        with self._lock:
            pin = self._pins[key]
            now = time.monotonic()
            self._push(now, key, not pin.planned)
            self._push(now + width_s, key, pin.planned)
        self._wake()

    def _schedule_level(self, key: tuple[type, str], level: bool, bounce: int, interval: float,
                        delay: float) -> None:
        if bounce < 0 or interval <= 0:
            raise ValueError(f"bounce must be >= 0 and bounce_interval_s > 0, got {bounce}, {interval}")
        with self._lock:
            pin = self._pins[key]
            t = time.monotonic() + delay
            levels = [level] + [not level, level] * bounce
            for i, lv in enumerate(levels):
                self._push(t + i * interval, key, lv)
            pin.planned = level
        self._wake()

    def _push(self, t: float, key: tuple[type, str], level: bool) -> None:
        heapq.heappush(self._schedule, (t, next(self._seq), key, level))

    def _key(self, name: str, pad: bool) -> tuple[type, str]:
        key = (Touch if pad else Button, name)
        if key not in self._pins:
            what, names = ("pad", self.config.pads) if pad else ("button", self.config.buttons)
            raise ValueError(f"no {what} {name!r} ({what}s: {', '.join(names) or 'none'})")
        return key

    @property
    def settled(self) -> bool:
        """No scheduled contact changes left and no debounce running (every BTN line is sent)."""
        with self._lock:
            return not self._schedule and self._boot_at is None and all(
                p.last_raw == p.stable for p in self._pins.values())

    @property
    def buttons(self) -> dict[str, bool]:
        """The buttons' debounced states, as STATE? would report them."""
        return self._stable(Button)

    @property
    def pads(self) -> dict[str, bool]:
        """The touch pads' debounced states, as STATE? would report them."""
        return self._stable(Touch)

    def _stable(self, kind: type) -> dict[str, bool]:
        with self._lock:
            return {name: pin.stable for (k, name), pin in self._pins.items() if k is kind}

    # --- LEDs ------------------------------------------------------------------------------------------------

    def led(self, name: str) -> Led:
        """An LED's commanded state (``period_s`` for blink)."""
        with self._lock:
            out = self._led_out(name)
            return Led(name, out.mode, out.period_ms / 1000.0 if out.mode == "blink" else None)

    def led_lit(self, name: str, now: float | None = None) -> bool:
        """Whether the LED is lit at ``now`` (monotonic; default: now), as ``updateLeds()`` computes it."""
        with self._lock:
            out = self._led_out(name)
            if out.mode != "blink":
                return out.mode == "on"
            t = time.monotonic() if now is None else now
            elapsed_ms = int((t - out.start) * 1000.0)
            return elapsed_ms % out.period_ms < out.period_ms // 2

    @property
    def leds(self) -> dict[str, Led]:
        """Every LED's commanded state."""
        return {name: self.led(name) for name in self.config.leds}

    def _led_out(self, name: str) -> _LedOut:
        try:
            return self._leds[name]
        except KeyError:
            raise ValueError(f"no LED {name!r} (LEDs: {', '.join(self._leds)})") from None

    # --- what went over the wire -----------------------------------------------------------------------------

    @property
    def host_lines(self) -> list[str]:
        """Every host line received (after a boot), in order, without newlines."""
        with self._lock:
            return list(self._host_lines)

    @property
    def sent_lines(self) -> list[str]:
        """Every line sent to the host (garbage excluded), in order, without newlines."""
        with self._lock:
            return list(self._sent_lines)

    # --- faults ------------------------------------------------------------------------------------------------

    def reset(self, boot_s: float | None = None) -> None:
        """Reset the board: LEDs off, input lost, HELLO after ``boot_s`` (default: the config's; a long one
        is a board that hangs in reset and answers nothing meanwhile)."""
        with self._lock:
            self._reset_locked(time.monotonic(), boot_s)
        self._wake()

    def send_garbage(self, data: bytes) -> None:
        """Write raw bytes to the host (line noise, a wrong sketch, half lines...)."""
        with self._lock:
            self._write(bytes(data))

    def send_line(self, text: str) -> None:
        """Write one line as the device would (e.g. a forged BTN line)."""
        with self._lock:
            self._send(text)

    def vanish(self) -> None:
        """The USB cable is pulled: the pty closes (the host's port fails) and :attr:`port` disappears."""
        with self._lock:
            self._close_pty()
        self._wake()

    def reappear(self) -> None:
        """The cable is plugged back: a new pty behind :attr:`port`, and the board powers up (reset)."""
        with self._lock:
            if self._master is not None:
                return
            self._open_pty()
            self._reset_locked(time.monotonic())
        self._wake()

    # --- internals: pty -----------------------------------------------------------------------------------------

    def _open_pty(self) -> None:
        master, slave = os.openpty()
        tty.setraw(slave)  # no echo, no line editing before the host configures the port
        os.set_blocking(master, False)
        self._master = master
        self._pty_path = os.ttyname(slave)
        self._host_open = False
        if self.config.reset_on_open:
            os.close(slave)  # so the master reports hang-up until a host opens the slave
            self._slave = None
        else:
            self._slave = slave
        if self.config.link:
            tmp = self._link + ".new"
            if os.path.lexists(tmp):
                os.unlink(tmp)
            os.symlink(self._pty_path, tmp)
            os.replace(tmp, self._link)

    def _close_pty(self) -> None:
        if self.config.link and os.path.lexists(self._link):
            os.unlink(self._link)
        for fd in (self._master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self._master = self._slave = None
        self._host_open = False
        self._inbuf.clear()
        self._overflow = False

    def _wake(self) -> None:
        try:
            os.write(self._wake_w, b"x")
        except (BlockingIOError, OSError):
            pass  # already awake (pipe full) or closing

    def _write(self, data: bytes) -> None:
        if self._master is None or not data:
            return
        try:
            os.write(self._master, data)
        except (BlockingIOError, OSError):
            pass  # host not reading (buffer full) or gone: the bytes are lost, as on a UART

    def _send(self, text: str) -> None:
        self._sent_lines.append(text)
        self._write(text.encode("ascii") + b"\n")

    # --- internals: the sketch ------------------------------------------------------------------------------------

    def _reset_locked(self, now: float, boot_s: float | None = None) -> None:
        self.stats.resets += 1
        self._boot_at = now + (self.config.boot_s if boot_s is None else boot_s)
        self._inbuf.clear()
        self._overflow = False
        for out in self._leds.values():
            out.mode, out.period_ms, out.start = "off", 0, now

    def _boot_done(self, now: float) -> None:
        # setup(): inputs start as they are (a held button is "down" in STATE?, no BTN line for it)
        self._boot_at = None
        for pin in self._pins.values():
            pin.stable = pin.last_raw = pin.raw
            pin.last_change = now
        self.stats.hellos += 1
        self._write(self.config.boot_noise)
        self._send(format_line(Hello(DEVICE_KIND, PROTO_VERSION, self.config.fw)))

    def _step(self, now: float) -> None:
        while self._schedule and self._schedule[0][0] <= now:
            t, _, key, level = heapq.heappop(self._schedule)
            pin = self._pins[key]
            pin.raw = level
            if self._boot_at is None and level != pin.last_raw:  # pollButtons(): the raw reading changed
                pin.last_raw = level
                pin.last_change = t
        if self._boot_at is not None:
            if now < self._boot_at:
                return
            self._boot_done(now)
        for (kind, name), pin in self._pins.items():  # pollInputs(): the buttons, then the pads
            if pin.last_raw != pin.stable and now - pin.last_change >= self.config.debounce_s:
                pin.stable = pin.last_raw
                self._send(format_line(kind(name, pin.stable)))

    def _feed(self, data: bytes) -> None:
        if self._boot_at is not None:  # the bootloader eats them
            self.stats.lost_bytes += len(data)
            return
        for b in data:  # pollSerial()
            if b == 0x0D:
                continue
            if b == 0x0A:
                if self._overflow:
                    self._send(CommandError(ErrCode.LINE_TOO_LONG, "line too long").line())
                else:
                    self._handle(self._inbuf.decode("latin-1").split("\0", 1)[0])
                self._inbuf.clear()
                self._overflow = False
            elif len(self._inbuf) < MAX_LINE:
                self._inbuf.append(b)
            else:
                self._overflow = True

    def _handle(self, line: str) -> None:
        try:
            command = parse_command(line, self.config.leds)
        except CommandError as exc:
            self._host_lines.append(line)
            self._send(exc.line())
            return
        if command is None:
            return  # blank line: no reply
        self._host_lines.append(line)
        if isinstance(command, Ping):
            self._send(format_line(Pong()))
            self._ok(CMD_PING, line)
        elif isinstance(command, StateQuery):
            for (kind, name), pin in self._pins.items():  # the buttons, then the pads
                self._send(format_line(kind(name, pin.stable)))
            for name in self._leds:
                self._send(format_line(self.led(name)))
            self._ok(CMD_STATE, line)
        elif isinstance(command, LedCommand):
            out = self._leds[command.name]
            period = command.period_ms or 0
            if not (command.state == "blink" and out.mode == "blink" and out.period_ms == period):
                out.mode, out.period_ms, out.start = command.state, period, time.monotonic()
            self._ok(CMD_LED, line)

    def _ok(self, cmd: str, line: str) -> None:
        if self.config.echo_ok:
            self._send(f"OK {' '.join(line.split())}"[:MAX_LINE].rstrip())
        else:
            self._send(format_line(Ok(cmd)))

    def _next_timeout(self, now: float) -> float:
        deadlines = [now + 0.2]
        if self._schedule:
            deadlines.append(self._schedule[0][0])
        if self._boot_at is not None:
            deadlines.append(self._boot_at)
        else:
            for pin in self._pins.values():
                if pin.last_raw != pin.stable:
                    deadlines.append(pin.last_change + self.config.debounce_s)
        if self._master is not None and self.config.reset_on_open and not self._host_open:
            deadlines.append(now + self.config.open_poll_s)
        return max(0.0, min(deadlines) - now)

    def _check_host(self) -> None:
        """reset_on_open: a master that stops reporting hang-up has a host on the slave: reset."""
        if self._master is None or not self.config.reset_on_open or self._host_open:
            return
        poller = select.poll()
        poller.register(self._master, select.POLLIN)
        hung_up = any(ev & select.POLLHUP for _, ev in poller.poll(0))
        if not hung_up:
            self._host_open = True
            self.stats.host_opens += 1
            self._reset_locked(time.monotonic())

    def _run(self) -> None:
        while True:
            with self._lock:
                if self._stop:
                    return
                now = time.monotonic()
                self._check_host()
                self._step(now)
                timeout = self._next_timeout(time.monotonic())
                master = self._master
                watch = master is not None and (self._host_open or not self.config.reset_on_open)
            fds = [self._wake_r] + ([master] if watch and master is not None else [])
            try:
                readable, _, _ = select.select(fds, [], [], timeout)
            except (OSError, ValueError):
                continue  # the pty was closed under us (vanish): go round again
            if self._wake_r in readable:
                try:
                    os.read(self._wake_r, 4096)
                except OSError:
                    pass
            if master is not None and master in readable:
                with self._lock:
                    if self._master != master:
                        continue
                    try:
                        data = os.read(master, 4096)
                    except BlockingIOError:
                        continue
                    except OSError:
                        data = b""
                    if not data:  # EIO: the host closed the port
                        if self.config.reset_on_open:
                            self._host_open = False
                        continue
                    self._feed(data)


def _main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m services.devices.arduino.emulator",
        description="Emulate the Arduino buttons box on a pseudo-terminal until Ctrl-C. Type "
                    "'p NAME' / 'r NAME' / 't NAME' (press, release, tap a button), 'pp NAME' / 'pr NAME' / "
                    "'pt NAME' (the same for a touch pad), 'g TEXT' (garbage line), "
                    "'reset', 'vanish', 'reappear' or 'state' on stdin.")
    parser.add_argument("--boot-s", type=float, default=1.6, help="reset -> HELLO delay (default 1.6, an Uno)")
    parser.add_argument("--fw", default=EmulatorConfig.fw, help="firmware version in HELLO")
    parser.add_argument("--no-reset-on-open", action="store_true",
                        help="do not reset when a host opens the port (HELLO at start only: a Leonardo, a Micro)")
    parser.add_argument("--echo-ok", action="store_true",
                        help="OK replies echo the whole host line (OK LED approve on)")
    args = parser.parse_args(argv)
    config = EmulatorConfig(boot_s=args.boot_s, fw=args.fw, reset_on_open=not args.no_reset_on_open,
                            echo_ok=args.echo_ok)
    with ArduinoEmulator(config) as emu:
        print(f"arduino buttons emulator on {emu.port} (-> {emu.pty_path})", flush=True)
        try:
            for raw in sys.stdin:
                words = raw.split()
                if not words:
                    continue
                try:
                    _console(emu, words)
                except ValueError as exc:
                    print(f"error: {exc}", flush=True)
            threading.Event().wait()  # stdin closed: keep running until Ctrl-C
        except KeyboardInterrupt:
            pass
    return 0


def _console(emu: ArduinoEmulator, words: list[str]) -> None:
    cmd, args = words[0], words[1:]
    actions: dict[str, Callable[..., None]] = {"p": emu.press, "r": emu.release, "t": emu.tap}
    if cmd in actions and len(args) == 1:
        actions[cmd](args[0])
    elif cmd[:1] == "p" and cmd[1:] in actions and len(args) == 1:
        actions[cmd[1:]](args[0], pad=True)
    elif cmd == "g":
        emu.send_garbage(" ".join(args).encode("latin-1", "replace") + b"\n")
    elif cmd in ("reset", "vanish", "reappear") and not args:
        getattr(emu, cmd)()
        print(f"{cmd}: port {emu.port} (-> {emu.pty_path or 'gone'})", flush=True)
    elif cmd == "state":
        print({"buttons": emu.buttons, "pads": emu.pads, "leds": {n: (l.state, l.period_s) for n, l in emu.leds.items()},
               "host_connected": emu.host_connected}, flush=True)
    else:
        raise ValueError(f"unknown console command {' '.join(words)!r}")


if __name__ == "__main__":
    sys.exit(_main())
