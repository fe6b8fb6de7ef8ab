"""The kinematics service with the arm model alone on Zenoh: an effector target in, joints commands out at the
service's rate, named as the body's joints and within their ranges; the arm's joints fed back as a device
would, it reaches the target and says so in status; bad targets rejected with nothing commanded; gated by mode.
Served in this process; one ``slow`` test starts it as ``sbd run kinematics --model arm --body so101``."""
from __future__ import annotations

import threading
import time

import numpy as np
import pytest

from bodies import load_body
from common.config import ConfigError, parse
from services.kinematics.arm import ArmModel, ArmProfile
from services.kinematics.service import KinematicsOptions, KinematicsService
from support import Collector, wait_for, wait_status

SO101 = load_body("so101")
NAMES = list(SO101.names)
START = [0.0, -0.5, 0.5, 0.5, 0.0, 0.0]
LOWER = np.array([j.lower for j in SO101.joints])
UPPER = np.array([j.upper for j in SO101.joints])


class Echo:
    """Stands in for the arm device: publishes ``joints/r1`` at 50 Hz, each time the last commanded positions
    (a perfect servo), so the kinematics sees its commands obeyed."""

    def __init__(self, bus, start) -> None:
        self.pub = bus.publisher("joints", "r1")
        self.position = list(start)
        self.lock = threading.Lock()
        self.done = threading.Event()
        bus.subscribe("cmd", self._on_cmd, "r1")
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _on_cmd(self, key: str, cmd: dict) -> None:
        if cmd["kind"] == "joints":
            with self.lock:
                goals = dict(zip(cmd["name"], cmd["position"]))
                self.position = [goals.get(n, p) for n, p in zip(NAMES, self.position)]

    def _run(self) -> None:
        while not self.done.wait(0.02):
            with self.lock:
                self.pub.put({"t": time.time(), "name": NAMES, "position": list(self.position)})

    def close(self) -> None:
        self.done.set()
        self.thread.join(2)


@pytest.fixture
def arm_rig(serve, buses):
    svc = KinematicsService(parse(KinematicsOptions, ["--robot", "r1", "--model", "arm", "--body", "so101"]))
    bus = buses([serve(svc).endpoint])
    cmds = Collector()
    bus.subscribe("cmd", cmds, "r1")
    mode, target = bus.publisher("mode"), bus.publisher("target", "r1")
    wait_for(lambda: mode.matched and target.matched, 10, "kinematics subscribed")
    echo = Echo(bus, START)
    yield svc, bus, mode, target, cmds
    echo.close()


def status(bus) -> dict:
    return wait_status(bus, "kinematics", "r1")


def set_mode(bus, mode_pub, mode: str) -> None:
    mode_pub.put({"t": time.time(), "mode": mode})
    wait_for(lambda: status(bus)["mode"] == mode, 5, f"mode {mode}")


def test_an_effector_target_becomes_joints_commands_that_reach_it(arm_rig):
    svc, bus, mode, target, cmds = arm_rig
    model = ArmModel(ArmProfile())
    goal_q = np.array(START) + np.array([0.4, 0.3, -0.3, 0.2, 0.0, 0.0])
    goal = model.fk(goal_q)[0].tolist()
    target.put({"t": time.time(), "kind": "effector", "position": goal, "gripper": 1.0})
    wait_for(lambda: status(bus)["gated"] == 1, 5, "a gated target in idle")
    assert cmds.messages == []
    set_mode(bus, mode, "play")
    target.put({"t": time.time(), "kind": "effector", "position": goal, "gripper": 1.0, "cause_t": 1.5})
    g = NAMES.index("gripper")
    wait_for(lambda: status(bus)["distance_m"] < 1e-4 and cmds.messages[-1:] != []
             and cmds.messages[-1]["position"][g] == UPPER[g], 5,
             "the target reached, the gripper open")
    got = cmds.messages
    assert all(c["kind"] == "joints" and c["name"] == NAMES for c in got)
    positions = np.array([c["position"] for c in got])
    assert np.all(positions >= LOWER - 1e-12) and np.all(positions <= UPPER + 1e-12)
    # the commands come at the service's rate (40 Hz), not once per target
    stamps = np.array([c["t"] for c in got])
    assert 0.015 < float(np.median(np.diff(stamps))) < 0.04
    assert got[-1]["cause_t"] == 1.5
    # the commanded pose puts the TCP on the target; the gripper went to its upper end
    assert np.linalg.norm(model.fk(positions[-1])[0] - goal) < 1e-4
    assert positions[-1][g] == pytest.approx(UPPER[g])
    st = status(bus)
    assert st["unreachable"] is False and st["model"] == "arm" and st["profile"] == "so101"


