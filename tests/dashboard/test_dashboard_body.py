"""The dashboard's 3-D view of arms and humanoids: the body served as JSON, touch edges from the page, and the
drawing in a real headless Chromium (pixels that follow joints/<robot>, lit touch faces, the effector target,
clicks on a face that reach the bus as touch/<robot> edges). Screenshots go to out/test-artifacts/."""
import threading
import time

import mujoco
import pytest

from bodies import load_body
from bodies.mjcf import build_model
from common.config import ConfigError
from services.dashboard.service import load_articulated, parse_bodies
from services.dashboard.state import body_view
from support import Collector, wait_status
from test_dashboard import Dash, Stream, new_page, screenshot

SO101 = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper"]
BENT = [0.6, -0.8, 0.9, 0.4, 1.0, 0.5]


def arm_dash(spawn, buses, run_served):
    """A dashboard told ``--body arm1=so101 --body op3=op3`` (served in this process), and a test bus beside it."""
    return Dash(spawn, buses, extra=("--body", "arm1=so101", "--body", "op3=op3"), served=run_served)


class JointsStream:
    """Publishes ``joints/<robot>`` at 25 Hz with whatever positions were last ``set`` (a device's stream)."""

    def __init__(self, bus, robot, names, positions):
        self.pub = bus.publisher("joints", robot)
        self.names, self.positions = list(names), list(positions)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def set(self, positions):
        self.positions = list(positions)

    def _run(self):
        while not self._stop.wait(0.04):  # the stream is the input under test: 25 Hz
            self.pub.put({"t": time.time(), "name": self.names, "position": self.positions})

    def stop(self):
        self._stop.set()
        self._thread.join(2)


def mujoco_tcp(positions):
    """The SO-101's tool centre point for these joint angles, by MuJoCo itself."""
    model = build_model(load_body("so101"))
    data = mujoco.MjData(model)
    for name, q in zip(SO101, positions):
        data.qpos[model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)]] = q
    mujoco.mj_forward(model, data)
    return data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "tcp")].tolist()


def test_body_options_name_an_arm_or_a_humanoid():
    assert parse_bodies(["arm1=so101", "op3=op3"]) == {"arm1": "so101", "op3": "op3"}
    for bad, message in (("arm1", "expected ROBOT=NAME"), ("Arm=so101", "invalid robot 'Arm'"),
                         ("arm1=", "expected ROBOT=NAME")):
        with pytest.raises(ConfigError, match=message):
            parse_bodies([bad])
    with pytest.raises(ConfigError, match="'create' is a diff_drive body; the 3-D view draws arms and humanoids"):
        load_articulated("create", "option 'body'")
    with pytest.raises(ConfigError, match="no such body"):
        load_articulated("nope", "option 'body'")
    view = body_view(load_body("op3"))
    assert view["kind"] == "humanoid" and view["floating"] is True and len(view["joints"]) == 20
    assert [k["name"] for k in view["links"]][0] == "body_link" and view["links"][0]["parent"] == ""


