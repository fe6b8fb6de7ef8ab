"""ui-buttons served in-process: every training press toggles the mode, and a mode another client sets is
followed even when it was stamped just before one of ui-buttons' own republishes."""
import time

import pytest

from services.ui_buttons.service import UiButtonsOptions, UiButtonsService
from support import Collector, wait_for


@pytest.fixture
def box(serve, buses):
    served = serve(UiButtonsService(UiButtonsOptions(device="box")))
    bus = buses([served.endpoint])
    buttons, mode = bus.publisher("device/button", "box"), bus.publisher("mode")
    modes = Collector()
    bus.subscribe("mode", modes)
    wait_for(lambda: buttons.matched and mode.matched, 10, "ui-buttons subscribed")
    modes.wait(1)
    return served, buttons, mode, modes


def test_two_hundred_training_presses_each_toggle_the_mode(box):
    served, buttons, _, modes = box
    expected, lost = "idle", []
    for k in range(200):
        expected = "record" if expected != "record" else "play"
        t = time.time()
        # other buttons in between load the same subscription; down and up back to back, as the demo does
        buttons.put({"t": t, "button": "happy" if k % 2 else "sad", "pressed": True})
        buttons.put({"t": t, "button": "training", "pressed": True})
        buttons.put({"t": time.time(), "button": "training", "pressed": False})
        buttons.put({"t": time.time(), "button": "happy" if k % 2 else "sad", "pressed": False})
        try:
            modes.wait(where=lambda m: m["t"] >= t and m["mode"] == expected, timeout=3)
        except AssertionError:
            lost.append(k)
            expected = served.service.machine.mode
    assert not lost, f"presses {lost} did not toggle the mode"
    # the last ups may still be on their way: every down found its up in the end
    wait_for(lambda: served.service.machine.held == frozenset(), 3, "every button released")


def test_a_mode_stamped_just_before_a_republish_is_followed(box):
    served, _, mode, modes = box
    for target in ("play", "record", "idle"):
        modes.clear()
        republished = modes.wait(1)[0]  # ui-buttons says its mode once a second
        # another client decided a moment before that republish, and its message arrives after it
        mode.put({"t": republished["t"] - 0.001, "mode": target})
        wait_for(lambda: served.service.machine.mode == target, 3, f"ui-buttons to follow {target}")
        # and it is not undone by the next republish
        assert modes.wait(1, timeout=3, where=lambda m: m["t"] > republished["t"])[-1]["mode"] == target
