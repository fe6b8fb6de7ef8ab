"""The dashboard service on Zenoh: its HTTP/SSE server read with urllib, then the page in a real headless
Chromium (Playwright) with a real ui-buttons service behind the on-screen buttons. Screenshots go to
out/test-artifacts/."""
import json
import math
import os
import threading
import time
import urllib.error
import urllib.request

import pytest

from support import REPO, Collector, free_port, wait_for, wait_status

pytestmark = pytest.mark.slow  # spawns the service and drives a browser

ARTIFACTS = REPO / "out" / "test-artifacts"


class Dash:
    """A running dashboard, a test bus beside it, and helpers for its HTTP side. With ``served`` (the
    ``run_served`` fixture) the dashboard is served in this process; else it is ``sbd run dashboard``, which
    prints its URL."""

    def __init__(self, spawn, buses, port=None, extra=(), served=None):
        self.port = port or free_port()
        self.url = f"http://127.0.0.1:{self.port}/"
        argv = ("dashboard", "--http", f"127.0.0.1:{self.port}", *extra)
        self.proc, self.endpoint = served(*argv) if served else spawn.service(*argv)
        self.bus = buses([self.endpoint])
        wait_status(self.bus, "dashboard", "dashboard")
        if not served:
            wait_for(lambda: "dashboard at http://127.0.0.1:" in self.proc.output(), 5, "the URL printed")

    def status(self):
        return wait_status(self.bus, "dashboard", "dashboard")

    def subscribe(self, channel, callback, *ids):
        """Subscribe the test bus, and wait until the served dashboard's (``served``) session knows it: the
        dashboard declares a publisher at its first press, and a put before the subscription reached it is heard by
        no one."""
        self.bus.subscribe(channel, callback, *ids)
        dash_bus = self.proc.bus
        probe = dash_bus.session.declare_publisher(dash_bus.keys.channel_key(channel, *ids))
        try:
            wait_for(lambda: probe.matching_status.matching, 5, f"the dashboard's session to know {channel}")
        finally:
            probe.undeclare()

    def get(self, path):
        """(HTTP status, JSON reply) of a GET."""
        try:
            with urllib.request.urlopen(self.url + path.lstrip("/"), timeout=5) as resp:
                return resp.status, json.loads(resp.read())
        except urllib.error.HTTPError as exc:
            return exc.code, json.loads(exc.read())

    def post(self, path, body):
        """(HTTP status, JSON reply) of a POST; ``body`` bytes are sent as they are."""
        data = body if isinstance(body, bytes) else json.dumps(body).encode()
        req = urllib.request.Request(self.url + path.lstrip("/"), data=data,
                                     headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=5) as resp:
                return resp.status, json.loads(resp.read())
        except urllib.error.HTTPError as exc:
            return exc.code, json.loads(exc.read())


class Stream:
    """The SSE stream of /events read with urllib: ``next(event, where)`` returns the next matching event."""

    def __init__(self, url):
        self.resp = urllib.request.urlopen(url + "events", timeout=5)
        assert self.resp.headers["Content-Type"] == "text/event-stream"

    def next(self, event, where=lambda data: True, timeout=5.0):
        deadline = time.monotonic() + timeout
        name, data = None, []
        while time.monotonic() < deadline:
            line = self.resp.readline().decode().rstrip("\n")
            if line.startswith("event: "):
                name = line[7:]
            elif line.startswith("data: "):
                data.append(line[6:])
            elif not line and data:
                value = json.loads("\n".join(data))
                if name == event and where(value):
                    return value
                name, data = None, []
        raise AssertionError(f"no matching {event!r} event in {timeout} s")

    def close(self):
        self.resp.close()


class Mover:
    """Publishes ``pose/<entity>`` going round a circle at 40 Hz until stopped (a live tracker)."""

    def __init__(self, bus, entity="cat", radius=1.5):
        self.pub = bus.publisher("pose", entity)
        self.radius = radius
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        start = time.monotonic()
        while not self._stop.wait(0.025):  # the motion is the input under test: a 40 Hz stream
            a = 0.8 * (time.monotonic() - start)
            self.pub.put({"t": time.time(), "x": self.radius * math.cos(a), "y": self.radius * math.sin(a),
                          "theta": a + math.pi / 2})

    def stop(self):
        self._stop.set()
        self._thread.join(2)


