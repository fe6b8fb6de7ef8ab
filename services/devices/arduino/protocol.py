"""The Arduino buttons line protocol (docs/DEVICES.md §4): a pure codec, no I/O.

Device -> host lines parse into typed messages with :func:`parse_line`; host -> device commands are built
with :func:`format_led`, :func:`format_state_query`, :func:`format_ping`. The device side (what the sketch
does with a host line, error codes included) is :func:`parse_command`, used by the emulator so that it
answers exactly like ``sketch/buttons/buttons.ino``.

Wire format (ASCII, one line per message, ``\\n``-terminated, at most 64 characters, names ``[a-z_]+``)::

    device -> host                         host -> device
    HELLO buttons proto=1 fw=<version>     LED <name> on|off|blink <period_ms>
    BTN <name> down|up                     STATE?
    TOUCH <name> down|up                   PING
    LED <name> on|off|blink <period_ms>
    OK <cmd> [...]    (LED, STATE?, PING)
    ERR <code> <text>
    PONG

Every non-blank host line gets exactly one ``OK <cmd>`` or ``ERR <code> <text>`` (``PING`` gets ``PONG`` and
then ``OK PING``; ``STATE?`` gets one ``BTN`` line per button, one ``TOUCH`` line per touch pad, one ``LED``
line per LED, then ``OK STATE?``). ``TOUCH`` lines are an addition to proto 1 (firmware 1.1): a box without
pads sends none, and an older host counts them as garbage. The command word after ``OK`` decides: a firmware that echoes the whole line
(``OK LED approve on``) is understood, the rest kept in :attr:`Ok.rest`. A blank host line is ignored without a reply. Blink periods are a full on+off cycle; they are
milliseconds on the wire and seconds (SI) in the typed messages: this module is the only place that converts.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass
from enum import IntEnum
from typing import Collection, Union

from common.messages import LED_STATES

PROTO_VERSION = 1  # the protocol version this codec speaks (HELLO ... proto=1)
DEVICE_KIND = "buttons"  # the device word of the HELLO line
MAX_LINE = 64  # longest line in characters, without the newline (docs/DEVICES.md §4)
MIN_PERIOD_MS = 10  # shortest blink period the sketch accepts (our choice)
MAX_PERIOD_MS = 60000  # longest blink period the sketch accepts (our choice)

CMD_LED = "LED"
CMD_STATE = "STATE?"
CMD_PING = "PING"

_NAME = re.compile(r"[a-z_]+")
_FW = re.compile(r"[0-9A-Za-z._+-]+")
_DIGITS = re.compile(r"[0-9]{1,5}")
_CMD_WORD = re.compile(r"[A-Z?]+")
_KEYVAL = re.compile(r"([a-z_]+)=(\S+)")

LED_USAGE = "usage LED <name> on|off|blink <ms>"


class ErrCode(IntEnum):
    """The codes of ``ERR <code> <text>`` lines, as the sketch sends them."""

    UNKNOWN_COMMAND = 1  # ERR 1 unknown command
    BAD_ARGUMENT = 2  # ERR 2 usage ... | bad period | unexpected argument
    UNKNOWN_NAME = 3  # ERR 3 unknown led
    LINE_TOO_LONG = 4  # ERR 4 line too long


class ProtocolError(ValueError):
    """A line or command that breaks the protocol; the message names the field or character at fault."""


class CommandError(ProtocolError):
    """A host line the device rejects: ``code`` and ``text`` are what it answers (``ERR <code> <text>``)."""

    def __init__(self, code: ErrCode, text: str) -> None:
        super().__init__(f"ERR {int(code)} {text}")
        self.code = code
        self.text = text

    def line(self) -> str:
        """The device's reply line."""
        return f"ERR {int(self.code)} {self.text}"


# --- device -> host messages ---------------------------------------------------------------------------------


