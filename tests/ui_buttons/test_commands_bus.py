"""Typed command words on the bus: ``sbd command`` → ``ui/command`` → ui-buttons' PRESS modes (seed 003)."""
from __future__ import annotations

import time

import pytest

from sbd import command as sbd_command
from services.ui_buttons.service import UiButtonsOptions, UiButtonsService
from support import Collector, put_raw, wait_for


@pytest.fixture
def press(serve, buses):
    served = serve(UiButtonsService(UiButtonsOptions(device="box", home="imitate", voice="off")))
    bus = buses([served.endpoint])
    words = bus.publisher("ui/command")
    modes = Collector()
    bus.subscribe("mode", modes)
    wait_for(lambda: words.matched, 10, "ui-buttons subscribed to ui/command")
    modes.wait(where=lambda m: m["mode"] == "imitate")
    return served, bus, words, modes


def test_the_press_flow_over_the_bus(press) -> None:
    served, _, words, modes = press
    flow = [("record", "record"), ("stop", "imitate"), ("feedback", "edit"), ("bigger", "edit"),
            ("undo", "edit"), ("stop", "imitate"), ("replay", "play"), ("stop", "imitate"), ("move", "move"),
            ("stop", "imitate")]
    for word, mode in flow:
        t = time.time()
        words.put({"t": t, "command": word, "source": "sign"})
        wait_for(lambda: served.service.machine.mode == mode, 3, f"{word} -> {mode}")
        if word not in ("bigger", "undo"):  # a mode word: its mode message, stamped after the command
            modes.wait(where=lambda m: m["t"] >= t and m["mode"] == mode, timeout=3)
    assert served.service.counts["commands"] == len(flow)


def test_unknown_and_malformed_commands_are_counted_and_ignored(press) -> None:
    served, bus, words, _ = press
    words.put({"t": time.time(), "command": "dance", "source": "typed"})
    put_raw(bus, bus.keys.channel_key("ui/command"), b"\x81\xa1t\xa3bad")  # not a valid message
    wait_for(lambda: served.service.counts["unknown_commands"] == 1, 3, "the unknown word counted")
    words.put({"t": time.time(), "command": "record", "source": "typed"})  # still listening, still imitate before
    wait_for(lambda: served.service.machine.mode == "record", 3, "record after the unknown word")
    assert served.service.counts["commands"] == 2  # the malformed one never reached the machine


def test_sbd_command_types_one_command(press, capsys) -> None:
    served, _, _, modes = press
    heard = Collector()
    served.bus.subscribe("ui/command", heard)
    argv = ["--mode", "peer", "--connect", served.endpoint]
    assert sbd_command.main(["hey", "bigger", "2", "--robot", "arm1", *argv]) == 0
    msg = heard.wait()[0]
    assert (msg["command"], msg["source"], msg["args"], msg["robot"]) == ("bigger", "typed", ["2"], "arm1")
    assert sbd_command.main(["record", *argv]) == 0  # typing may leave out the wake word
    wait_for(lambda: served.service.machine.mode == "record", 3, "typed record")
    assert capsys.readouterr().out.splitlines() == ["bigger 2 (robot arm1)", "record"]
    assert sbd_command.main(["hey", "jump", *argv]) == 2
    assert "unknown word 'jump'" in capsys.readouterr().err