@pytest.fixture
def dash(spawn, buses, run_served):
    """The dashboard served in this process (the process, its printed URL and a restart: the page test below)."""
    return Dash(spawn, buses, served=run_served)


@pytest.fixture
def mover(dash):
    m = Mover(dash.bus)
    yield m
    m.stop()


# -- the server, without a browser -------------------------------------------------------------------------
def test_the_stream_carries_live_poses_and_the_controls_reach_the_bus(dash, mover):
    buttons, poses = Collector(), Collector()
    dash.subscribe("device/button", buttons, "box")
    dash.subscribe("pose", poses, "person")
    with urllib.request.urlopen(dash.url, timeout=5) as resp:
        assert b'src="/static/dashboard.js"' in resp.read()
    stream = Stream(dash.url)
    try:
        snap = stream.next("snapshot")
        assert snap["client"].startswith("c")
        assert snap["config"]["arena_m"] == 6.0 and snap["config"]["puppets"] == ["person", "robot1"]
        assert snap["config"]["http"] == dash.url
        first = stream.next("live", lambda d: "cat" in d["poses"])["poses"]["cat"]
        later = stream.next("live", lambda d: abs(d["poses"]["cat"]["x"] - first["x"]) > 0.05)["poses"]["cat"]
        assert later["n"] > first["n"] and math.hypot(later["x"], later["y"]) == pytest.approx(1.5, abs=1e-3)
        status = stream.next("status", lambda d: any(s["service"] == "dashboard" for s in d["services"]))
        assert status["clients"] == 1 and status["mode"] == "idle"
        reply = dash.status()
        assert reply["http"] == dash.url and reply["clients"] == 1

        assert dash.post("/api/press", {"button": "training"})[0] == 200  # a tap: down, then up
        got = buttons.wait(2)
        assert [(m["button"], m["pressed"]) for m in got] == [("training", True), ("training", False)]
        buttons.clear()
        assert dash.post("/api/press", {"button": "undo"})[0] == 200  # the approve+disapprove chord
        assert [(m["button"], m["pressed"]) for m in buttons.wait(4)] == [
            ("approve", True), ("disapprove", True), ("approve", False), ("disapprove", False)]

        code, body = dash.post("/api/pose", {"entity": "person", "x": 1.0, "y": 0.5})
        assert code == 200 and body["pose"]["x"] == 1.0
        msg = poses.wait(1)[0]
        assert (msg["x"], msg["y"]) == (1.0, 0.5)
        # the drag goes on at 40 Hz without more requests, and ends when the page stops updating it
        assert "person" in dash.status()["dragging"]
        wait_for(lambda: not dash.status()["dragging"], 3, "the unattended drag to end")
        # wide bounds across processes on a loaded machine: the loop's exact rate is RateLoop's own test
        times = [m["t"] for m in poses.messages]
        assert 0.4 <= times[-1] - times[0] <= 1.5 and 20 <= (len(times) - 1) / (times[-1] - times[0]) <= 60
        assert all(m == {**msg, "t": m["t"]} for m in poses.messages)
        code, body = dash.post("/api/pose", {"entity": "person", "x": 9.0, "y": 0.0, "end": True})
        assert body["pose"]["x"] == 3.0  # inside the walls
        assert not dash.status()["dragging"]

        code, body = dash.post("/api/press", {"button": "nope"})
        assert code == 400 and "'button'" in body["error"]
        code, body = dash.post("/api/pose", {"entity": "Not An Id", "x": 0, "y": 0})
        assert code == 400 and "entity" in body["error"]
        code, body = dash.post("/api/pose", {"entity": "person", "x": "1", "y": 0})
        assert code == 400 and "'x'" in body["error"]
        assert dash.post("/api/press", b"{not json")[0] == 400
    finally:
        stream.close()
    wait_for(lambda: dash.status()["clients"] == 0, 5, "the closed stream dropped")
    stream = Stream(dash.url)  # and the next page is served as the first was
    try:
        assert stream.next("snapshot")["client"] != snap["client"]
    finally:
        stream.close()


