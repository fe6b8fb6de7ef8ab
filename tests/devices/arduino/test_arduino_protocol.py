from __future__ import annotations

import pytest
from hypothesis import given, strategies as st

from services.devices.arduino.protocol import (
    Button, CommandError, Err, ErrCode, Hello, Led, LedCommand, Ok, Ping, Pong, ProtocolError, StateQuery, Touch,
    format_led, format_line, format_ping, format_state_query, parse_command, parse_line, period_to_ms,
)

LEDS = ("training", "approve", "disapprove")


@pytest.mark.parametrize("line, expected", [
    ("HELLO buttons proto=1 fw=1.0.0", Hello("buttons", 1, "1.0.0")),
    ("HELLO buttons proto=1 fw=1.0.0-emu board=uno", Hello("buttons", 1, "1.0.0-emu")),
    ("BTN training down", Button("training", True)),
    ("BTN sad up", Button("sad", False)),
    ("TOUCH chest down", Touch("chest", True)),  # a touch pad (docs/DEVICES.md §4)
    ("TOUCH l_leg up", Touch("l_leg", False)),
    ("LED approve on", Led("approve", "on")),
    ("LED approve off", Led("approve", "off")),
    ("LED training blink 500", Led("training", "blink", 0.5)),
    ("OK LED", Ok("LED")),
    ("OK STATE?", Ok("STATE?")),
    ("OK LED approve on", Ok("LED", "approve on")),  # a firmware that echoes the line: the word decides
    ("ERR 3 unknown led", Err(3, "unknown led")),
    ("ERR 2 usage LED <name> on|off|blink <ms>", Err(2, "usage LED <name> on|off|blink <ms>")),
    ("PONG", Pong()),
])
def test_parse_valid_lines(line: str, expected: object) -> None:
    assert parse_line(line) == expected
    assert parse_line(line + "\n") == expected
    assert parse_line((line + "\r\n").encode()) == expected


@pytest.mark.parametrize("message", [
    Hello("buttons", 1, "1.1.0"), Button("happy", True), Button("happy", False), Touch("head", True),
    Touch("r_arm", False), Led("training", "blink", 0.1),
    Led("approve", "on"), Led("approve", "off"), Ok("PING"), Ok("LED", "training blink 500"), Err(1, "unknown command"), Pong(),
])
def test_format_line_round_trips(message: object) -> None:
    assert parse_line(format_line(message)) == message  # type: ignore[arg-type]


@pytest.mark.parametrize("line, names", [
    ("", "empty"),
    ("BTN training", "2 fields"),
    ("BTN Training down", "'Training'"),
    ("BTN training pressed", "'pressed'"),
    ("TOUCH pad1 down", "pad name 'pad1' is not"),  # names are [a-z_]+: no digits
    ("TOUCH l/leg down", "pad name 'l/leg'"),
    ("TOUCH chest", "TOUCH takes 2 fields"),
    ("TOUCH chest on", "TOUCH state 'on'"),
    ("TOUCH chest down now", "TOUCH takes 2 fields"),
    ("touch chest down", "unknown line type 'touch'"),
    ("BTN  training down", "empty field"),
    ("BTN training down ", "empty field"),
    ("LED training blink", "period"),
    ("LED training blink 5", "5 ms"),
    ("LED training blink 0x10", "'0x10'"),
    ("LED training dim", "'dim'"),
    ("LED training on 500", "no period"),
    ("OK", "command word"),
    ("OK led approve on", "command word"),
    ("ERR x oops", "'x'"),
    ("ERR 2", "code and a text"),
    ("PONG now", "no fields"),
    ("HELLO buttons fw=1", "'proto'"),
    ("HELLO buttons proto=1", "'fw'"),
    ("HELLO buttons proto=1 fw", "key=value"),
    ("HELLO", "device name"),
    ("WAT is this", "unknown line type 'WAT'"),
    ("BTN " + "a" * 70 + " down", "over the 64-character limit"),
    ("BTN tr\tining down", "position 6"),
])
def test_garbage_raises_a_protocol_error_naming_the_problem(line: str, names: str) -> None:
    with pytest.raises(ProtocolError, match=names.replace("?", r"\?").replace("(", r"\(")):
        parse_line(line)


def test_non_ascii_bytes_are_named() -> None:
    with pytest.raises(ProtocolError, match="0xff at position 4"):
        parse_line(b"BTN \xffx down")
    assert issubclass(ProtocolError, ValueError)


@given(st.binary(max_size=100))
def test_any_bytes_parse_or_raise_protocol_error(data: bytes) -> None:
    try:
        parse_line(data)
    except ProtocolError:
        pass


def test_format_host_commands() -> None:
    assert format_led("training", "blink", 0.5) == "LED training blink 500"
    assert format_led("approve", "on") == "LED approve on"
    assert format_led("approve", "off", 0.5) == "LED approve off"  # period ignored for on/off
    assert format_state_query() == "STATE?"
    assert format_ping() == "PING"
    assert period_to_ms(0.1) == 100


@pytest.mark.parametrize("args, names", [
    (("Training", "on"), "'Training'"),
    (("train-ing", "on"), "'train-ing'"),
    (("", "on"), "''"),
    (("training", "dim"), "'dim'"),
    (("training", "blink"), "period_s"),
    (("training", "blink", 0.001), "outside"),
    (("training", "blink", 61.0), "outside"),
    (("training", "blink", float("nan")), "not finite"),
    (("training", "blink", True), "period_s"),
    (("a" * 60, "blink", 0.5), "limit 64"),
])
def test_format_led_validates(args: tuple, names: str) -> None:
    with pytest.raises(ProtocolError, match=names):
        format_led(*args)


@pytest.mark.parametrize("line, command", [
    ("PING", Ping()),
    ("STATE?", StateQuery()),
    ("  PING  ", Ping()),
    ("LED training on", LedCommand("training", "on")),
    ("LED  training   blink 250", LedCommand("training", "blink", 250)),
    ("", None),
    ("   ", None),
])
def test_parse_command(line: str, command: object) -> None:
    assert parse_command(line, LEDS) == command


@pytest.mark.parametrize("line, reply", [
    ("ping", "ERR 1 unknown command"),
    ("HELLO", "ERR 1 unknown command"),
    ("PING x", "ERR 2 unexpected argument"),
    ("STATE? now", "ERR 2 unexpected argument"),
    ("LED", "ERR 2 usage LED <name> on|off|blink <ms>"),
    ("LED training", "ERR 2 usage LED <name> on|off|blink <ms>"),
    ("LED Training on", "ERR 2 usage LED <name> on|off|blink <ms>"),
    ("LED training on now", "ERR 2 usage LED <name> on|off|blink <ms>"),
    ("LED training dim", "ERR 2 usage LED <name> on|off|blink <ms>"),
    ("LED training blink", "ERR 2 usage LED <name> on|off|blink <ms>"),
    ("LED training blink 5", "ERR 2 bad period"),
    ("LED training blink 60001", "ERR 2 bad period"),
    ("LED training blink 012345", "ERR 2 bad period"),
    ("LED training blink 1e3", "ERR 2 bad period"),
    ("LED happy on", "ERR 3 unknown led"),
    ("x" * 65, "ERR 4 line too long"),
])
def test_parse_command_errors_are_the_sketch_replies(line: str, reply: str) -> None:
    with pytest.raises(CommandError) as info:
        parse_command(line, LEDS)
    assert info.value.line() == reply
    assert parse_line(reply) == Err(int(info.value.code), info.value.text)
    assert info.value.code in set(ErrCode)
