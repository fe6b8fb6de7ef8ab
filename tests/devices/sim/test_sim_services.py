"""The simulated devices alone on Zenoh, driven through cmd/<robot> as a real device would be: each served in this
process on a peer bus of its own (``run_served``); ``sbd run device`` as a process is
tests/devices/sim/test_body_services.py's."""
import time

import pytest

from bodies import load_body
from common.config import ConfigError
from sbd.registry import options_for
from services.devices.sim.diff_drive_body import DiffDriveBody
from support import Collector, enter_mode, run_device_loop, set_mode, wait_for, wait_status


def drive_for(pub, seconds, v, omega=0.0, rate=20.0):
    """Send drive commands at ``rate`` for ``seconds``; returns the wall time of the last one."""
    end = time.monotonic() + seconds
    last = 0.0
    while time.monotonic() < end:
        last = time.time()
        pub.put({"t": last, "kind": "drive", "v": v, "omega": omega})
        time.sleep(1.0 / rate)
    return last


def pose_at(poses, t):
    """The first pose published at or after wall time ``t``."""
    return next(p for p in poses if p["t"] >= t)


@pytest.fixture
def create(run_served, buses):
    def start(*extra):
        _, endpoint = run_served("device", "--driver", "sim-create", "--robot", "r1", *extra)
        bus = buses([endpoint])
        wait_status(bus, "device", "r1")
        poses = Collector()
        bus.subscribe("pose", poses, "r1")
        cmd = bus.publisher("cmd", "r1")
        wait_for(lambda: cmd.matched, 5, "the device subscribed to cmd/r1")
        set_mode(bus, bus.publisher("mode"), "play", "device", "r1")  # it refuses drive in idle (docs/SECURITY.md §6)
        poses.wait(1)
        return bus, cmd, poses
    return start


@pytest.mark.slow
def test_publishes_pose_at_40_hz_and_state(create):
    bus, cmd, poses = create()
    states = Collector()
    bus.subscribe("state", states, "r1")
    states.wait(2)
    n0 = len(poses.messages)
    time.sleep(1.0)  # counting what arrives in one second is the measurement
    rate = len(poses.messages) - n0
    assert 34 <= rate <= 46, rate
    assert states.messages[-1]["ok"] is True


@pytest.mark.slow
def test_drives_0_4_m_in_2_s_at_0_2_m_s_and_never_sideways(create):
    bus, cmd, poses = create()
    start = time.time()
    drive_for(cmd, 2.6, 0.2)
    a, b = pose_at(poses.messages, start + 0.5), pose_at(poses.messages, start + 2.5)
    forward = b["x"] - a["x"]
    assert forward == pytest.approx(0.4, rel=0.05)
    assert max(abs(p["y"]) for p in poses.messages) < 1e-9          # heading 0: sideways is y
    assert max(abs(p["theta"]) for p in poses.messages) < 1e-9


@pytest.mark.slow
def test_stops_by_itself_within_0_25_s_when_commands_stop(create):
    bus, cmd, poses = create()
    last = drive_for(cmd, 1.0, 0.3)
    poses.wait(where=lambda p: p["t"] > last + 0.6)
    after = [p for p in poses.messages if p["t"] > last]
    still_from = next(p["t"] for p, q in zip(after, after[1:]) if q["x"] == p["x"])
    # end to end over the bus, wide bounds: the precise stop is test_sim_diff_drive_body.py's
    assert 0.2 <= still_from - last <= 1.0
    assert all(q["x"] == after[-1]["x"] for q in after if q["t"] > last + 0.3)


@pytest.mark.slow
def test_stop_command_stops_at_once(create):
    bus, cmd, poses = create()
    drive_for(cmd, 0.6, 0.3)
    stopped = time.time()
    cmd.put({"t": stopped, "kind": "stop"})
    poses.wait(where=lambda p: p["t"] > stopped + 0.2)
    after = [p["x"] for p in poses.messages if p["t"] > stopped + 0.06]
    assert max(after) - min(after) < 1e-9


@pytest.mark.slow
def test_walls_hold(create):
    bus, cmd, poses = create("--x", "2.4")
    drive_for(cmd, 2.5, 0.5)
    assert max(p["x"] for p in poses.messages) <= 3.0 - 0.17 + 1e-9
    states = wait_status(bus, "device", "r1")
    assert states["pose"][0] == pytest.approx(3.0 - 0.17, abs=0.02)


@pytest.mark.slow
def test_commands_beyond_the_limits_are_clamped(create):
    bus, cmd, poses = create()
    start = time.time()
    drive_for(cmd, 2.0, 5.0)  # 10× the Create's limit
    a, b = pose_at(poses.messages, start + 1.0), pose_at(poses.messages, start + 1.9)
    speed = (b["x"] - a["x"]) / (b["t"] - a["t"])
    assert speed == pytest.approx(0.5, rel=0.1)


@pytest.fixture
def servos(run_served, buses):
    _, endpoint = run_served("device", "--driver", "sim-servos", "--robot", "s1", "--max-speed", "2.0")
    bus = buses([endpoint])
    wait_status(bus, "device", "s1")
    joints = Collector()
    bus.subscribe("joints", joints, "s1")
    cmd = bus.publisher("cmd", "s1")
    mode = bus.publisher("mode")
    wait_for(lambda: cmd.matched and mode.matched, 5)
    joints.wait(1)
    return bus, cmd, mode, joints


NAMES = ["head_tilt", "body_roll", "body_pan", "body_tilt"]