@dataclass(frozen=True)
class Hello:
    """``HELLO <device> proto=<n> fw=<version>``: sent once after every reset of the device."""

    device: str
    proto: int
    fw: str


@dataclass(frozen=True)
class Button:
    """``BTN <name> down|up``: a debounced button changed (``pressed`` True for down)."""

    name: str
    pressed: bool


@dataclass(frozen=True)
class Touch:
    """``TOUCH <name> down|up``: a touch pad (a TTP223 module) changed, debounced like a button."""

    name: str
    pressed: bool


Edge = Union[Button, Touch]  # a debounced contact change: a button or a touch pad
_EDGE_KINDS: dict[str, tuple[type, str]] = {"BTN": (Button, "button"), "TOUCH": (Touch, "pad")}  # word -> kind
EDGE_WORDS: dict[type, str] = {cls: word for word, (cls, _) in _EDGE_KINDS.items()}  # kind -> the line's word


@dataclass(frozen=True)
class Led:
    """``LED <name> on|off|blink <ms>``: an LED's state in a ``STATE?`` listing; ``period_s`` only for blink."""

    name: str
    state: str
    period_s: float | None = None


@dataclass(frozen=True)
class Ok:
    """``OK <cmd> [...]``: the command word (``LED``, ``STATE?``, ``PING``) of the host line that succeeded;
    ``rest``: anything after it (a firmware that echoes the whole host line), ``""`` from our sketch."""

    cmd: str
    rest: str = ""


@dataclass(frozen=True)
class Err:
    """``ERR <code> <text>``: the host line failed."""

    code: int
    text: str


@dataclass(frozen=True)
class Pong:
    """``PONG``: the answer to ``PING`` (followed by ``OK PING``)."""


DeviceLine = Union[Hello, Button, Touch, Led, Ok, Err, Pong]


def _text(line: str | bytes) -> str:
    """Bytes to text, dropping one trailing ``\\n`` and ``\\r``; non-ASCII or control characters are errors."""
    if isinstance(line, (bytes, bytearray)):
        for i, b in enumerate(line):
            if b >= 0x80:
                raise ProtocolError(f"non-ASCII byte 0x{b:02x} at position {i}")
        line = bytes(line).decode("ascii")
    if line.endswith("\n"):
        line = line[:-1]
    if line.endswith("\r"):
        line = line[:-1]
    for i, ch in enumerate(line):
        if not " " <= ch <= "~":
            raise ProtocolError(f"control or non-ASCII character {ch!r} at position {i}")
    if len(line) > MAX_LINE:
        raise ProtocolError(f"line of {len(line)} characters is over the {MAX_LINE}-character limit")
    return line


def check_name(value: str, what: str) -> str:
    """``value`` if it is a valid name (``[a-z_]+``) of a ``what`` (button, pad, LED), else ProtocolError."""
    if not _NAME.fullmatch(value):
        raise ProtocolError(f"{what} name {value!r} is not [a-z_]+")
    return value


def _period_ms(value: str, what: str) -> int:
    if not _DIGITS.fullmatch(value):
        raise ProtocolError(f"{what} blink period {value!r} is not a whole number of milliseconds")
    ms = int(value)
    if not MIN_PERIOD_MS <= ms <= MAX_PERIOD_MS:
        raise ProtocolError(f"{what} blink period {ms} ms is outside {MIN_PERIOD_MS}..{MAX_PERIOD_MS} ms")
    return ms


