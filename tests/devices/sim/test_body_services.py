"""sim-arm and sim-humanoid alone on Zenoh (served in this process on a real peer bus; the last tests start them
with ``sbd run``), driven through cmd/<robot> as a real device would be."""
import time

import pytest

from sbd.registry import options_for
from support import Collector, wait_for, wait_status

ARM = ["shoulder_pan", "shoulder_lift", "elbow_flex", "wrist_flex", "wrist_roll", "gripper"]


class Device:
    """A served device and the test's side of the bus: collectors of its streams, a cmd publisher."""

    def __init__(self, serve, buses, *argv: str) -> None:
        cls, options = options_for("device", list(argv))
        self.service = cls(options)
        self.robot = options.robot
        served = serve(self.service)
        self.bus = buses([served.endpoint])
        wait_status(self.bus, "device", self.robot)
        self.joints, self.state, self.touch = Collector(), Collector(), Collector()
        self.bus.subscribe("joints", self.joints, self.robot)
        self.bus.subscribe("state", self.state, self.robot)
        self.bus.subscribe("touch", self.touch, self.robot)
        self.cmd = self.bus.publisher("cmd", self.robot)
        self.mode = self.bus.publisher("mode")
        wait_for(lambda: self.cmd.matched and self.mode.matched, 5, "the device subscribed to cmd and mode")
        self.joints.wait(2)
        self.state.wait(1)

    def status(self) -> dict:
        return wait_status(self.bus, "device", self.robot)

    def position(self, name: str) -> float:
        last = self.joints.messages[-1]
        return last["position"][last["name"].index(name)]

    def command(self, positions: dict, seconds: float = 0.0, rate: float = 20.0) -> float:
        """Send a joints command (repeated at ``rate`` for ``seconds``, as a kinematics does); returns the wall
        time of the last one."""
        end = time.monotonic() + seconds
        while True:
            last = time.time()
            self.cmd.put({"t": last, "kind": "joints", "name": list(positions), "position": list(positions.values())})
            if time.monotonic() >= end:
                return last
            time.sleep(1.0 / rate)  # the command stream's own rhythm

    def after(self, t: float, n: int = 1, timeout: float = 5.0) -> list[dict]:
        """The joints messages stamped after wall time ``t``, once ``n`` of them have arrived."""
        return self.joints.wait(n, timeout, where=lambda m: m["t"] > t)

    def poke(self, sensor: str, seconds: float) -> dict:
        [(key, reply)] = self.bus.query(self.bus.keys.srv("device", self.robot, "poke"),
                                        {"sensor": sensor, "seconds": seconds})
        return reply


@pytest.fixture
def arm(serve, buses):
    return Device(serve, buses, "--driver", "sim-arm", "--robot", "arm1")


@pytest.fixture
def humanoid(serve, buses):
    return Device(serve, buses, "--driver", "sim-humanoid", "--robot", "op3")


def test_arm_publishes_joints_at_over_40_hz_and_state_with_its_effector(arm):
    t0 = arm.joints.messages[-1]["t"]
    got = [m for m in arm.after(t0, 60) if m["t"] <= t0 + 1.0]
    assert len(got) >= 40 and got[-1]["name"] == ARM and len(got[-1]["velocity"]) == len(ARM)
    state = arm.state.messages[-1]
    assert state["ok"] is True and len(state["effector"]) == 3 and "orientation" not in state
    assert 0.3 < state["effector"][0] < 0.5      # the SO-101 reaching forward at rest, TCP ~0.39 m out
    status = arm.status()
    assert status["body"] == "so101" and status["sim_time"] > 0 and 0.5 < status["realtime_factor"] < 1.5


def test_arm_obeys_a_joints_command_clamped_to_its_range(arm):
    first = time.time()
    last = arm.command({"shoulder_pan": 0.3, "shoulder_lift": 5.0}, seconds=1.5)
    arm.after(last + 0.1)
    # state at 10 Hz by the clock, however often the commands wake the loop between its ticks
    assert len([m for m in arm.state.messages if first <= m["t"] <= last]) <= 10 * (last - first) + 2
    assert arm.position("shoulder_pan") == pytest.approx(0.3, abs=0.02)
    assert arm.position("shoulder_lift") == pytest.approx(1.74533, abs=0.02)   # its upper limit, not 5
    status = arm.status()
    assert status["clamped"] >= 1 and status["commands"] >= 20 and status["rejected_joints"] == 0


def test_arm_holds_where_it_is_when_commands_stop(arm):
    last = arm.command({"shoulder_pan": 1.8})  # one command: the ramp needs ~0.6 s, the watchdog gives 0.25
    after = arm.after(last + 1.0)
    stopped = [m for m in arm.joints.messages if m["t"] > last + 0.7]
    pan = [m["position"][0] for m in stopped]
    assert 0.1 < pan[-1] < 1.5                              # stopped short of the goal
    assert max(pan) - min(pan) < 0.01                        # and holds there
    assert after and arm.status()["watchdog_trips"] == 1