@pytest.mark.slow
def test_servos_are_limp_and_ignore_commands_outside_play(servos):
    bus, cmd, mode, joints = servos
    set_mode(bus, mode, "record", "device", "s1")
    cmd.put({"t": time.time(), "kind": "joints", "name": NAMES, "position": [1.0, 1.0, 1.0, 1.0]})
    wait_for(lambda: wait_status(bus, "device", "s1")["ignored"] == 1, 5)
    joints.clear()
    joints.wait(10)
    assert all(p == 0.0 for m in joints.messages for p in m["position"])


@pytest.mark.slow
def test_servos_follow_commands_in_play_within_their_speed_limit(servos):
    bus, cmd, mode, joints = servos
    set_mode(bus, mode, "play", "device", "s1")
    joints.clear()
    end = time.monotonic() + 1.0
    while time.monotonic() < end:
        cmd.put({"t": time.time(), "kind": "joints", "name": NAMES, "position": [1.4, -1.4, 9.0, 0.0]})
        time.sleep(0.05)
    msgs = joints.messages
    for a, b in zip(msgs, msgs[1:]):
        for pa, pb in zip(a["position"], b["position"]):
            assert abs(pb - pa) / (b["t"] - a["t"]) <= 2.0 * 1.3  # publish jitter on a loaded machine
    final = msgs[-1]["position"]
    assert final[2] <= 1.5 + 1e-9  # clamped to the joint limit
    assert final[0] > 1.0 and final[1] < -1.0


@pytest.mark.slow
def test_servos_reject_a_command_naming_a_joint_they_do_not_have(servos):
    bus, cmd, mode, joints = servos
    set_mode(bus, mode, "play", "device", "s1")
    bad = {"kind": "joints", "name": NAMES[:2] + ["tail"], "position": [1.0, -1.0, 1.0]}
    joints.clear()
    for _ in range(6):  # sent across several ticks, long enough for a move to show
        cmd.put({"t": time.time(), **bad})
        joints.wait(len(joints.messages) + 2)
    assert all(p == 0.0 for m in joints.messages for p in m["position"])  # no half of it was applied
    status = wait_for(lambda: (x := wait_status(bus, "device", "s1"))["rejected_joints"] == 6 and x, 5,
                      "the commands counted as rejected")
    assert status["commands"] == 0 and status["limp"] is True


def sim_create(*argv: str):
    """A simulated Create built as ``sbd run device --driver sim-create`` builds it, not served, in ``play`` (in
    ``idle`` it refuses drive commands: docs/SECURITY.md §6)."""
    cls, options = options_for("device", ["--driver", "sim-create", "--robot", "r1", *argv])
    device = cls(options)
    enter_mode(device, "play")
    return device


def drive(v: float) -> dict:
    return {"t": 0.0, "kind": "drive", "v": v, "omega": 0.0}


def test_the_watchdog_stops_the_body_where_it_was_at_its_deadline_on_a_controlled_clock(buses):
    # 10 Hz: ticks at 0.2 and 0.3, the deadline between them gets a tick of its own (the base's wake-up)
    device = sim_create("--rate", "10")
    device.bus = buses([])
    device.declare()
    states = Collector()
    device.bus.subscribe("state", states, "r1")
    reference = DiffDriveBody(device.body.config)  # the same body, stopped by hand at the deadline
    reference.command(0.3, 0.0, 0.0)
    reference.stop(0.25)
    device.command_at(drive(0.3), 1000.0, 0.0)
    times = run_device_loop(device, 1.0)
    assert 0.25 in times
    assert device.body.pose == pytest.approx(reference.pose, abs=1e-12)  # not 0.3 s of driving: 0.045 m
    assert device.body.pose[0] == pytest.approx(0.25 * 0.25 / 2)          # 0.25 s at 1 m/s², never at 0.3 m/s
    status = device.status()
    assert (status["driver"], status["watchdog_trips"], status["watchdog"]) == ("sim-create", 1, True)
    assert status["last_stopped_at"] == 1000.25
    assert states.wait(where=lambda m: m["watchdog"])[0]["t"] == 1000.25


def test_a_watchdog_stop_is_counted_when_the_next_command_beats_the_tick():
    """A restarted kinematics may send its first command before the device's next tick: the watchdog stop in
    between must still be reported (the fault bench reads last_stopped_at)."""
    device = sim_create()
    device.command_at(drive(0.2), 1000.0, 50.0)
    device.command_at(drive(0.2), 1001.0, 51.0)  # 1 s later; the loop never ticked in between
    status = device.status()
    assert status["watchdog_trips"] == 1 and status["last_stopped_at"] == 1000.25
    assert not status["watchdog"]  # driving again


def test_a_stop_command_is_not_a_watchdog_stop():
    device = sim_create()
    device.command_at(drive(0.2), 1000.0, 50.0)
    device.command_at({"t": 0.0, "kind": "stop"}, 1000.1, 50.1)
    device.command_at(drive(0.0), 1001.0, 51.0)
    status = device.status()
    assert status["watchdog_trips"] == 0 and status["last_stopped_at"] == 1000.1 and status["commands"] == 3


def test_the_body_comes_from_bodies(tmp_path):
    assert sim_create().body.config.wheel_base == load_body("create").wheel_base
    assert sim_create("--body", "create2").body.config.wheel_base == load_body("create2").wheel_base
    roomba = tmp_path / "roomba.toml"
    roomba.write_text('kind = "diff_drive"\nwheel_base = 0.23\nmax_wheel_speed = 0.4\nmax_accel = 0.8\n')
    config = sim_create("--body", str(roomba)).body.config
    assert (config.wheel_base, config.max_wheel_speed, config.max_accel) == (0.23, 0.4, 0.8)
    with pytest.raises(ConfigError, match=r"option 'body': 'spine' is a spine body"):
        sim_create("--body", "spine")
    with pytest.raises(ConfigError, match=r"option 'body': body 'legs': no such body"):
        sim_create("--body", "legs")