@pytest.mark.slow  # spawns the service
def test_the_body_is_served_and_touches_reach_the_bus(spawn, buses, run_served):
    dash = arm_dash(spawn, buses, run_served)
    # subscribed first, and known to the dashboard before its touch is posted (CI once lost the touch of a
    # subscription declared just before the POST)
    touches = Collector()
    dash.subscribe("touch", touches, "arm1")
    code, body = dash.get("/api/body/arm1")
    so101 = load_body("so101")
    assert code == 200 and body["robot"] == "arm1" and body["name"] == "so101" and body["kind"] == "arm"
    assert body["joints"] == SO101
    assert [(k["name"], k["parent"], k["joint"]) for k in body["links"]] == [
        (k.name, k.parent, k.joint) for k in so101.links]
    assert body["links"][2]["pos"] == list(so101.links[2].pos) and body["links"][2]["quat"] == pytest.approx(
        list(so101.links[2].quat))
    assert body["tcp"] == {"link": "gripper", "pos": list(so101.tcp_pos)}
    code, reply = dash.get("/api/body/arm9")
    assert code == 404 and "arm9" in reply["error"] and "--body arm9=NAME" in reply["error"]

    # a device whose status names its body: the dashboard learns it from its poll
    dash.bus.queryable(dash.bus.keys.srv("device", "hum1", "status"),
                       lambda req: {"service": "device", "id": "hum1", "driver": "sim-humanoid", "body": "op3"})
    stream = Stream(dash.url)
    try:
        client = stream.next("snapshot")["client"]
        st = stream.next("status", lambda d: "hum1" in d.get("bodies", {}))
        assert st["bodies"] == {"arm1": "so101", "op3": "op3", "hum1": "op3"}
        assert dash.get("/api/body/hum1")[1]["kind"] == "humanoid"

        code, reply = dash.post("/api/touch", {"robot": "arm1", "sensor": "gripper/left", "pressed": True,
                                               "client": client})
        assert code == 200, reply
        msg = touches.wait(1)[0]
        assert (msg["sensor"], msg["pressed"]) == ("gripper/left", True)
        # the live frames say it is pressed (the dashboard follows touch/<robot> like any receiver)
        assert stream.next("live", lambda d: d["touch"].get("arm1") == ["gripper/left"])
        for bad, field in (({"robot": "arm1", "sensor": "gripper/inside", "pressed": True}, "'sensor'"),
                           ({"robot": "arm1", "sensor": "nolink/top", "pressed": True}, "'sensor'"),
                           ({"robot": "arm9", "sensor": "gripper/top", "pressed": True}, "'robot'"),
                           ({"robot": "arm1", "sensor": "gripper/top"}, "'pressed'")):
            code, reply = dash.post("/api/touch", bad)
            assert code == 400 and field in reply["error"], (bad, reply)
    finally:
        stream.close()  # the page went away holding the face: it is let go
    msg = touches.wait(2)[1]
    assert (msg["sensor"], msg["pressed"]) == ("gripper/left", False)
    assert len(touches.messages) == 2
    st = wait_status(dash.bus, "dashboard", "dashboard")
    assert st["touches"] == 2 and st["released"] == 1


def canvas_pixels(page):
    return page.evaluate("document.querySelector('.body3d[data-robot=\"arm1\"] canvas').toDataURL()")


def pixel(page, x, y):
    """[r, g, b, a] of the 3-D canvas at CSS pixel (x, y)."""
    return page.evaluate("""([x, y]) => {
        const c = document.querySelector('.body3d[data-robot="arm1"] canvas'), k = window.devicePixelRatio || 1;
        return Array.from(c.getContext('2d').getImageData(Math.round(x * k), Math.round(y * k), 1, 1).data);
    }""", [x, y])


def is_lit(rgba):
    return rgba[0] > 230 and 80 < rgba[1] < 140 and rgba[2] < 40  # the touch colour, #ff6d00


def next_frames(page, n=3):
    page.wait_for_function("n0 => sbd.frames >= n0", arg=page.evaluate("sbd.frames") + n)
    page.evaluate("new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)))")