def test_arm_goes_limp_on_a_limp_command_and_a_joints_command_engages_it(arm):
    last = arm.command({"shoulder_lift": 0.8}, seconds=1.5)
    arm.after(last + 0.1)
    held = arm.position("shoulder_lift")
    arm.cmd.put({"t": time.time(), "kind": "limp", "name": ["shoulder_lift"]})
    wait_for(lambda: arm.status()["limp"] == ["shoulder_lift"], 5, "shoulder_lift limp")
    arm.joints.wait(where=lambda m: abs(m["position"][1] - held) > 0.2)   # gravity takes it
    arm.state.wait(where=lambda m: m["limp"] is True)
    last = arm.command({"shoulder_lift": 0.8}, seconds=1.5)
    arm.after(last + 0.1)
    assert arm.status()["limp"] == [] and arm.position("shoulder_lift") == pytest.approx(0.8, abs=0.02)
    assert arm.status()["limps"] == 1


def test_arm_rejects_a_command_naming_a_joint_it_lacks_whole(arm):
    sent = time.time()
    arm.cmd.put({"t": sent, "kind": "joints", "name": ["shoulder_pan", "elbow"], "position": [1.0, 0.3]})
    wait_for(lambda: arm.status()["rejected_joints"] == 1, 5, "the command counted as rejected")
    arm.after(time.time() + 0.3)
    assert abs(arm.position("shoulder_pan")) < 0.01 and arm.status()["commands"] == 0
    arm.cmd.put({"t": time.time(), "kind": "limp", "name": ["elbow"]})
    wait_for(lambda: arm.status()["rejected_joints"] == 2, 5, "the limp command counted as rejected")
    assert arm.status()["limp"] == []


def test_a_poke_publishes_a_pressed_edge_then_a_released_one(arm):
    assert arm.poke("gripper/top", 0.3) == {"ok": True}
    pressed = arm.touch.wait(where=lambda m: m["sensor"] == "gripper/top" and m["pressed"])[0]
    released = arm.touch.wait(where=lambda m: m["sensor"] == "gripper/top" and not m["pressed"])[0]
    assert released["t"] - pressed["t"] == pytest.approx(0.3, abs=0.08)
    assert [m["sensor"] for m in arm.touch.messages] == ["gripper/top", "gripper/top"]   # edges only
    error = arm.poke("gripper/inside", 0.3)
    assert "gripper/inside" in error["error"]


def test_the_arm_keeps_its_torque_in_record(arm):
    arm.mode.put({"t": time.time(), "mode": "record"})
    wait_for(lambda: arm.status()["mode"] == "record", 5)
    assert arm.status()["limp"] == []


def test_humanoid_state_has_orientation_and_cog_velocity_and_its_soles_touch(humanoid):
    state = humanoid.state.wait(where=lambda m: m["sim_time"] > 0.5)[-1]
    assert "effector" not in state
    assert max(abs(a) for a in state["orientation"]) < 0.05
    assert max(abs(v) for v in state["cog_velocity"]) < 0.05
    status = humanoid.status()   # the soles' edges went out on the first tick, before we subscribed
    assert status["body"] == "op3" and set(status["pressed"]) == {"l_ank_roll/bottom", "r_ank_roll/bottom"}


def test_humanoid_goes_limp_in_record_and_a_command_engages_it(humanoid):
    humanoid.mode.put({"t": time.time(), "mode": "record"})
    wait_for(lambda: len(humanoid.status()["limp"]) == 20, 5, "all 20 joints limp in record")
    last = humanoid.command({"head_pan": 0.5}, seconds=1.0)
    humanoid.after(last + 0.1)
    status = humanoid.status()
    assert "head_pan" not in status["limp"] and len(status["limp"]) == 19
    assert humanoid.position("head_pan") == pytest.approx(0.5, abs=0.03)


@pytest.mark.slow
@pytest.mark.parametrize("argv", [["--driver", "sim-arm", "--robot", "arm1"],
                                  ["--driver", "sim-humanoid", "--robot", "op3", "--fixed-base", "--speed", "2"]])
def test_sbd_run_device_serves_the_simulated_bodies(spawn, buses, argv):
    proc, endpoint = spawn.service("device", *argv)
    bus = buses([endpoint])
    robot = argv[3]
    joints = Collector()
    bus.subscribe("joints", joints, robot)
    joints.wait(45, timeout=10)
    status = wait_for(lambda: (s := wait_status(bus, "device", robot))["realtime_factor"] and s, 10)
    speed = 2.0 if "--speed" in argv else 1.0
    assert status["realtime_factor"] == pytest.approx(speed, rel=0.25)
    if "--fixed-base" in argv:
        assert status["orientation"] == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)   # hung: the trunk never tilts
