"""The Koch v1.1 arm profile (``profiles/koch_arm.toml``): the so101 body's joints on six X-series servos, and the
device service driving them through the emulator on a real pseudo-terminal."""
from __future__ import annotations

import math
import time

import pytest

from bodies import load_body
from services.devices.dynamixel.emulator import DynamixelEmulator
from services.devices.dynamixel.profile import ProfileError, load_profile, parse_profile
from support import Collector, wait_for, wait_status

IDS = [1, 2, 3, 4, 5, 6]
NAMES = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper"]
# Written out here, not taken from control_tables: the test checks the service's arithmetic against the e-Manual.
RAD_PER_TICK = 2 * math.pi / 4096
CENTRE = 2048
SPEED_UNIT = 0.229 * 2 * math.pi / 60  # rad/s per profile velocity unit
# bodies/so101.toml's ranges, written out for the same reason
RANGES = {"shoulder_pan": (-1.91986, 1.91986), "shoulder_lift": (-1.74533, 1.74533), "elbow_flex": (-1.69, 1.45),
          "wrist_flex": (-1.658063, 1.658063), "wrist_roll": (-2.7438473, 2.8412063),
          "gripper": (-0.174533, 1.7453292)}


def goal_ticks(name: str, rad: float) -> int:
    lower, upper = RANGES[name]
    return round(CENTRE + min(max(rad, lower), upper) / RAD_PER_TICK)  # offset 0, direction +1


def test_the_koch_profile_is_the_so101_chain_with_the_bodys_limits():
    profile = load_profile("koch_arm")
    body = load_body("so101")
    assert profile.names == NAMES == list(body.names)
    assert profile.ids == IDS and profile.model == "XL430-W250"
    for j in profile.joints:
        assert (j.offset, j.direction) == (0.0, 1)  # uncalibrated, as documented in the file
        assert (j.lower, j.upper) == RANGES[j.name]
        assert j.max_speed == body.joint(j.name).max_speed == 4.0
    # a row's own limits (what `sbd calibrate dynamixel` measured) win over the body's
    mine = parse_profile({"body": "so101", "joints": [{"name": "gripper", "id": 6, "lower": 0.0, "upper": 1.0}]})
    assert (mine.joints[0].lower, mine.joints[0].upper, mine.joints[0].max_speed) == (0.0, 1.0, 4.0)
    with pytest.raises(ProfileError, match="'elbow' is not a joint of body 'so101'"):
        parse_profile({"body": "so101", "joints": [{"name": "elbow", "id": 3}]})
    with pytest.raises(ProfileError, match="'create' is a diff_drive body, not one with servo joints"):
        parse_profile({"body": "create", "joints": [{"name": "a", "id": 1}]})


@pytest.mark.slow  # spawns the service
def test_the_device_with_the_koch_profile_obeys_so101_joints_and_rejects_an_unknown_joint(spawn, buses):
    # the gripper servo's own Max Position Limit is below the body's upper gripper limit
    gripper_top = CENTRE + 400
    with DynamixelEmulator(2, {i: "XL430-W250" for i in IDS}, limits={6: (0, gripper_top)}) as emu:
        proc, endpoint = spawn.service("device", "--driver", "dynamixel", "--robot", "arm1", "--port", emu.port,
                                       "--protocol", "2", "--role", "follower", "--profile", "koch_arm")
        bus = buses([endpoint])
        wait_status(bus, "device", "arm1")
        joints = Collector()
        bus.subscribe("joints", joints, "arm1")
        cmd, mode = bus.publisher("cmd", "arm1"), bus.publisher("mode")
        wait_for(lambda: cmd.matched and mode.matched, 5, "the service subscribed to cmd/arm1 and mode")
        assert joints.wait(1)[-1]["name"] == NAMES  # the body's joint names, in the body's order
        mode.put({"t": time.time(), "mode": "play"})
        wait_for(lambda: wait_status(bus, "device", "arm1")["mode"] == "play", 5, "mode play")

        # an unknown joint: the whole command is rejected, nothing engages or moves
        goals = [emu.register(i, "goal_position") for i in IDS]
        for _ in range(3):
            cmd.put({"t": time.time(), "kind": "joints", "name": ["shoulder_pan", "elbow"], "position": [0.5, 0.5]})
            joints.wait(len(joints.messages) + 2)
        st = wait_for(lambda: (x := wait_status(bus, "device", "arm1"))["rejected_joints"] == 3 and x, 5,
                      "three commands counted as rejected")
        assert st["commands"] == 0 and st["limp"] is True
        assert [emu.register(i, "torque_enable") for i in IDS] == [0] * 6
        assert [emu.register(i, "goal_position") for i in IDS] == goals

        # shoulder_lift and wrist_roll past the body's range, the gripper past its servo's own limit
        wanted = [0.5, -2.0, 1.0, -0.3, 3.0, 1.2]
        velocity = [1.0, 1.0, 1.0, 1.0, 1.0, 9.0]  # the gripper past the body's max_speed 4.0
        expected = [goal_ticks(n, p) for n, p in zip(NAMES, wanted)]
        expected[5] = gripper_top
        assert expected[:5] == [2374, 910, 2700, 1852, 3900]  # by hand: 2048 + rad · 4096 / 2π, clamped

        def reached() -> bool:
            cmd.put({"t": time.time(), "kind": "joints", "name": NAMES, "position": wanted, "velocity": velocity})
            return [emu.register(i, "goal_position") for i in IDS] == expected

        wait_for(reached, 5, f"goal positions {expected}", interval=0.05)  # 20 Hz commands, as a planner sends
        assert [emu.register(i, "torque_enable") for i in IDS] == [1] * 6
        assert [emu.register(i, "profile_velocity") for i in IDS] == [round(v / SPEED_UNIT)
                                                                      for v in (1.0,) * 5 + (4.0,)]
        st = wait_status(bus, "device", "arm1")
        assert st["limp"] is False and st["engaged"] == IDS and st["clamped"] >= 3
        assert emu.faults == []
