"""The PRESS modes of the teaching machine (seed 003): command words in, modes and confirmations out."""
from __future__ import annotations

import pytest

from services.ui_buttons.machine import MachineConfig, Say, SetMode, TeachingMachine

T0 = 10.0


def modes(effects: list) -> list[str]:
    return [e.mode for e in effects if isinstance(e, SetMode)]


def test_press_flow_from_imitate() -> None:
    m = TeachingMachine(MachineConfig(home="imitate"))
    assert modes(m.start(T0)) == ["imitate"]
    flow = [("record", ["record"]), ("stop", ["imitate"]), ("feedback", ["edit"]), ("bigger", []),
            ("undo", []), ("stop", ["imitate"]), ("replay", ["play"]), ("stop", ["imitate"]), ("move", ["move"]),
            ("left", []), ("stop", ["imitate"]), ("stop", [])]
    for k, (word, expected) in enumerate(flow):
        effects = m.command(word, T0 + k)
        assert modes(effects) == expected, word
        # a change or an edit is confirmed; stop in imitate changes nothing and says nothing
        assert bool([e for e in effects if isinstance(e, Say)]) == (k < len(flow) - 1), word
    assert m.mode == "imitate"


def test_edits_keep_the_mode_and_save_ends_a_recording() -> None:
    m = TeachingMachine(MachineConfig(home="imitate"))
    m.start(T0)
    m.command("edit", T0)
    for word in ("up", "roll", "slower", "redo", "next", "previous"):
        assert modes(m.command(word, T0 + 1)) == [] and m.mode == "edit"
    assert m.command("bigger", T0 + 2) == [Say("bigger")]
    m.command("record", T0 + 3)
    assert modes(m.command("save", T0 + 4)) == ["imitate"]
    assert modes(m.command("save", T0 + 5)) == []  # outside record it only confirms


def test_unknown_words_are_counted_and_do_nothing() -> None:
    m = TeachingMachine(MachineConfig(home="imitate"))
    m.start(T0)
    assert m.command("jump", T0) == [] and m.command("", T0) == []
    assert m.ignored_commands == 2 and m.mode == "imitate"


def test_default_home_is_idle_and_the_training_button_still_toggles() -> None:
    m = TeachingMachine()
    assert modes(m.start(T0)) == ["idle"]
    m.command("play", T0)
    assert modes(m.button("training", True, T0 + 1)) == ["record"]  # the box and the words share one mode
    assert modes(m.command("stop", T0 + 2)) == ["idle"]


def test_home_must_be_a_mode() -> None:
    with pytest.raises(ValueError, match="home"):
        MachineConfig(home="dance")
