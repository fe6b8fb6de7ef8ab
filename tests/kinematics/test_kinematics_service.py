"""The kinematics service alone on Zenoh: targets in, commands out; gating by mode; stale inputs → one stop.
Served in this process (``run_served``, or ``serve`` where a test needs to reach the inputs' ages), and once as a
process (``sbd run kinematics``: the stale inputs across processes)."""
import math
import time

import msgpack
import pytest

from common.config import parse
from services.kinematics.service import KinematicsOptions, KinematicsService
from support import Collector, wait_for, wait_status


def planar_target(**over):
    msg = {"t": time.time(), "kind": "planar", "leader": "person", "rel": [-1.2, 0.0, 0.0],
           "delta": [0.01, 0.0, 0.02], "dt": 0.025, "dataset": "d1", "frame": 5, "cost": 0.1}
    msg.update(over)
    return msg


class Rig:
    def __init__(self, bus, robot="r1", model="create"):
        self.bus = bus
        self.mode = bus.publisher("mode")
        self.target = bus.publisher("target", robot)
        self.own_pose = bus.publisher("pose", robot)
        self.own_joints = bus.publisher("joints", robot)
        self.leader = bus.publisher("pose", "person")
        self.cmds = Collector()
        bus.subscribe("cmd", self.cmds, robot)
        wait_for(lambda: self.target.matched and self.mode.matched, 10, "kinematics subscribed")

    def set_mode(self, mode):
        self.mode.put({"t": time.time(), "mode": mode})
        wait_for(lambda: wait_status(self.bus, "kinematics", "r1")["mode"] == mode, 5, f"mode {mode}")

    def poses(self, robot=(0.0, 0.0, 0.0), leader=(1.0, 0.0, math.pi)):
        self.own_pose.put({"t": time.time(), "x": robot[0], "y": robot[1], "theta": robot[2]})
        self.leader.put({"t": time.time(), "x": leader[0], "y": leader[1], "theta": leader[2]})


ARGV = ("kinematics", "--robot", "r1", "--model", "create", "--leader", "person")


@pytest.fixture
def create_rig(run_served, buses):
    """The create kinematics served in this process (``run_served``), a test bus beside it."""
    _, endpoint = run_served(*ARGV)
    bus = buses([endpoint])
    wait_status(bus, "kinematics", "r1")
    return Rig(bus)


@pytest.fixture
def create_process_rig(spawn, buses):
    """The create kinematics as ``sbd run kinematics``, a test bus beside it."""
    proc, endpoint = spawn.service(*ARGV)
    bus = buses([endpoint])
    wait_status(bus, "kinematics", "r1")
    return Rig(bus)


def feed(rig, commands: int = 1) -> int:
    """Poses and targets, as a tracker and a matcher send them, until ``commands`` commands in all have come (a
    target may overtake the pose sent just before it: separate streams); returns how many of each were sent."""
    sent = 0
    deadline = time.monotonic() + 5
    while len(rig.cmds.messages) < commands and time.monotonic() < deadline:
        rig.poses()
        rig.target.put(planar_target())
        sent += 1
        time.sleep(0.025)
    rig.cmds.wait(commands)
    return sent


@pytest.mark.slow
def test_targets_become_drive_commands_only_in_play(create_rig):
    rig = create_rig
    rig.poses()
    rig.target.put(planar_target())
    wait_for(lambda: wait_status(rig.bus, "kinematics", "r1")["gated"] == 1, 5, "a gated target in idle")
    rig.set_mode("play")
    feed(rig, 5)
    cmds = rig.cmds.wait(5)
    assert all(c["kind"] == "drive" for c in cmds)
    assert all(abs(c["v"]) <= 0.5 + 1e-9 for c in cmds)
    # the leader is 1 m ahead facing us and rel says 1.2 m behind it: the robot should back off or hold,
    # never charge forward fast; the texture delta turns left
    assert cmds[-1]["omega"] > 0
    rig.cmds.clear()
    rig.set_mode("record")
    stop = rig.cmds.wait(1)[0]
    assert stop["kind"] == "stop"  # one stop on leaving play
    rig.poses()
    rig.target.put(planar_target())
    wait_for(lambda: wait_status(rig.bus, "kinematics", "r1")["gated"] == 2, 5, "gated in record")
    assert len(rig.cmds.messages) == 1


