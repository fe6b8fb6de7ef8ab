"""The demo confirms each press on the teaching box step by step and names the step that did not happen."""
import argparse

import pytest

from sbd import graph
from sbd.demo import PLANAR, Demo

pytestmark = pytest.mark.slow  # a router and ui-buttons as processes


@pytest.fixture
def demo(tmp_path):
    args = argparse.Namespace(session="presses", seed=1, headless=True)
    d = Demo(args, tmp_path, "polite", PLANAR)
    specs = [graph.router(), graph.ui_buttons("box")]  # no matcher: the last step cannot happen
    d.graph.start_all(specs)
    d.connect()
    d.graph.wait_alive(d.bus, specs)
    yield d
    d.bus.close()
    d.graph.close()


def test_a_press_that_changes_no_mode_is_named(demo):
    with pytest.raises(Exception, match="ui-buttons to publish mode record after the approve press"):
        demo.press("approve", "record")  # heard by ui-buttons, but approve is not a mode change


def test_a_press_is_confirmed_up_to_the_matcher(demo):
    with pytest.raises(Exception, match="matcher"):
        demo.press("training", "record")  # heard, mode published, no matcher to follow it
    assert demo.mode.msg["mode"] == "record"
