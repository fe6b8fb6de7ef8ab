"""``sbd calibrate dynamixel`` against the emulator over a real pty, the profile format, and the round trip
calibration → profile → device service."""
from __future__ import annotations

import math
import re
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor

import pytest

from services.devices.dynamixel import calibrate
from services.devices.dynamixel.control_tables import AX12A, DEFAULT_TABLE, XL430_W250
from services.devices.dynamixel.emulator import DynamixelEmulator
from services.devices.dynamixel.profile import (DxlJoint, DxlProfile, ProfileError, dumps_profile, load_profile,
                                                parse_profile)
from support import Collector, wait_for, wait_status

IDS = [1, 2, 3, 4]
NAMES = ["head_tilt", "body_roll", "body_pan", "body_tilt"]
RAD_PER_TICK = {1: math.radians(300) / 1024, 2: 2 * math.pi / 4096}
CENTRE = {1: 512, 2: 2048}


def plan_for(protocol: int) -> dict[int, tuple[int, int]]:
    """The (low, high) ticks the 'person' moves each servo between: off-centre ranges of different widths."""
    c = CENTRE[protocol]
    scale = 1 if protocol == 1 else 4
    return {1: (c - 100 * scale, c + 180 * scale), 2: (c - 250 * scale, c + 50 * scale),
            3: (c + 10 * scale, c + 300 * scale), 4: (c - 60 * scale, c + 60 * scale)}


def sweep(emu: DynamixelEmulator, waypoints: dict[int, list[int]]) -> None:
    """Move every servo through its waypoints by hand, each held until the calibrator has read it.

    Before recording starts the tool asks each servo at most 3 things (ping, model, torque off), so 4 requests
    after a move include at least one position read."""
    for k in range(len(next(iter(waypoints.values())))):
        seen = {i: emu.requests(i) for i in waypoints}
        for i, points in waypoints.items():
            emu.move_by_hand(i, points[k])
        wait_for(lambda: all(emu.requests(i) >= seen[i] + 4 for i in waypoints), 5, f"reads of waypoint {k}")