def check_one_stop_then_silence_then_drive(rig, sent: int) -> None:
    """Two targets after the poses went stale: one stop in all; then fresh inputs drive again."""
    rig.target.put(planar_target())
    rig.target.put(planar_target())
    wait_for(lambda: wait_status(rig.bus, "kinematics", "r1")["targets"] == sent + 2, 5, "two more targets")
    # a target is counted before its command is put: wait for the stop to reach us, not only for the count
    wait_for(lambda: any(c["kind"] == "stop" for c in rig.cmds.messages), 5, "the stop")
    kinds = [c["kind"] for c in rig.cmds.messages]
    assert kinds[-1] == "stop" and kinds.count("stop") == 1 and set(kinds[:-1]) == {"drive"}
    before = len(kinds)
    feed(rig, before + 1)
    assert rig.cmds.messages[before]["kind"] == "drive"


def test_stale_inputs_give_one_stop_then_silence(serve, buses):
    svc = KinematicsService(parse(KinematicsOptions, ["--robot", "r1", "--model", "create", "--leader", "person"]))
    rig = Rig(buses([serve(svc).endpoint]))
    rig.set_mode("play")
    sent = feed(rig)
    own, leader = svc.own, svc._leaders["person"]
    wait_for(lambda: own.count == leader.count == sent, 5, "every pose received")
    # age the poses past --stale without waiting for it: staleness is measured from their receive times
    own.received -= 1.0
    leader.received -= 1.0
    check_one_stop_then_silence_then_drive(rig, sent)


@pytest.mark.slow
def test_stale_inputs_give_one_stop_then_silence_across_processes(create_process_rig):
    rig = create_process_rig
    rig.set_mode("play")
    sent = feed(rig)
    wait_for(lambda: wait_status(rig.bus, "kinematics", "r1")["targets"] == sent, 5, "the targets seen")
    time.sleep(0.35)  # the poses age past the 0.2 s staleness limit: this wait is the condition under test
    check_one_stop_then_silence_then_drive(rig, sent)


@pytest.mark.slow
def test_targets_that_stop_coming_stop_the_robot(create_rig):
    rig = create_rig
    rig.set_mode("play")
    feed(rig)
    assert rig.cmds.messages[0]["kind"] == "drive"
    # no more targets (the matcher died): the watch in the loop sends one stop
    assert rig.cmds.wait(2, timeout=2)[-1]["kind"] == "stop"


@pytest.mark.slow
def test_malformed_targets_are_counted_and_ignored(create_rig):
    rig = create_rig
    rig.set_mode("play")
    rig.poses()
    key = rig.bus.keys.target("r1")
    bad = [b"\xc1", msgpack.packb(planar_target(rel=[1, 2])), msgpack.packb(planar_target(dt=float("inf"))),
           msgpack.packb(planar_target(kind="joints")), msgpack.packb({"t": 1.0})]
    for data in bad:
        rig.bus.session.put(key, data)
    status = wait_for(lambda: (s := wait_status(rig.bus, "kinematics", "r1"))["rejected"].get(key) == len(bad) and s,
                      5, "all rejected")
    assert status["commands"] == 0 and rig.cmds.messages == []


@pytest.mark.slow
def test_joints_model_applies_the_80_150_rule(run_served, buses):
    _, endpoint = run_served("kinematics", "--robot", "r1", "--model", "joints")
    bus = buses([endpoint])
    wait_status(bus, "kinematics", "r1")
    rig = Rig(bus)
    rig.set_mode("play")
    names = ["head_tilt", "body_roll", "body_pan", "body_tilt"]
    rig.own_joints.put({"t": time.time(), "name": names, "position": [0.0, 0.0, 0.0, 0.0]})
    wait_for(lambda: wait_status(bus, "kinematics", "r1")["rates"] is not None)
    target = {"t": time.time(), "kind": "joints", "name": names, "position": [0.2, -0.2, 0.0, 0.0],
              "delta": [0.01, 0.01, 0.01, 0.0], "dt": 0.025, "dataset": "d", "frame": 1, "cost": 0.0}
    rig.target.put(target)
    (cmd,) = rig.cmds.wait(1)
    assert cmd["kind"] == "joints" and cmd["name"] == names
    # toward the target position: ×1.5; away: ×0.8; at the target (pan at 0, target 0): away → ×0.8
    assert cmd["position"] == pytest.approx([0.015, 0.008, 0.008, 0.0])
