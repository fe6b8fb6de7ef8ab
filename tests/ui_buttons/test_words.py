"""The command words: the vocabulary and the wake-word grammar (docs/COMMANDS.md §1)."""
from __future__ import annotations

import pytest

from common.messages import validate
from services.ui_buttons.words import ALIASES, COMMANDS, SPOKEN, Command, CommandError, canonical, parse, phrases


def test_the_vocabulary_is_the_wire_contracts() -> None:
    # docs/WIRE.md §10: 5 mode words, 15 edits, undo/redo, 3 program words; feedback and replay as aliases
    assert len(COMMANDS) == 23 and len(SPOKEN) == 25 and len(set(SPOKEN)) == 25
    assert ALIASES == {"feedback": "edit", "replay": "play"}
    assert [p for p in phrases() if not p[0].startswith("hey ")] == [("stop", "stop")]


@pytest.mark.parametrize("text, word, args", [
    ("hey record", "record", ()), ("Hey, RECORD", "record", ()), ("hey feedback", "edit", ()),
    ("hey replay", "play", ()), ("stop", "stop", ()), ("hey stop", "stop", ()),
    ("hey bigger 2", "bigger", ("2",)), ("hey up 0.1", "up", ("0.1",)), ("hey yaw -30", "yaw", ("-30",)),
    ("  hey   next ", "next", ()),
])
def test_spoken_phrases(text: str, word: str, args: tuple) -> None:
    assert parse(text) == Command(word, args)


@pytest.mark.parametrize("text, needle", [
    ("record", "no wake word (say 'hey record')"),
    ("hey", "'hey' and then what?"),
    ("", "empty"),
    ("hey jump", "unknown word 'jump'"),
    ("hey record 2", "'record' takes no argument"),
    ("hey bigger two", "takes a number (a factor), not 'two'"),
    ("hey bigger 0", "positive finite number"),
    ("hey up 1 2", "takes one number"),
    ("hey up; rm", "cannot read ';'"),
    ("hey 5", "unknown word '5'"),
])
def test_rejects_say_why(text: str, needle: str) -> None:
    with pytest.raises(CommandError) as err:
        parse(text)
    assert needle in str(err.value)


def test_typed_lines_may_leave_out_the_wake_word() -> None:
    assert parse("bigger 1.5", wake=False) == Command("bigger", ("1.5",))
    assert parse("hey replay", wake=False) == Command("play")
    with pytest.raises(CommandError, match="unknown word 'bigest'"):
        parse("bigest", wake=False)


def test_the_message_is_a_valid_ui_command() -> None:
    msg = parse("hey left 0.02").message(12.5, "speech", robot="arm1", confidence=1.7)
    assert msg == {"t": 12.5, "command": "left", "source": "speech", "robot": "arm1", "args": ["0.02"],
                   "confidence": 1.0}
    assert validate("ui/command", msg) == msg
    assert canonical("Replay") == "play" and canonical("jump") is None