def test_a_page_that_goes_away_lets_go_of_the_buttons_it_holds(dash):
    buttons = Collector()
    dash.subscribe("device/button", buttons, "box")
    stream = Stream(dash.url)
    client = stream.next("snapshot")["client"]
    assert dash.post("/api/press", {"button": "reset", "pressed": True, "client": client})[0] == 200
    buttons.wait(1)
    stream.close()  # the tab closed while holding reset
    released = buttons.wait(2)[1]
    assert (released["button"], released["pressed"]) == ("reset", False)
    assert dash.post("/api/press", {"button": "approve", "pressed": True, "client": "tab"})[0] == 200
    assert dash.post("/api/release", {"client": "tab"})[1]["released"] == ["approve"]  # sendBeacon on pagehide
    assert buttons.wait(4)[3]["pressed"] is False


def test_matchers_timeline_datasets_and_missing_services(dash):
    """A stand-in matcher on the test bus (the same status/datasets replies and liveliness as the real one)."""
    status = {"id": "robot1", "service": "matcher", "robot": "robot1", "role": "active", "mode": "play",
              "datasets": 1, "frames": 400, "recording": None, "patch_switches": 3,
              "match": {"dataset": "walk-1", "frame": 120, "cost": 0.125, "patch_age_s": 0.5}}
    dash.bus.queryable(dash.bus.keys.srv("matcher", "robot1", "status"), lambda req: dict(status))
    dash.bus.queryable(dash.bus.keys.srv("matcher", "robot1", "datasets"), lambda req: {
        "datasets": [{"name": "walk-1", "features": "planar", "frames": 400, "seconds": 10.0}], "recording": None})
    token = dash.bus.alive_token("matcher", "robot1")
    stream = Stream(dash.url)
    try:
        st = stream.next("status", lambda d: "robot1" in d["matchers"] and "robot1" in d["datasets"])
        assert st["matchers"]["robot1"]["match"] == status["match"] and st["robots"] == ["robot1"]
        assert [d["name"] for d in st["datasets"]["robot1"]["datasets"]] == ["walk-1"]
        status.update(patch_switches=5, match={"dataset": "walk-1", "frame": 7, "cost": 0.5, "patch_age_s": 0.0})
        st = stream.next("status", lambda d: d["timeline"])
        assert [(e["matcher"], e["frame"], e["count"]) for e in st["timeline"]] == [("robot1", 7, 2)]

        dash.bus.publisher("mode").put({"t": time.time(), "mode": "play"})
        wait_for(lambda: dash.status()["mode"] == "play", 5, "the dashboard following the mode")
        code, body = dash.post("/api/pose", {"entity": "robot1", "x": 0, "y": 0})
        assert code == 400 and "play" in body["error"]  # in play the robot reacts; only its leader is dragged
        assert dash.post("/api/pose", {"entity": "person", "x": 0, "y": 0})[0] == 200

        token.undeclare()
        st = stream.next("status", lambda d: any(s["id"] == "robot1" and not s["alive"] for s in d["services"]))
        assert any(s["service"] == "dashboard" and s["alive"] for s in st["services"])
    finally:
        stream.close()


# -- the page, in a real browser (the `browser` fixture: tests/dashboard/conftest.py) ----------------------------
def new_page(browser):
    """A 1280×900 page and the list its uncaught errors go to (a test asserts it stays empty)."""
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    page.set_default_timeout(10_000)
    errors = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    return page, errors


def screenshot(page, name):
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / name))


def rgb(hex_colour):
    return [int(hex_colour[k:k + 2], 16) for k in (1, 3, 5)]


# The arena canvas's pixel (r, g, b) at CSS px (x, y), read in the same task as the frame's drawn state.
PIXEL = """([x, y]) => { const c = document.querySelector('#arena'), k = window.devicePixelRatio || 1;
  return Array.from(c.getContext('2d').getImageData(Math.round(x * k), Math.round(y * k), 1, 1).data).slice(0, 3); }"""


