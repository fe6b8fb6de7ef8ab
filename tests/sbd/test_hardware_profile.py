"""compose.yaml's hardware profile against the emulators: the Create 2 emulator on a pseudo-terminal, the teaching
box's emulator, and a synthetic camera video with ArUco markers (the person's shoes, the robot, the teacher's
broomstick robot) on a calibrated floor. ``sbd up --check`` opens them and finds the graph whole (and names what
the profile used to lack); ``sbd up --profile hardware`` with the file's exact commands, the devices mapped to
the emulators as ``--device HOST:CONTAINER``, records a demonstration pressed on the box and drives the Create in
play."""
from __future__ import annotations

import io
import itertools
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from common.bus import Bus, BusConfig
from sbd import check, compose, graph, up
from services.devices.arduino.emulator import ArduinoEmulator
from services.devices.create.emulator import CreateEmulator
from services.tracker import synthetic
from services.tracker.calibrate import camera_main
from support import REPO, Collector, free_port, wait_for

COMPOSE = REPO / "compose.yaml"
DICT = "DICT_4X4_50"
SIZE, FOCAL = (480, 360), 450.0
REFS = {0: (0.1, 0.1), 1: (1.9, 0.1), 2: (1.9, 1.4), 3: (0.1, 1.4)}  # reference markers on the floor (m)
SHOES, ROBOT, BROOM = (7, 8), 12, 20  # graph.MARKERS
FPS = 10.0
RADIUS, SPEED, CENTRE = 0.4, 0.3, (0.9, 0.8)  # the person walks a circle; the broom follows 1.5 s behind
ROBOT_POSE = (1.75, 0.35, 2.0)


def person(t: float) -> tuple[float, float, float]:
    a = SPEED * t / RADIUS
    return CENTRE[0] + RADIUS * math.cos(a), CENTRE[1] + RADIUS * math.sin(a), a + math.pi / 2


def frames(n: int):
    """``n`` frames of the scene at ``FPS`` (the walk repeats after one lap)."""
    cam = synthetic.look_at_camera((1.0, -0.9, 1.9), (1.0, 0.8, 0.0), SIZE, FOCAL)
    floor = synthetic.floor_image(cam.size)
    for i, (x, y) in REFS.items():
        synthetic.draw_marker(floor, cam, DICT, i, (x, y, 0.0), side=0.14)
    lap = int(round(2 * math.pi * RADIUS / SPEED * FPS))
    cache: dict[int, object] = {}
    for k in range(n):
        if k % lap not in cache:
            t = (k % lap) / FPS
            frame = floor.copy()
            x, y, th = person(t)
            dx, dy = -math.sin(th) * 0.1, math.cos(th) * 0.1
            synthetic.draw_marker(frame, cam, DICT, SHOES[0], (x + dx, y + dy, th), side=0.12)
            synthetic.draw_marker(frame, cam, DICT, SHOES[1], (x - dx, y - dy, th), side=0.12)
            synthetic.draw_marker(frame, cam, DICT, BROOM, person(t - 1.5), side=0.14)
            synthetic.draw_marker(frame, cam, DICT, ROBOT, ROBOT_POSE, side=0.14)
            cache[k % lap] = frame
        yield cache[k % lap]


def lab(tmp: Path, seconds: float) -> Path:
    """A lab folder: the camera's video and ``data/floor.json`` made from it by ``sbd calibrate camera``."""
    video = tmp / "camera.avi"
    synthetic.write_video(video, frames(int(seconds * FPS)), FPS)
    (tmp / "data").mkdir()
    refs = [f"{i}:{x},{y}" for i, (x, y) in REFS.items()]
    assert camera_main(["--image", str(video), "--reference", *refs, "--out", str(tmp / graph.CALIBRATION)]) == 0
    return video


@pytest.fixture
def emulators():
    create = CreateEmulator()
    box = ArduinoEmulator()
    try:
        yield create, box
    finally:
        box.close()
        create.close()


def devices(create: CreateEmulator, box: ArduinoEmulator, video: Path) -> list[str]:
    """``sbd up --device`` for each device of the hardware profile: the emulators and the video."""
    return [f"{create.port}:{graph.CREATE_PORT}", f"{box.port}:{graph.BOX_PORT}", f"{video}:{graph.CAMERA}"]


def test_the_hardware_profile_is_the_whole_graph_on_one_body():
    specs = {s.name: s for s in compose.select(compose.load(COMPOSE), ["hardware"])}
    assert {"camera", "create", "create-kinematics", "buttons", "matcher", "ui", "dashboard"} <= set(specs)
    assert "robot" not in specs and "walker" not in specs and "kinematics" not in specs
    findings: list[check.Finding] = []
    built = check.build(specs.values(), findings)
    check.check_graph(built, findings)
    assert not [f for f in findings if f.level != check.OK], findings
    assert [f.text for f in findings] == ["robot1's device and kinematics read one body, create2"]


