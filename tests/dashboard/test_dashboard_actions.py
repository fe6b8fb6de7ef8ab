"""Actions you can see: the dashboard keeps each action/<robot> for a moment in its live frames (pure), and the
page flashes it over the arena (Chromium, the dashboard served in this process on a real Zenoh peer)."""
from __future__ import annotations

import time

import pytest

from common.config import parse
from services.dashboard.service import DashboardOptions, DashboardService
from services.dashboard.state import ACTION_FLASH_S, DashboardState
from support import wait_for, wait_status
from test_dashboard import new_page, screenshot


def test_actions_stay_in_the_live_frames_for_a_moment_numbered_in_order():
    s = DashboardState()
    s.on_action("robot1", {"t": 10.0, "action": "happy"}, 10.0)
    s.on_action("robot2", {"t": 10.5, "action": "sad"}, 10.5)
    live = s.live(11.0, "play")["actions"]
    assert live == [{"robot": "robot1", "action": "happy", "age": 1.0, "n": 1},
                    {"robot": "robot2", "action": "sad", "age": 0.5, "n": 2}]
    assert [a["n"] for a in s.live(10.0 + ACTION_FLASH_S + 0.1, "play")["actions"]] == [2]
    assert s.live(20.0, "play")["actions"] == []


@pytest.mark.slow  # a browser
def test_the_page_flashes_each_action_sent_to_a_robot(serve, buses, browser):
    dash = serve(DashboardService(parse(DashboardOptions, ["--http", "127.0.0.1:0"])))
    bus = buses([dash.endpoint])
    url = wait_status(bus, "dashboard", "dashboard")["http"].rstrip("/") + "/"
    action = bus.publisher("action", "robot1")
    wait_for(lambda: action.matched, 5, "the dashboard subscribed to action/*")
    page, errors = new_page(browser)
    try:
        page.goto(url)
        page.wait_for_function("window.sbd && window.sbd.frames > 0")
        action.put({"t": time.time(), "action": "happy"})
        page.wait_for_selector('#actions .action-flash[data-robot="robot1"][data-action="happy"]')
        screenshot(page, "dashboard-actions.png")
        action.put({"t": time.time(), "action": "sad"})
        page.wait_for_function("window.sbd.flashed === 2 && window.sbd.lastFlash.action === 'sad'")
        # a badge goes away again: the flash is a moment, not a list
        page.wait_for_selector('#actions .action-flash[data-action="happy"]', state="detached", timeout=5000)
        assert errors == []
    finally:
        page.close()