def parse_line(line: str | bytes) -> DeviceLine:
    """One device line (with or without its newline) to a typed message; :class:`ProtocolError` otherwise."""
    text = _text(line)
    if not text:
        raise ProtocolError("empty line")
    fields = text.split(" ")
    if "" in fields:
        raise ProtocolError(f"empty field (double, leading or trailing space) in {text!r}")
    kind, args = fields[0], fields[1:]
    if kind in _EDGE_KINDS:
        cls, what = _EDGE_KINDS[kind]
        if len(args) != 2:
            raise ProtocolError(f"{kind} takes 2 fields (name, down|up), got {len(args)} in {text!r}")
        if args[1] not in ("down", "up"):
            raise ProtocolError(f"{kind} state {args[1]!r} is not down|up")
        return cls(check_name(args[0], what), args[1] == "down")
    if kind == "LED":
        if len(args) < 2:
            raise ProtocolError(f"LED takes a name and a state, got {len(args)} fields in {text!r}")
        name, state = check_name(args[0], "LED"), args[1]
        if state == "blink":
            if len(args) != 3:
                raise ProtocolError(f"LED blink takes a period in ms, got {len(args) - 2} in {text!r}")
            return Led(name, "blink", _period_ms(args[2], "LED") / 1000.0)
        if state in ("on", "off"):
            if len(args) != 2:
                raise ProtocolError(f"LED {state} takes no period, got {text!r}")
            return Led(name, state)
        raise ProtocolError(f"LED state {state!r} is not on|off|blink")
    if kind == "OK":
        if not args or not _CMD_WORD.fullmatch(args[0]):
            raise ProtocolError(f"OK takes a command word first, got {text!r}")
        return Ok(args[0], " ".join(args[1:]))
    if kind == "ERR":
        if len(args) < 2:
            raise ProtocolError(f"ERR takes a code and a text, got {text!r}")
        if not args[0].isdigit() or len(args[0]) > 3:
            raise ProtocolError(f"ERR code {args[0]!r} is not a number")
        return Err(int(args[0]), " ".join(args[1:]))
    if kind == "PONG":
        if args:
            raise ProtocolError(f"PONG takes no fields, got {text!r}")
        return Pong()
    if kind == "HELLO":
        return _parse_hello(args, text)
    raise ProtocolError(f"unknown line type {kind[:16]!r}")


def _parse_hello(args: list[str], text: str) -> Hello:
    if not args:
        raise ProtocolError(f"HELLO without a device name: {text!r}")
    device = check_name(args[0], "device")
    values: dict[str, str] = {}
    for field in args[1:]:
        match = _KEYVAL.fullmatch(field)
        if not match:
            raise ProtocolError(f"HELLO field {field!r} is not key=value")
        values[match.group(1)] = match.group(2)  # unknown keys are ignored (forward compatible)
    if "proto" not in values or not values["proto"].isdigit():
        raise ProtocolError(f"HELLO field 'proto' missing or not a number in {text!r}")
    if "fw" not in values or not _FW.fullmatch(values["fw"]):
        raise ProtocolError(f"HELLO field 'fw' missing or not [0-9A-Za-z._+-]+ in {text!r}")
    return Hello(device, int(values["proto"]), values["fw"])


def format_line(message: DeviceLine) -> str:
    """A device message as the sketch writes it (without the newline)."""
    if isinstance(message, (Button, Touch)):
        return f"{EDGE_WORDS[type(message)]} {message.name} {'down' if message.pressed else 'up'}"
    if isinstance(message, Led):
        if message.state == "blink":
            return f"LED {message.name} blink {period_to_ms(message.period_s)}"
        return f"LED {message.name} {message.state}"
    if isinstance(message, Ok):
        return f"OK {message.cmd} {message.rest}" if message.rest else f"OK {message.cmd}"
    if isinstance(message, Err):
        return f"ERR {message.code} {message.text}"
    if isinstance(message, Pong):
        return "PONG"
    if isinstance(message, Hello):
        return f"HELLO {message.device} proto={message.proto} fw={message.fw}"
    raise TypeError(f"not a device message: {message!r}")


# --- host -> device commands ---------------------------------------------------------------------------------