def test_check_names_what_the_old_hardware_profile_lacked(tmp_path):
    """The profile as it was: no pose source, the kinematics on the Create's body and the device on the Create
    2's; and devices that are not plugged in."""
    f = tmp_path / "compose.yaml"
    f.write_text("""services:
  router: {command: sbd router --listen tcp/0.0.0.0:7447}
  create:
    profiles: [hardware]
    devices: ["/dev/ttyUSB0:/dev/ttyUSB0"]
    command: sbd run device --driver create --robot robot1 --port /dev/ttyUSB0 --profile create2
  matcher: {profiles: [hardware], command: sbd run matcher --robot robot1 --leader person --teacher broom}
  kinematics: {profiles: [hardware], command: sbd run kinematics --robot robot1 --model create --leader person}
""")
    specs = up.local_specs(compose.select(compose.load(f), ["hardware"]), [f"{tmp_path}/none:/dev/ttyUSB0"], None)
    findings = check.run(specs)
    text = "\n".join(f.line() for f in findings)
    assert f"MISSING  create: {tmp_path}/none not found" in text
    for entity in ("person", "robot1", "broom"):
        assert f"nobody publishes pose/{entity}" in text
    assert "FAIL     kinematics: body create, but create drives robot1 as create2" in text
    out = io.StringIO()
    assert check.report(findings, out) == 1 and "failed" in out.getvalue()
    with pytest.raises(compose.ComposeError, match="/dev/ttyUSB7"):
        up.local_specs(compose.select(compose.load(f), ["hardware"]), ["/tmp/x:/dev/ttyUSB7"], None)


def test_check_opens_the_emulated_devices_and_sees_the_markers(tmp_path, emulators, monkeypatch):
    create, box = emulators
    video = lab(tmp_path, 1.0)
    monkeypatch.chdir(tmp_path)  # data/floor.json, as sbd up runs in the lab's folder
    specs = up.local_specs(compose.select(compose.load(COMPOSE), ["hardware"]), devices(create, box, video),
                           "127.0.0.1:0")
    findings = check.run(specs)
    lines = [f.line() for f in findings]
    assert check.report(findings, io.StringIO()) == 0, lines
    text = "\n".join(lines)
    assert f"ok       create: Create on {create.port} opens and answers" in text
    assert f"ok       buttons: arduino on {box.port} opens and answers" in text
    assert "ok       camera: camera " + str(video) + " gives 480x360 frames, calibrated (homography" in text
    for entity, ids in (("person", "7+8"), ("robot1", "12"), ("broom", "20")):
        assert f"ok       camera: {entity}: marker {ids} in view" in text
    assert create.mode == "passive"  # closed again: Start, Passive (the robot charges)


def test_check_fails_a_silent_robot_and_a_camera_of_another_size(tmp_path, emulators, monkeypatch):
    """A port where no Create answers, and a camera whose frames are not the size the floor was calibrated
    for: each a FAIL that says why."""
    _, box = emulators
    lab(tmp_path, 0.5)  # data/floor.json for 480x360
    other = tmp_path / "other.avi"
    synthetic.write_video(other, [synthetic.floor_image((320, 240))] * 3, FPS)
    master, slave = os.openpty()  # a serial port with nothing behind it
    silent = os.ttyname(slave)
    try:
        monkeypatch.chdir(tmp_path)
        specs = up.local_specs(compose.select(compose.load(COMPOSE), ["hardware"]),
                               [f"{silent}:{graph.CREATE_PORT}", f"{box.port}:{graph.BOX_PORT}",
                                f"{other}:{graph.CAMERA}"], "127.0.0.1:0")
        findings = check.run(specs)
    finally:
        os.close(master)
        os.close(slave)
    text = "\n".join(f.line() for f in findings)
    assert f"FAIL     create: create on {silent}: no stream frames" in text
    assert "gives 320x240 frames, but data/floor.json was made for 480x360: calibrate again" in text
    assert check.report(findings, io.StringIO()) == 1


@pytest.mark.slow  # sbd up: a router and seven services as processes
def test_sbd_up_hardware_profile_drives_the_emulated_create_in_play(tmp_path, emulators):
    """The exact commands of the hardware profile, localised by ``sbd up``: the camera's poses reach the
    matcher, the box's training button records the broom's demonstration and then plays, and the kinematics'
    drive commands reach the Create over its serial port."""
    create, box = emulators
    video = lab(tmp_path, 40.0)
    port = free_port()
    args = [sys.executable, "-m", "sbd", "up", "--profile", "hardware", "--port", str(port), "--http",
            "127.0.0.1:0", *itertools.chain.from_iterable(("--device", d) for d in devices(create, box, video))]
    proc = subprocess.Popen(args, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
    reader.start()
    bus = Bus(BusConfig(mode="client", connect=[f"tcp/127.0.0.1:{port}"]))
    try:
        poses, modes = Collector(), Collector()
        bus.subscribe("pose", poses, "*")
        bus.subscribe("mode", modes)

        def seen() -> set[str]:
            return {key.rsplit("/", 1)[1] for _, key, _ in list(poses.items)}

        wait_for(lambda: {"person", "robot1", "broom"} <= seen() or proc.poll() is not None, 40,
                 "the camera's poses")
        assert proc.poll() is None, "".join(lines)

        def matcher() -> dict:
            replies = bus.query("sbd/default/srv/matcher/robot1/status", timeout=1.0)
            return replies[0][1] if replies and replies[0][0] else {}

        wait_for(lambda: box.host_connected and matcher(), 30, "the box opened and the matcher up")
        assert create.wheel_speeds == (0.0, 0.0)
        box.tap("training")
        modes.wait(1, timeout=10, where=lambda m: m["mode"] == "record")
        wait_for(lambda: ((matcher().get("recording") or {}).get("frames") or 0) >= 120, 20, "3 s recorded")
        box.tap("training")
        modes.wait(1, timeout=10, where=lambda m: m["mode"] == "play")
        # in play the kinematics steers by the camera's poses and drives the Create over its serial port
        wait_for(lambda: create.wheel_speeds != (0.0, 0.0), 20, "the Create's wheels turning")
        assert any("dashboard at http://127.0.0.1:" in line for line in lines)
        proc.send_signal(signal.SIGINT)
        assert proc.wait(20) == 0
        reader.join(5)
        assert not [line for line in lines if "Traceback" in line], "".join(lines)
    finally:
        bus.close()
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        print("".join(lines[-80:]))