@pytest.mark.slow  # spawns the service and drives a browser
def test_the_page_draws_the_arm_lights_touched_faces_and_publishes_clicks(spawn, buses, run_served, browser):
    dash = arm_dash(spawn, buses, run_served)
    joints = JointsStream(dash.bus, "arm1", SO101, [0.0] * 6)
    touch_pub, target_pub = dash.bus.publisher("touch", "arm1"), dash.bus.publisher("target", "arm1")
    touches = Collector()
    dash.subscribe("touch", touches, "arm1")
    page, errors = new_page(browser)
    try:
        page.goto(dash.url)
        page.wait_for_function("sbd.bodies.arm1 && sbd.bodies.arm1.body && sbd.bodies.arm1.faces.length > 6 "
                               "&& sbd.joints.arm1")
        assert page.is_visible("#bodies-panel") and "so101 (arm)" in page.inner_text(".body3d h3")
        # the page's kinematics are MuJoCo's (1e-6 m at the tool centre point)
        assert page.evaluate("sbd.tcp('arm1')") == pytest.approx(mujoco_tcp([0.0] * 6), abs=1e-6)
        next_frames(page)
        rest = canvas_pixels(page)

        # the joints move: the drawing follows (other pixels), the effector leaves a trail
        for k in range(1, 21):
            joints.set([b * k / 20 for b in BENT])
            time.sleep(0.04)  # a motion over 0.8 s at the stream's rate
        page.wait_for_function("p => JSON.stringify(sbd.joints.arm1.position.at(-1)) === JSON.stringify(p)",
                               arg=[round(b, 4) for b in BENT])
        assert page.evaluate("sbd.tcp('arm1')") == pytest.approx(mujoco_tcp(BENT), abs=1e-6)
        assert page.evaluate("sbd.bodies.arm1.trail.length") >= 10
        next_frames(page)
        bent = canvas_pixels(page)
        assert bent != rest

        # the current effector target is drawn
        tcp = page.evaluate("sbd.tcp('arm1')")
        target_pub.put({"t": time.time(), "kind": "effector", "position": [tcp[0], tcp[1] + 0.08, tcp[2] + 0.05]})
        page.wait_for_function("sbd.targets.arm1 && !sbd.targets.arm1.stale")
        next_frames(page)
        assert canvas_pixels(page) != bent
        screenshot(page, "dashboard-arm.png")

        # a touch edge on the bus lights its face until the release
        sensor = page.evaluate("sbd.bodies.arm1.faces.at(-1).sensor")  # the nearest face: fully in view
        cx, cy = page.evaluate("s => sbd.faceCentre('arm1', s)", sensor)
        assert page.evaluate("([x, y]) => sbd.faceAt('arm1', x, y)", [cx, cy]) == sensor
        assert not is_lit(pixel(page, cx, cy))
        touch_pub.put({"t": time.time(), "sensor": sensor, "pressed": True})
        page.wait_for_function("s => (sbd.touch.arm1 || []).includes(s)", arg=sensor)
        next_frames(page)
        assert is_lit(pixel(page, cx, cy)), pixel(page, cx, cy)
        assert sensor in page.inner_text(".body3d .touching")
        screenshot(page, "dashboard-arm-touch.png")
        touch_pub.put({"t": time.time(), "sensor": sensor, "pressed": False})
        page.wait_for_function("s => !(sbd.touch.arm1 || []).includes(s)", arg=sensor)
        next_frames(page)
        assert not is_lit(pixel(page, cx, cy))

        # press and hold that face with the mouse: touch/arm1 pressed on the way down, released on the way up
        touches.clear()
        box = page.locator('.body3d[data-robot="arm1"] canvas').bounding_box()
        page.mouse.move(box["x"] + cx, box["y"] + cy)
        page.mouse.down()
        down = touches.wait(1)[0]
        assert (down["sensor"], down["pressed"]) == (sensor, True)
        page.wait_for_function("s => (sbd.touch.arm1 || []).includes(s)", arg=sensor)  # lit while held
        time.sleep(0.3)  # the hold is the input under test: its length is the touch's
        page.mouse.up()
        up = touches.wait(2)[1]
        assert (up["sensor"], up["pressed"]) == (sensor, False) and up["t"] - down["t"] >= 0.25

        # press off the robot and drag: the view turns, nothing is touched
        yaw = page.evaluate("sbd.bodies.arm1.cam.yaw")
        assert page.evaluate("([x, y]) => sbd.faceAt('arm1', x, y)", [8, 8]) is None
        page.mouse.move(box["x"] + 8, box["y"] + 8)
        page.mouse.down()
        page.mouse.move(box["x"] + 108, box["y"] + 28, steps=5)
        page.mouse.up()
        assert page.evaluate("sbd.bodies.arm1.cam.yaw") == pytest.approx(yaw - 1.0, abs=0.05)
        next_frames(page)
        screenshot(page, "dashboard-arm-turned.png")
        assert len(touches.messages) == 2

        # a humanoid is drawn from its body as well (no joints heard: its rest pose, its trunk at start height)
        page.wait_for_function("sbd.bodies.op3 && sbd.bodies.op3.faces.length > 60")
        page.locator('.body3d[data-robot="op3"]').scroll_into_view_if_needed()
        screenshot(page, "dashboard-humanoid.png")
        assert not errors, errors
    except BaseException:
        screenshot(page, "dashboard-arm-failure.png")
        raise
    finally:
        joints.stop()
        page.close()