def period_to_ms(period_s: float | None) -> int:
    """A blink period in seconds to the whole milliseconds of the wire; :class:`ProtocolError` if out of range."""
    if isinstance(period_s, bool) or not isinstance(period_s, (int, float)):
        raise ProtocolError(f"period_s must be a number of seconds for blink, got {period_s!r}")
    if not math.isfinite(period_s):
        raise ProtocolError(f"period_s {period_s!r} is not finite")
    ms = round(period_s * 1000.0)
    if not MIN_PERIOD_MS <= ms <= MAX_PERIOD_MS:
        raise ProtocolError(f"period_s {period_s!r} s is outside {MIN_PERIOD_MS / 1000}..{MAX_PERIOD_MS / 1000} s")
    return ms


def format_led(name: str, state: str, period_s: float | None = None) -> str:
    """``LED <name> on|off|blink <ms>``; ``period_s`` is required for blink and ignored for on/off."""
    check_name(name, "LED")
    if state not in LED_STATES:
        raise ProtocolError(f"LED state {state!r} is not one of {'|'.join(LED_STATES)}")
    line = f"LED {name} blink {period_to_ms(period_s)}" if state == "blink" else f"LED {name} {state}"
    if len(line) > MAX_LINE:
        raise ProtocolError(f"LED name {name[:16]!r}... makes a {len(line)}-character line (limit {MAX_LINE})")
    return line


def format_state_query() -> str:
    """``STATE?``."""
    return CMD_STATE


def format_ping() -> str:
    """``PING``."""
    return CMD_PING


@dataclass(frozen=True)
class LedCommand:
    """A parsed ``LED`` host line; ``period_ms`` only for blink."""

    name: str
    state: str
    period_ms: int | None = None


@dataclass(frozen=True)
class StateQuery:
    """A parsed ``STATE?`` host line."""


@dataclass(frozen=True)
class Ping:
    """A parsed ``PING`` host line."""


Command = Union[LedCommand, StateQuery, Ping]


def parse_command(line: str, leds: Collection[str] | None = None) -> Command | None:
    """What the sketch makes of one host line (without its newline): a command, ``None`` for a blank line
    (ignored, no reply), or :class:`CommandError` carrying the exact ``ERR`` reply. ``leds``: the LED names
    the device has (``None``: any valid name). Mirrors ``handleLine()`` in the sketch, check for check."""
    if len(line) > MAX_LINE:
        raise CommandError(ErrCode.LINE_TOO_LONG, "line too long")
    tokens = [t for t in line.split(" ") if t]  # like the sketch: runs of spaces separate, nothing else does
    if not tokens:
        return None
    cmd, n = tokens[0], len(tokens)
    if cmd == CMD_PING or cmd == CMD_STATE:
        if n != 1:
            raise CommandError(ErrCode.BAD_ARGUMENT, "unexpected argument")
        return Ping() if cmd == CMD_PING else StateQuery()
    if cmd == CMD_LED:
        if n < 3 or n > 4 or not _NAME.fullmatch(tokens[1]):
            raise CommandError(ErrCode.BAD_ARGUMENT, LED_USAGE)
        if leds is not None and tokens[1] not in leds:
            raise CommandError(ErrCode.UNKNOWN_NAME, "unknown led")
        state = tokens[2]
        if state in ("on", "off"):
            if n != 3:
                raise CommandError(ErrCode.BAD_ARGUMENT, LED_USAGE)
            return LedCommand(tokens[1], state)
        if state == "blink":
            if n != 4:
                raise CommandError(ErrCode.BAD_ARGUMENT, LED_USAGE)
            digits = tokens[3]
            if not _DIGITS.fullmatch(digits) or not MIN_PERIOD_MS <= int(digits) <= MAX_PERIOD_MS:
                raise CommandError(ErrCode.BAD_ARGUMENT, "bad period")
            return LedCommand(tokens[1], "blink", int(digits))
        raise CommandError(ErrCode.BAD_ARGUMENT, LED_USAGE)
    raise CommandError(ErrCode.UNKNOWN_COMMAND, "unknown command")