def near(pixel, hex_colour, tol=8):
    """A pixel of that colour, give or take the canvas's antialiasing."""
    return all(abs(a - b) <= tol for a, b in zip(pixel, rgb(hex_colour)))


def marker_pixel(page, entity):
    """The colour inside the marker, half a radius behind its centre (the heading line points ahead)."""
    return page.evaluate("""e => { const d = sbd.drawn.entities[e], th = sbd.poses[e].theta, r = 0.08 * %s;
      const c = document.querySelector('#arena'), k = window.devicePixelRatio || 1;
      const x = d.px - r * Math.cos(th), y = d.py + r * Math.sin(th);
      return Array.from(c.getContext('2d').getImageData(Math.round(x * k), Math.round(y * k), 1, 1).data)
        .slice(0, 3); }""" % "(sbd.toScreen(1, 0)[0] - sbd.toScreen(0, 0)[0])", entity)


def check_the_arena_reads_as_a_map(page, url):
    """Colours with a legend, trails at the pose rate, a metre scale and the axes: pixels and the drawn state."""
    # the trail of the 40 Hz mover: every point the dashboard kept (one per 0.04 s), not a few long segments
    page.wait_for_function("sbd.trails.cat.length > 1 && sbd.now - sbd.trails.cat[0][0] > 1")
    stream = Stream(url)
    try:
        kept = stream.next("snapshot")["trails"]["cat"]
    finally:
        stream.close()
    trail = page.evaluate("sbd.trails.cat")
    assert len(trail) / (trail[-1][0] - trail[0][0]) > 15, len(trail)  # about 25 a second (on a busy machine)
    drawn_t = {t for t, _, _ in trail}
    assert {t for t, _, _ in kept if trail[0][0] <= t <= trail[-1][0]} <= drawn_t
    assert page.evaluate("sbd.drawn.entities.cat.trail") >= len(trail) - 5
    # the marker is drawn in the colour its legend entry shows
    cat = page.evaluate("sbd.drawn.entities.cat")
    legend = page.locator('#legend li[data-entity="cat"]')
    assert legend.get_attribute("data-colour") == cat["colour"] and legend.get_attribute("data-state") == "live"
    swatch = legend.locator(".swatch").evaluate("el => getComputedStyle(el).backgroundColor")
    assert swatch == "rgb({}, {}, {})".format(*rgb(cat["colour"]))
    assert near(marker_pixel(page, "cat"), cat["colour"])
    assert page.locator('#legend li[data-entity="person"]').get_attribute("data-state") == "unheard"
    # the axes, 1 m long in red (x) and green (y); the scale bar 1 m long; the walls labelled in metres
    drawn = page.evaluate("sbd.drawn")
    (ox, oy), (xx, xy), (yx, yy) = drawn["axes"]["origin"], drawn["axes"]["x"], drawn["axes"]["y"]
    metre = page.evaluate("sbd.toScreen(1, 0)[0] - sbd.toScreen(0, 0)[0]")
    assert (xx - ox, xy - oy) == pytest.approx((metre, 0)) and (yx - ox, yy - oy) == pytest.approx((0, -metre))
    assert near(page.evaluate(PIXEL, [ox + metre * 0.3, oy]), drawn["axes"]["colours"][0])
    assert near(page.evaluate(PIXEL, [ox, oy - metre * 0.3]), drawn["axes"]["colours"][1])
    (sx0, sy0), (sx1, sy1) = drawn["scale"]["from"], drawn["scale"]["to"]
    assert drawn["scale"]["metres"] == 1 and sx1 - sx0 == pytest.approx(metre) and sy1 == sy0
    assert max(page.evaluate(PIXEL, [(sx0 + sx1) / 2, sy0])) < 80  # a dark bar
    assert drawn["ticks"] == [-3, -2, -1, 0, 1, 2, 3]