def test_unreachable_flagged_bad_targets_rejected_and_leaving_play_stops(arm_rig):
    svc, bus, mode, target, cmds = arm_rig
    set_mode(bus, mode, "play")
    target.put({"t": time.time(), "kind": "effector", "position": [0.0, 0.0, 2.0]})
    wait_for(lambda: status(bus)["unreachable"], 10, "the unreachable target flagged")
    assert status(bus)["distance_m"] > 1.0
    # a target of a kind the arm does not take: dropped whole, counted; the goal before it holds
    unusable = status(bus)["unusable"]
    target.put({"t": time.time(), "kind": "planar", "leader": "p", "rel": [0.0, 0.0, 0.0],
                "delta": [0.0, 0.0, 0.0], "dt": 0.025, "dataset": "d", "frame": 1})
    wait_for(lambda: status(bus)["unusable"] == unusable + 1, 5, "the planar target refused")
    assert status(bus)["unreachable"]
    n = len(cmds.messages)
    set_mode(bus, mode, "idle")
    # a tick's joints command already on its way may land before the stop
    cmds.wait(where=lambda m: m["kind"] == "stop")
    assert cmds.messages[-1]["kind"] == "stop"
    commands = status(bus)["commands"]
    time.sleep(0.2)  # idle: no more commands come; the wait is the condition under test
    assert status(bus)["commands"] == commands


def test_body_and_profile_are_one_option():
    with pytest.raises(ConfigError, match="--profile is the older name of --body"):
        KinematicsService(parse(KinematicsOptions, ["--model", "arm", "--body", "so101", "--profile", "op3"]))
    with pytest.raises(ConfigError, match="option 'body': 'op3' is a humanoid body, but --model arm drives a arm"):
        KinematicsService(parse(KinematicsOptions, ["--model", "arm", "--body", "op3"]))
    svc = KinematicsService(parse(KinematicsOptions, ["--model", "humanoid"]))
    assert svc.model.profile.name == "op3"


@pytest.mark.slow
def test_sbd_run_kinematics_model_arm_body_so101(spawn, buses):
    proc, endpoint = spawn.service("kinematics", "--robot", "arm1", "--model", "arm", "--body", "so101")
    bus = buses([endpoint])
    st = wait_status(bus, "kinematics", "arm1")
    assert st["model"] == "arm" and st["profile"] == "so101" and st["solves"] == 0
    cmds = Collector()
    bus.subscribe("cmd", cmds, "arm1")
    mode, target, joints = bus.publisher("mode"), bus.publisher("target", "arm1"), bus.publisher("joints", "arm1")
    wait_for(lambda: mode.matched and target.matched and joints.matched, 10, "kinematics subscribed")
    mode.put({"t": time.time(), "mode": "play"})
    wait_for(lambda: wait_status(bus, "kinematics", "arm1")["mode"] == "play", 5, "play")
    target.put({"t": time.time(), "kind": "effector", "position": [0.25, 0.05, 0.15]})
    deadline = time.monotonic() + 5
    while not cmds.messages and time.monotonic() < deadline:
        joints.put({"t": time.time(), "name": NAMES, "position": START})
        time.sleep(0.02)
    cmd = cmds.wait(1)[0]
    assert cmd["kind"] == "joints" and cmd["name"] == NAMES
