"""The dashboard's robot selector (docs/WIRE.md §10.1): each robot's mode as its services follow it (pure), then
the dashboard and two ui-buttons (the session's box, and box1 teaching robot1 alone) served in this process on
real Zenoh peers: the page's presses reach the box it chose, and its status shows each robot's mode; then the
selector itself in Chromium."""
from __future__ import annotations

import pytest

from common.config import parse
from services.dashboard.robots import Box, RobotModes, boxes_from_status
from services.dashboard.service import DashboardOptions, DashboardService
from services.ui_buttons.service import UiButtonsOptions, UiButtonsService
from support import Collector, wait_for, wait_status
from test_dashboard import Dash, new_page, screenshot


def test_each_robot_s_mode_follows_the_newest_change_of_its_keys():
    modes = RobotModes()
    modes.on_session("idle", 0.0)
    assert modes.modes(["robot1", "robot2"]) == {"robot1": "idle", "robot2": "idle"}
    modes.on_robot("robot1", "record", 1.0)
    modes.on_session("idle", 2.0)                 # the session's box republishing: no news for robot1
    assert modes.modes(["robot2"]) == {"robot1": "record", "robot2": "idle"}
    modes.on_session("play", 3.0)                 # a change of the session's mode reaches every robot
    modes.on_robot("robot1", "record", 3.5)       # robot1's box republishing what it said before
    assert modes.modes(["robot2"]) == {"robot1": "play", "robot2": "play"}
    modes.on_robot("robot1", "idle", 4.0)
    assert modes.modes() == {"robot1": "idle"}


def test_boxes_come_from_ui_buttons_status_replies():
    replies = [("sbd/s/srv/ui-buttons/box1/status", {"device": "box1", "robot": "robot1"}),
               ("sbd/s/srv/ui-buttons/box/status", {"device": "box", "robot": None}),
               ("", {"error": "Timeout"}), ("sbd/s/srv/ui-buttons/x/status", {"device": 3})]
    assert boxes_from_status(replies) == [Box("box", None), Box("box1", "robot1")]


class Page(Dash):
    """The HTTP helpers of the page test's ``Dash``, for a dashboard served in this process."""

    def __init__(self, url: str) -> None:
        self.url = url


def post(url: str, body: dict) -> tuple[int, dict]:
    return Page(url).post("api/press", body)


@pytest.fixture
def lab(serve, buses):
    """The dashboard (polling at 10 Hz), the session's box and box1 (robot1's), and a bus beside them."""
    dash = serve(DashboardService(parse(DashboardOptions, ["--http", "127.0.0.1:0", "--poll", "10"])))
    boxes = [serve(UiButtonsService(parse(UiButtonsOptions, argv)))
             for argv in (["--device", "box"], ["--device", "box1", "--robot", "robot1"])]
    bus = buses([dash.endpoint, *(b.endpoint for b in boxes)])  # gossip then links the dashboard to the boxes
    status = wait_status(bus, "dashboard", "dashboard")
    for box in ("box", "box1"):
        wait_status(bus, "ui-buttons", box)
    url = status["http"].rstrip("/") + "/"
    wait_for(lambda: len(dash.service.boxes) == 2, 5, "the dashboard to find both boxes")
    # and to hear box1 on robot1's own mode key (its once-a-second republish): the data route from box1 to the
    # dashboard is up before a test presses (a query can find a box a moment before its puts reach the dashboard)
    wait_for(lambda: "robot1" in dash.service.robot_modes.modes(), 10, "the dashboard to hear mode/robot1")
    return dash.service, bus, url


def test_the_page_teaches_the_robot_it_chose(lab):
    dash, bus, url = lab
    robot1, everyone = Collector(), Collector()
    bus.subscribe("mode", robot1, "robot1")
    bus.subscribe("mode", everyone)
    assert dash.robots_view()["boxes"] == [{"device": "box", "robot": None}, {"device": "box1", "robot": "robot1"}]
    assert post(url, {"button": "training", "device": "box1"})[0] == 200  # a tap on robot1's box
    robot1.wait(where=lambda m: m["mode"] == "record")
    wait_for(lambda: dash.robots_view()["robot_modes"] == {"robot1": "record"}, 5, "robot1 shown in record")
    assert dash.mode == "idle" and all(m["mode"] == "idle" for m in everyone.messages)
    code, reply = post(url, {"button": "training", "device": "box7"})
    assert code == 400 and "field 'device'" in reply["error"] and "box1" in reply["error"]
    for _ in range(2):  # the session's box: idle -> record -> play, which every robot follows
        post(url, {"button": "training"})
    everyone.wait(where=lambda m: m["mode"] == "play")
    wait_for(lambda: dash.robots_view()["robot_modes"] == {"robot1": "play"}, 5, "robot1 following the session")


@pytest.mark.slow  # a browser
def test_the_selector_in_a_browser(lab, browser):
    dash, bus, url = lab
    robot1 = Collector()
    bus.subscribe("mode", robot1, "robot1")
    page, errors = new_page(browser)
    try:
        page.goto(url)
        page.wait_for_selector("#robot-select option[value=box1]", state="attached")
        page.select_option("#robot-select", "box1")
        page.click('button[data-button="training"]')
        robot1.wait(where=lambda m: m["mode"] == "record")
        page.wait_for_selector('#robot-modes li[data-robot="robot1"] .mode[data-mode="record"]')
        assert page.text_content("#mode") == "idle"  # the session's mode did not change
        screenshot(page, "dashboard-robots.png")
        assert errors == []
    finally:
        page.close()