def drag_two_fingers(page, goals, steps=10):
    """Touches the markers of ``goals`` (entity -> (x, y) m) at once and moves them there together, through
    Chromium's own touch input (CDP ``Input.dispatchTouchEvent``: one event carries every finger)."""
    cdp = page.context.new_cdp_session(page)
    box = page.locator("#arena").bounding_box()
    starts = {e: page.evaluate("e => sbd.toScreen(sbd.markers()[e].x, sbd.markers()[e].y)", e) for e in goals}
    ends = {e: page.evaluate("([x, y]) => sbd.toScreen(x, y)", list(goal)) for e, goal in goals.items()}

    def points(k):
        return [{"x": box["x"] + starts[e][0] + (ends[e][0] - starts[e][0]) * k / steps,
                 "y": box["y"] + starts[e][1] + (ends[e][1] - starts[e][1]) * k / steps, "id": i}
                for i, e in enumerate(goals)]

    cdp.send("Input.dispatchTouchEvent", {"type": "touchStart", "touchPoints": points(0)})
    page.wait_for_function("n => Object.keys(sbd.drags).length === n", arg=len(goals))
    for k in range(1, steps + 1):  # two hands moving over about half a second
        cdp.send("Input.dispatchTouchEvent", {"type": "touchMove", "touchPoints": points(k)})
        time.sleep(0.03)
    time.sleep(0.1)  # resting, still touching: both keep being published
    cdp.send("Input.dispatchTouchEvent", {"type": "touchEnd", "touchPoints": []})
    page.wait_for_function("Object.keys(sbd.drags).length === 0")
    cdp.detach()


