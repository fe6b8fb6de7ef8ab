"""The command words (docs/WIRE.md §10, docs/COMMANDS.md): the one vocabulary that typed, spoken and signed
commands share, and the wake-word grammar that turns a line of words into a ``ui/command``.

A command is the wake word ``hey`` and one word of the vocabulary (PRESS, seed 003: "hey record"), plus an
optional number for the edits that take one ("hey bigger 2", "hey up 0.1"). ``stop`` is the one word that needs
no wake word (PRESS: "to exit a mode, the command stop has to be used"). Two PRESS words are aliases:
``feedback`` is ``edit`` and ``replay`` is ``play``; :func:`parse` gives the canonical word.

Pure: no I/O. :func:`parse` raises :class:`CommandError` (a ``ValueError``) naming what is wrong.
"""
from __future__ import annotations

import math
import re
from dataclasses import dataclass

WAKE = "hey"  # the wake word (PRESS)

MODE_WORDS = ("record", "edit", "play", "move", "stop")  # words that change the mode
DIRECTIONS = ("up", "down", "left", "right", "forward", "back")  # translate by 5 cm; a number: metres
SCALES = ("bigger", "smaller")  # scale about the centroid ×1.1 / ×0.9; a number: the factor
TURNS = ("roll", "pitch", "yaw")  # +45° about the centroid's x / y / z; a number: degrees
TEMPO = ("faster", "slower")  # the duration ×0.8 / ×1.25; a number: the factor
HISTORY = ("undo", "redo")
PROGRAM_WORDS = ("save", "next", "previous")
EDIT_WORDS = (*DIRECTIONS, *SCALES, *TURNS, *TEMPO)  # the words that take a number

#: Every canonical command, in the order docs/WIRE.md §10 lists them.
COMMANDS = (*MODE_WORDS, *EDIT_WORDS, *HISTORY, *PROGRAM_WORDS)
#: PRESS's words for two of them.
ALIASES = {"feedback": "edit", "replay": "play"}
#: Every word a person may say or type after the wake word (the recogniser's vocabulary): 25 words.
SPOKEN = (*COMMANDS, *ALIASES)
#: Commands accepted without the wake word.
NO_WAKE = ("stop",)
#: What a number after the word means, by word (for messages and docs/COMMANDS.md).
ARG_MEANING = {**{w: "metres" for w in DIRECTIONS}, **{w: "a factor" for w in (*SCALES, *TEMPO)},
               **{w: "degrees" for w in TURNS}}
_POSITIVE = (*SCALES, *TEMPO)  # a factor must be > 0
_TOKEN = re.compile(r"[a-z]+|[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?")


class CommandError(ValueError):
    """A line that is not a command; the message says why (unknown word, missing wake word, bad number)."""


@dataclass(frozen=True)
class Command:
    """A parsed command: the canonical ``word`` (``feedback`` → ``edit``) and its ``args`` (strings, as the
    wire carries them)."""

    word: str
    args: tuple[str, ...] = ()

    def message(self, t: float, source: str, robot: str | None = None,
                confidence: float | None = None) -> dict:
        """The ``ui/command`` payload (docs/WIRE.md §10)."""
        msg: dict = {"t": t, "command": self.word, "source": source}
        if robot is not None:
            msg["robot"] = robot
        if self.args:
            msg["args"] = list(self.args)
        if confidence is not None:
            msg["confidence"] = min(1.0, max(0.0, float(confidence)))
        return msg


def canonical(word: str) -> str | None:
    """The canonical command of a spoken/typed ``word`` (``replay`` → ``play``), or None if it is not one."""
    w = word.lower()
    w = ALIASES.get(w, w)
    return w if w in COMMANDS else None


def parse(text: str, *, wake: bool = True) -> Command:
    """``"hey bigger 2"`` → ``Command("bigger", ("2",))``. ``wake``: the wake word is required (speech); a
    typed line may leave it out (``wake=False``). Raises :class:`CommandError` for anything else."""
    tokens = _TOKEN.findall(text.lower().replace(",", " "))
    leftover = _TOKEN.sub(" ", text.lower().replace(",", " ")).split()
    if leftover:
        raise CommandError(f"command {text!r}: cannot read {leftover[0]!r} (words and numbers only)")
    if not tokens:
        raise CommandError("command: empty (say 'hey' and a command, e.g. 'hey record')")
    woken = tokens[0] == WAKE
    if woken:
        tokens = tokens[1:]
        if not tokens:
            raise CommandError(f"command {text!r}: '{WAKE}' and then what? (e.g. 'hey record')")
    word = canonical(tokens[0])
    if word is None:
        hint = "" if _is_number(tokens[0]) else f"; words: {', '.join(SPOKEN)}"
        raise CommandError(f"command {text!r}: unknown word {tokens[0]!r}{hint}")
    if wake and not woken and word not in NO_WAKE:
        raise CommandError(f"command {text!r}: no wake word (say '{WAKE} {tokens[0]}')")
    return Command(word, _args(text, word, tokens[1:]))


def _is_number(token: str) -> bool:
    return token[:1].isdigit() or token[:1] in "+-."


def _args(text: str, word: str, rest: list[str]) -> tuple[str, ...]:
    if not rest:
        return ()
    if word not in EDIT_WORDS:
        raise CommandError(f"command {text!r}: {word!r} takes no argument (got {' '.join(rest)!r})")
    if len(rest) > 1:
        raise CommandError(f"command {text!r}: {word!r} takes one number ({ARG_MEANING[word]}), got {len(rest)}")
    if not _is_number(rest[0]):
        raise CommandError(f"command {text!r}: {word!r} takes a number ({ARG_MEANING[word]}), not {rest[0]!r}")
    value = float(rest[0])
    if not math.isfinite(value) or (word in _POSITIVE and value <= 0):
        raise CommandError(f"command {text!r}: {word!r} needs a {'positive ' if word in _POSITIVE else ''}"
                           f"finite number ({ARG_MEANING[word]}), got {rest[0]!r}")
    return (rest[0],)


def phrases() -> list[tuple[str, str]]:
    """Every phrase of the vocabulary as it is said: ``(text, canonical word)`` — ``("hey record", "record")``
    … and ``("stop", "stop")`` without the wake word. The recogniser's grammar and the tests use this list."""
    return [(w if w in NO_WAKE else f"{WAKE} {w}", canonical(w) or w) for w in SPOKEN]