def waypoints_for(plan: dict[int, tuple[int, int]]) -> dict[int, list[int]]:
    """Start inside the range, go to both ends, come back; the first waypoint is where the servo rests at the start."""
    return {i: [(2 * lo + hi) // 3, lo, (lo + hi) // 2, hi, (lo + 2 * hi) // 3] for i, (lo, hi) in plan.items()}


def rest_at_start(emu: DynamixelEmulator, waypoints: dict[int, list[int]]) -> None:
    for i, points in waypoints.items():
        emu.move_by_hand(i, points[0])


def run_calibration(emu: DynamixelEmulator, argv: list[str], waypoints: dict[int, list[int]]) -> int:
    rest_at_start(emu, waypoints)
    with ThreadPoolExecutor(1) as pool:
        mover = pool.submit(sweep, emu, waypoints)
        code = calibrate.main(argv)
        mover.result(timeout=5)  # the sweep ended inside the recording window (or its error shows here)
    return code


@pytest.fixture
def emu(protocol):
    e = DynamixelEmulator(protocol, {i: DEFAULT_TABLE[protocol] for i in IDS})
    yield e
    e.close()
    assert e.faults == []


def test_calibration_writes_centre_offsets_and_limits_less_the_margin(emu, protocol, tmp_path, capsys):
    plan = plan_for(protocol)
    out = tmp_path / "puppet.toml"
    argv = ["--port", emu.port, "--protocol", str(protocol), "--ids", "1,2,3,4", "--joints", ",".join(NAMES),
            "--out", str(out), "--seconds", "1.0", "--directions", "1,-1,1,1", "--margin", "0.05"]
    code = run_calibration(emu, argv, waypoints_for(plan))
    printed = capsys.readouterr()
    assert code == 0, printed.err
    assert "head_tilt" in printed.out and "min" in printed.out and "max" in printed.out  # progress table
    assert [emu.register(i, "torque_enable") for i in IDS] == [0, 0, 0, 0]

    data = tomllib.loads(out.read_text())
    assert data["model"] == DEFAULT_TABLE[protocol].model
    profile = load_profile(out)
    assert profile.names == NAMES and profile.ids == IDS
    rpt = RAD_PER_TICK[protocol]
    for j, direction in zip(profile.joints, (1, -1, 1, 1)):
        lo, hi = plan[j.id]
        assert j.offset == pytest.approx(((lo + hi) / 2 - CENTRE[protocol]) * rpt, abs=1e-6)
        half = (hi - lo) / 2 * rpt
        assert j.lower == pytest.approx(-(half - 0.05), abs=1e-6) and j.upper == pytest.approx(half - 0.05, abs=1e-6)
        assert j.direction == direction


def test_calibration_refuses_an_absent_servo_and_a_joint_that_was_not_moved(tmp_path, capsys):
    protocol = 1
    with DynamixelEmulator(protocol, {i: AX12A for i in IDS}) as e:
        out = tmp_path / "p.toml"
        base = ["--port", e.port, "--protocol", "1", "--out", str(out), "--seconds", "0.6"]
        assert calibrate.main(base + ["--ids", "1,2,5", "--joints", "a,b,c"]) == 1
        assert "no answer from servo id(s) 5" in capsys.readouterr().err
        plan = plan_for(protocol)
        moves = waypoints_for(plan)
        moves[2] = [CENTRE[protocol]] * len(moves[2])  # body_roll stays put
        assert run_calibration(e, base + ["--ids", "1,2,3,4", "--joints", ",".join(NAMES)], moves) == 1
        err = capsys.readouterr().err
        assert "'body_roll' (id 2): moved only 0.000 rad" in err and "nothing written" in err
        assert not out.exists()
        assert e.faults == []


def test_profile_format_round_trip_and_errors_name_the_key(tmp_path):
    profile = DxlProfile((DxlJoint("a", 1, -0.5, 0.7, offset=0.125, direction=-1, max_speed=3.0),
                          DxlJoint("b", 7, -1.0, 1.0)), "XL430-W250")
    path = tmp_path / "x.toml"
    path.write_text(dumps_profile(profile, ["a header"], {"a": "a note"}))
    assert load_profile(path) == profile
    bad = [({"joints": [{"name": "a", "id": 1, "lower": 0.5, "upper": 0.1}]}, "lower (0.5) must be below upper"),
           ({"joints": [{"name": "a", "id": 1, "lower": 0, "upper": 1, "direction": 2}]},
            "option 'joints[0].direction': expected one of 1, -1, got 2"),
           ({"joints": [{"name": "a", "id": 1, "lower": 0, "upper": 1, "offest": 0}]},
            "unknown option 'joints[0].offest'"),
           ({"joints": [{"name": "a", "lower": 0, "upper": 1}]}, "option 'joints[0].id': missing"),
           ({"joints": [{"name": "a", "id": 1, "lower": 0, "upper": 1}, {"name": "b", "id": 1, "lower": 0,
                                                                         "upper": 1}]}, "duplicate id 1"),
           ({"model": "MX-28", "joints": [{"name": "a", "id": 1, "lower": 0, "upper": 1}]}, "unknown servo model"),
           ({"body": "spine", "joints": [{"name": "tail", "id": 1}]}, "'tail' is not a joint of body 'spine'")]
    for data, message in bad:
        with pytest.raises(ProfileError, match=re.escape(message)):
            parse_profile(data)
    # the mapping: joint = direction · (servo − offset), and back, clamped to the limits
    a = profile.joints[0]
    ticks = 2048 + 300
    assert a.to_rad(XL430_W250, ticks) == pytest.approx(-(300 * 2 * math.pi / 4096 - 0.125))
    assert a.to_ticks(XL430_W250, a.to_rad(XL430_W250, ticks)) == ticks
    assert a.to_ticks(XL430_W250, 5.0) == round(2048 + (0.125 - 0.7) / (2 * math.pi / 4096))


def test_a_range_across_the_tick_wrap_is_refused():
    rec = calibrate.RangeRecorder([1], ["a"], XL430_W250)
    for ticks in (4000, 4090, 10, 100):
        rec.update({1: ticks})
    with pytest.raises(calibrate.CalibrationError, match="crosses the servo's 0/4095 point"):
        rec.profile()


@pytest.mark.slow
def test_calibration_then_the_service_reads_and_drives_in_the_calibrated_frame(spawn, buses, tmp_path):
    protocol = 1
    plan = plan_for(protocol)
    out = tmp_path / "puppet.toml"
    with DynamixelEmulator(protocol, {i: AX12A for i in IDS}) as e:
        moves = waypoints_for(plan)
        rest_at_start(e, moves)
        with ThreadPoolExecutor(1) as pool:
            mover = pool.submit(sweep, e, moves)
            tool = spawn("calibrate", "dynamixel", "--port", e.port, "--protocol", "1", "--ids", "1,2,3,4",
                         "--joints", ",".join(NAMES), "--out", str(out), "--seconds", "1.5",
                         "--directions", "1,-1,1,1")
            mover.result(timeout=5)
            assert tool.wait(10) == 0, tool.output()
        assert f"wrote {out}" in tool.output()

        proc, endpoint = spawn.service("device", "--driver", "dynamixel", "--robot", "r1", "--port", e.port,
                                       "--protocol", "1", "--role", "follower", "--profile", str(out))
        bus = buses([endpoint])
        wait_status(bus, "device", "r1")
        joints = Collector()
        bus.subscribe("joints", joints, "r1")
        cmd, mode = bus.publisher("cmd", "r1"), bus.publisher("mode")
        wait_for(lambda: cmd.matched and mode.matched, 5)
        profile = load_profile(out)

        # by hand at the ends and the centre of each measured range: ±limit (clamped within the margin) and 0
        for pick, expect in ((0, [j.lower if j.direction > 0 else j.upper for j in profile.joints]),
                             (1, [j.upper if j.direction > 0 else j.lower for j in profile.joints]),
                             (None, [0.0] * 4)):
            for i, (lo, hi) in plan.items():
                if pick is None:
                    assert (lo + hi) % 2 == 0  # the centre is a whole tick
                e.move_by_hand(i, (lo + hi) // 2 if pick is None else (lo, hi)[pick])
            joints.wait(where=lambda m: m["position"] == pytest.approx(expect, abs=1e-6))  # offsets: 6 decimals

        # commanded 0 rad → the centre tick of each measured range; +0.2 rad on body_roll (direction −1) → lower
        mode.put({"t": time.time(), "mode": "play"})
        wait_for(lambda: wait_status(bus, "device", "r1")["mode"] == "play", 5)
        want = {1: (plan[1][0] + plan[1][1]) // 2, 2: (plan[2][0] + plan[2][1]) // 2 - round(0.2 / RAD_PER_TICK[1]),
                3: (plan[3][0] + plan[3][1]) // 2, 4: (plan[4][0] + plan[4][1]) // 2}

        def goals_reached() -> bool:
            cmd.put({"t": time.time(), "kind": "joints", "name": NAMES, "position": [0.0, 0.2, 0.0, 0.0]})
            return all(e.register(i, "goal_position") == want[i] for i in IDS)

        wait_for(goals_reached, 5, "goals at the calibrated centres", interval=0.05)
        assert [e.register(i, "torque_enable") for i in IDS] == [1, 1, 1, 1]
        assert e.faults == []