def test_the_page_shows_live_poses_teaches_with_buttons_and_drags_markers(spawn, buses, browser, request):
    dash = Dash(spawn, buses)
    ui, _ = spawn.service("ui-buttons", "--device", "box", "--connect", dash.endpoint)
    wait_status(dash.bus, "ui-buttons", "box")
    modes, events, person = Collector(), Collector(), Collector()
    dash.bus.subscribe("mode", modes)
    dash.bus.subscribe("ui/event", events)
    dash.bus.subscribe("pose", person, "person")
    mover = Mover(dash.bus)
    page, errors = new_page(browser)
    try:
        page.goto(dash.url)
        page.wait_for_function("window.sbd && sbd.connected && sbd.frames > 3")
        assert page.title() == "SBD dashboard"

        # live poses move on the page, with a trail
        x0 = page.wait_for_function("sbd.poses.cat && sbd.poses.cat.x").json_value()
        page.wait_for_function("x0 => Math.abs(sbd.poses.cat.x - x0) > 0.1 && sbd.trails.cat.length > 10", arg=x0)
        page.wait_for_selector('#services li[data-service="ui-buttons/box"][data-alive="true"]')
        screenshot(page, "dashboard-live.png")
        check_the_arena_reads_as_a_map(page, dash.url)

        # training: a press of the virtual box; ui-buttons changes the mode
        page.click('button[data-button="training"]')
        modes.wait(where=lambda m: m["mode"] == "record")
        page.wait_for_selector('#mode[data-mode="record"]')

        # drag the person: its poses are published at ~40 Hz, heading along the drag
        box = page.locator("#arena").bounding_box()
        sx, sy = page.evaluate("sbd.toScreen(sbd.markers().person.x, sbd.markers().person.y)")
        tx, ty = page.evaluate("sbd.toScreen(0.5, 1.2)")
        person.clear()
        page.mouse.move(box["x"] + sx, box["y"] + sy)
        page.mouse.down()
        for k in range(1, 21):  # a hand moving over about half a second
            page.mouse.move(box["x"] + sx + (tx - sx) * k / 20, box["y"] + sy + (ty - sy) * k / 20)
            time.sleep(0.025)
        time.sleep(0.2)  # resting, still held: the poses keep coming
        page.mouse.up()
        got = person.wait(12)
        time.sleep(0.1)
        got = person.messages
        span = got[-1]["t"] - got[0]["t"]
        assert span > 0.4 and len(got) / span > 25, (len(got), span)  # the dashboard publishes at 40 Hz
        start = (got[0]["x"], got[0]["y"])
        assert start == pytest.approx((-0.75, 0.0), abs=0.1)  # where the page drew the waiting puppet
        assert (got[-1]["x"], got[-1]["y"]) == pytest.approx((0.5, 1.2), abs=0.05)
        heading = math.atan2(1.2 - start[1], 0.5 - start[0])
        assert got[-1]["theta"] == pytest.approx(heading, abs=0.2)
        page.wait_for_function("sbd.poses.person && Math.abs(sbd.poses.person.x - 0.5) < 0.05")

        # two fingers at once, as on Puppet Master's tabletop: the person and the robot move together
        robot = Collector()
        dash.bus.subscribe("pose", robot, "robot1")
        person.clear()
        drag_two_fingers(page, {"person": (-1.5, 1.5), "robot1": (1.5, -1.0)})
        for got, (gx, gy) in ((person, (-1.5, 1.5)), (robot, (1.5, -1.0))):  # each reaches its finger's end
            got.wait(where=lambda m: abs(m["x"] - gx) < 0.05 and abs(m["y"] - gy) < 0.05)
        p_t, r_t = [m["t"] for m in person.messages], [m["t"] for m in robot.messages]
        overlap = min(p_t[-1], r_t[-1]) - max(p_t[0], r_t[0])
        assert overlap > 0.2 and sum(max(p_t[0], r_t[0]) <= t for t in r_t) > 5  # dragged together
        page.wait_for_function("sbd.drawn.entities.robot1 && !sbd.drawn.entities.robot1.unheard "
                               "&& Math.abs(sbd.poses.robot1.x - 1.5) < 0.05")
        robot_colour = page.evaluate("sbd.drawn.entities.robot1.colour")
        assert robot_colour != page.evaluate("sbd.drawn.entities.person.colour")
        screenshot(page, "dashboard-drag.png")

        # hold to reset, approve, undo (the chord), happy; meanwhile the mover stops: an entity that is not
        # heard any more fades out, then leaves the arena and its legend
        mover.stop()
        page.hover('button[data-button="reset"]')
        page.mouse.down()
        events.wait(where=lambda m: m["event"] == "reset", timeout=3)
        page.mouse.up()
        page.wait_for_function("sbd.drawn.entities.cat && sbd.drawn.entities.cat.alpha < 0.9")
        page.wait_for_selector('#legend li[data-entity="cat"][data-state="fading"]')
        page.click('button[data-button="approve"]')
        events.wait(where=lambda m: m["event"] == "approve")
        page.click('button[data-button="undo"]')
        events.wait(where=lambda m: m["event"] == "undo")
        page.click('button[data-button="happy"]')
        events.wait(where=lambda m: m.get("action") == "happy")

        # a service that goes away is marked missing
        ui.stop()
        page.wait_for_selector('#services li[data-service="ui-buttons/box"][data-alive="false"]')
        assert "no ui-buttons" in page.inner_text("#buttons-note")
        page.wait_for_function("!sbd.drawn.entities.cat && !document.querySelector('#legend li[data-entity=cat]')")

        # in play the robot keeps the colour it had in record
        dash.bus.publisher("mode").put({"t": time.time(), "mode": "play"})
        dash.bus.publisher("pose", "robot1").put({"t": time.time(), "x": 1.0, "y": 1.0, "theta": 0.0})
        page.wait_for_function("sbd.mode === 'play' && sbd.drawn.entities.robot1 && "
                               "Math.abs(sbd.drawn.entities.robot1.x - 1.0) < 0.01")
        assert page.evaluate("sbd.drawn.entities.robot1.colour") == robot_colour
        assert near(marker_pixel(page, "robot1"), robot_colour)

        # the dashboard restarts on the same port: the page reconnects by itself
        dash.proc.stop()
        page.wait_for_function("!sbd.connected")
        Dash(spawn, buses, port=dash.port)
        page.wait_for_function("sbd.connected && sbd.snapshots >= 2 && sbd.frames > 3")
        screenshot(page, "dashboard-reconnected.png")
        assert not errors, errors
    except BaseException:
        if request.node:
            screenshot(page, "dashboard-failure.png")
        raise
    finally:
        mover.stop()
        page.close()
