"""The Dynamixel device service alone on Zenoh, against the emulator over a real pseudo-terminal.

The service is what ``sbd run device --driver dynamixel`` runs, served in this process on a peer bus of its own
(``run_served``; the process itself is tests/devices/dynamixel/test_dxl_calibrate.py's); the emulator runs here, so
the test moves servos by hand, unplugs them, corrupts replies and reads their registers (torque, goal, moving speed).
"""
from __future__ import annotations

import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from services.devices.dynamixel.control_tables import DEFAULT_TABLE
from services.devices.dynamixel.emulator import DynamixelEmulator
from support import Collector, wait_for, wait_status

pytestmark = pytest.mark.slow  # a service loop and emulators for seconds

IDS = [1, 2, 3, 4]
NAMES = ["head_tilt", "body_roll", "body_pan", "body_tilt"]
# name: (offset rad, direction, lower rad, upper rad, max_speed rad/s or None)
JOINTS = {
    "head_tilt": (0.2, 1, -0.8, 0.8, None),
    "body_roll": (-0.3, -1, -0.6, 0.6, None),
    "body_pan": (0.0, 1, -1.0, 1.0, None),
    "body_tilt": (0.1, -1, -0.6, 0.6, 2.0),
}
MODEL = {1: "AX-12A", 2: "XL430-W250"}
# Written out here, not taken from control_tables: the test checks the service's arithmetic against the e-Manual.
RAD_PER_TICK = {1: math.radians(300) / 1024, 2: 2 * math.pi / 4096}
CENTRE = {1: 512, 2: 2048}
SPEED_UNIT = {1: 0.111 * 2 * math.pi / 60, 2: 0.229 * 2 * math.pi / 60}  # rad/s per moving speed unit


def joint_rad(protocol: int, name: str, ticks: int) -> float:
    offset, direction, lower, upper, _ = JOINTS[name]
    servo = (ticks - CENTRE[protocol]) * RAD_PER_TICK[protocol]
    return min(max(direction * (servo - offset), lower), upper)


def goal_ticks(protocol: int, name: str, rad: float) -> int:
    offset, direction, lower, upper, _ = JOINTS[name]
    return round(CENTRE[protocol] + (offset + direction * min(max(rad, lower), upper)) / RAD_PER_TICK[protocol])


def write_profile(path: Path, protocol: int) -> Path:
    lines = [f'model = "{MODEL[protocol]}"']
    for sid, name in zip(IDS, NAMES):
        offset, direction, lower, upper, speed = JOINTS[name]
        lines += ["[[joints]]", f'name = "{name}"', f"id = {sid}", f"offset = {offset}", f"direction = {direction}",
                  f"lower = {lower}", f"upper = {upper}"] + ([f"max_speed = {speed}"] if speed else [])
    path.write_text("\n".join(lines) + "\n")
    return path


@dataclass
class Rig:
    """One service process on one emulated bus, and the test's side of Zenoh."""

    protocol: int
    emu: DynamixelEmulator
    proc: object
    bus: object
    joints: Collector
    states: Collector
    cmd: object
    mode: object
    emus: list = field(default_factory=list)

    def status(self) -> dict:
        return wait_status(self.bus, "device", "r1")

    def set_mode(self, mode: str) -> None:
        self.mode.put({"t": time.time(), "mode": mode})
        wait_for(lambda: self.status()["mode"] == mode, 5, f"mode {mode}")

    def torque(self) -> list[int]:
        return [self.emu.register(i, "torque_enable") for i in IDS]

    def goals(self) -> list[int]:
        return [self.emu.register(i, "goal_position") for i in IDS]

    def send(self, position: list[float], velocity: list[float] | None = None) -> float:
        t = time.time()
        msg = {"t": t, "kind": "joints", "name": NAMES, "position": position}
        if velocity is not None:
            msg["velocity"] = velocity
        self.cmd.put(msg)
        return time.monotonic()


@pytest.fixture
def rig(run_served, buses, tmp_path):
    emus: list[DynamixelEmulator] = []

    def start(protocol: int, role: str, *extra: str, port: str | None = None,
              limits: dict[int, tuple[int, int]] | None = None) -> Rig:
        emu = DynamixelEmulator(protocol, {i: DEFAULT_TABLE[protocol] for i in IDS}, limits=limits)
        emus.append(emu)
        profile = write_profile(tmp_path / f"profile{len(emus)}.toml", protocol)
        proc, endpoint = run_served("device", "--driver", "dynamixel", "--robot", "r1", "--port",
                                    port or emu.port, "--protocol", str(protocol), "--role", role,
                                    "--profile", str(profile), *extra)
        bus = buses([endpoint])
        wait_status(bus, "device", "r1")
        joints, states = Collector(), Collector()
        bus.subscribe("joints", joints, "r1")
        bus.subscribe("state", states, "r1")
        cmd, mode = bus.publisher("cmd", "r1"), bus.publisher("mode")
        wait_for(lambda: cmd.matched and mode.matched, 5, "the service subscribed to cmd/r1 and mode")
        joints.wait(1)
        states.wait(1)
        return Rig(protocol, emu, proc, bus, joints, states, cmd, mode, emus)

    yield start
    for emu in emus:
        emu.close()
        assert emu.faults == []


def test_leader_is_limp_and_publishes_radians_from_the_profile(rig, protocol):
    r = rig(protocol, "leader")
    span = CENTRE[protocol] * 2 - 1
    hand = {1: CENTRE[protocol] + 100, 2: CENTRE[protocol] - 150, 3: span, 4: CENTRE[protocol] + 40}  # 3: past 1.0
    for sid, ticks in hand.items():
        r.emu.move_by_hand(sid, ticks)
    want = [joint_rad(protocol, n, hand[i]) for i, n in zip(IDS, NAMES)]
    assert want[2] == 1.0  # clamped to the profile's upper limit
    msg = r.joints.wait(where=lambda m: m["position"] == pytest.approx(want, abs=1e-9))[-1]
    assert msg["name"] == NAMES
    assert r.torque() == [0, 0, 0, 0]

    state = r.states.wait(where=lambda m: all("temperature" in s for s in m["servos"]))[-1]
    assert state["ok"] is True and state["connected"] is True and state["missing"] == []
    assert state["role"] == "leader" and state["limp"] is True
    assert [s["id"] for s in state["servos"]] == IDS and [s["name"] for s in state["servos"]] == NAMES
    for s in state["servos"]:
        assert (s["temperature"], s["voltage"], s["load"], s["errors"]) == (30.0, 12.0, 0.0, [])

    # a leader takes no command, even in play
    r.set_mode("play")
    goals = r.goals()
    r.send([0.5, 0.5, 0.5, 0.5])
    wait_for(lambda: r.status()["ignored"] >= 1, 5, "the command counted as ignored")
    r.joints.wait(len(r.joints.messages) + 4)
    assert r.torque() == [0, 0, 0, 0] and r.goals() == goals


def test_follower_limp_outside_play_actuated_in_play_clamped_and_limp_after_the_watchdog(rig, protocol):
    r = rig(protocol, "follower")
    centre_goals = r.goals()
    r.set_mode("record")
    r.send([0.5, 0.5, 0.5, 0.5])
    wait_for(lambda: r.status()["ignored"] >= 1, 5, "the command outside play counted as ignored")
    assert r.torque() == [0, 0, 0, 0] and r.goals() == centre_goals

    r.set_mode("play")
    assert r.torque() == [0, 0, 0, 0]  # play alone does not engage: a command does
    wanted = [2.0, 0.3, -5.0, 0.2]  # head_tilt past +0.8, body_pan past -1.0
    velocity = [1.0, 1.0, 1.0, 10.0]  # body_tilt past its profile max_speed 2.0
    expected = [goal_ticks(protocol, n, p) for n, p in zip(NAMES, wanted)]
    deadline = time.monotonic() + 5
    while r.goals() != expected or r.torque() != [1, 1, 1, 1]:
        assert time.monotonic() < deadline, f"goals {r.goals()} != {expected} or torque {r.torque()}"
        last = r.send(wanted, velocity)
        time.sleep(0.05)  # the command rate (20 Hz), not a synchronisation
    for _ in range(4):  # keep commanding a little: it holds the same goals
        last = r.send(wanted, velocity)
        time.sleep(0.05)
    speed_reg = DEFAULT_TABLE[protocol].speed_register
    assert [r.emu.register(i, speed_reg) for i in IDS] == [round(v / SPEED_UNIT[protocol]) for v in
                                                          (1.0, 1.0, 1.0, 2.0)]
    st = r.status()
    assert st["limp"] is False and st["engaged"] == IDS and st["clamped"] >= 2

    # commands stop: it holds its last goals, then goes limp 0.25 s after the last command
    held_until = None
    while True:
        now = time.monotonic()
        torque, goals = r.torque(), r.goals()
        if 0 in torque:  # the service is turning them off one by one
            limp_at = now
            wait_for(lambda: r.torque() == [0, 0, 0, 0], 1, "all limp")
            break
        assert goals == expected
        held_until = now
        assert now - last < 1.0, "still engaged 1 s after the last command"
        time.sleep(0.002)
    assert held_until is not None and held_until - last >= 0.15
    # end to end across processes, wide bounds: the precise window is test_device_base.py's controlled clock
    assert 0.2 <= limp_at - last <= 1.0, limp_at - last
    st = wait_for(lambda: (x := r.status())["limp"] and x, 1, "status limp")
    assert st["watchdog_trips"] == 1 and st["engaged"] == []

    # leaving play makes it limp at once
    r.send(wanted)
    wait_for(lambda: r.torque() == [1, 1, 1, 1], 5, "engaged again")
    last = r.send(wanted)
    r.mode.put({"t": time.time(), "mode": "idle"})
    wait_for(lambda: r.torque() == [0, 0, 0, 0], 1, "limp on leaving play")
    assert time.monotonic() - last < 0.2  # at once, not by the watchdog


def test_a_joint_commanded_past_its_servos_own_limit_moves_to_that_limit(rig, protocol):
    top = CENTRE[protocol] * 2 - 1
    # head_tilt's servo stops below the profile's upper 0.8 rad; body_roll's (direction -1) below its upper 0.6
    head_hi = goal_ticks(protocol, "head_tilt", 0.4)
    roll_lo = goal_ticks(protocol, "body_roll", 0.3)
    r = rig(protocol, "follower", limits={1: (0, head_hi), 2: (roll_lo, top)})
    r.set_mode("play")
    wanted = [0.7, 0.5, 0.2, 0.0]  # within the profile; the first two past their servo's limit
    expected = [head_hi, roll_lo, goal_ticks(protocol, "body_pan", 0.2), goal_ticks(protocol, "body_tilt", 0.0)]
    deadline = time.monotonic() + 5
    while r.goals() != expected or [r.emu.register(i, "present_position") for i in IDS] != expected:
        assert time.monotonic() < deadline, f"goals {r.goals()}, positions not at {expected}"
        r.send(wanted)
        time.sleep(0.05)  # the command rate (20 Hz), not a synchronisation
    msg = r.joints.wait(where=lambda m: m["position"][:2] == pytest.approx(
        [joint_rad(protocol, "head_tilt", head_hi), joint_rad(protocol, "body_roll", roll_lo)], abs=1e-9))[-1]
    assert msg["position"][0] == pytest.approx(0.4, abs=RAD_PER_TICK[protocol])
    assert msg["position"][1] == pytest.approx(0.3, abs=RAD_PER_TICK[protocol])
    st = r.status()
    assert st["clamped"] >= 2 and st["servo_limits"] == [[0, head_hi], [roll_lo, top], [0, top], [0, top]]


def test_a_command_naming_a_joint_the_chain_lacks_is_rejected_whole(rig):
    r = rig(1, "follower")
    r.set_mode("play")
    goals = r.goals()
    bad = {"kind": "joints", "name": NAMES[:2] + ["tail"], "position": [0.5, 0.5, 0.5]}
    for _ in range(5):  # sent across several ticks: none of it may engage or move a servo
        r.cmd.put({"t": time.time(), **bad})
        r.joints.wait(len(r.joints.messages) + 2)
    assert r.torque() == [0, 0, 0, 0] and r.goals() == goals
    st = wait_for(lambda: (x := r.status())["rejected_joints"] == 5 and x, 5, "the commands counted as rejected")
    assert st["commands"] == 0 and st["limp"] is True


def test_a_missing_servo_is_reported_and_the_loop_keeps_40_hz(rig):
    r = rig(1, "leader")
    r.emu.set_missing(3)
    state = r.states.wait(where=lambda m: m["missing"] == [3], timeout=5)[-1]
    assert state["ok"] is False
    assert [s["ok"] for s in state["servos"]] == [True, True, False, True]
    assert state["servos"][2]["errors"] == ["missing"] and "temperature" not in state["servos"][2]

    # The rate with the servo missing, over 1 s windows (each holds one re-probe): the best of a few, so that a
    # machine busy with other work does not fail the test; the bus counters show the cost is one probe a second.
    start, probes, bus0 = time.monotonic(), r.emu.requests(3), r.status()["bus"]
    windows = []
    for _ in range(4):
        before = r.status()
        n0 = len(r.joints.messages)
        msgs = r.joints.wait(n0 + 41, timeout=5)[n0:]
        hz = 40 / (msgs[-1]["t"] - msgs[0]["t"])  # the service's own tick times: what it published, not transport
        after = r.status()
        assert not any("body_pan" in m["name"] for m in msgs)  # a servo that does not answer is left out
        windows.append({"joints_hz": round(hz, 2), "missed": after["loop"]["missed"] - before["loop"]["missed"],
                        "ticks": after["loop"]["ticks"] - before["loop"]["ticks"], "tick": after["loop"]["tick"]})
        if hz >= 39.0 and windows[-1]["missed"] <= 1:
            break
    else:
        raise AssertionError(f"the loop fell below 40 Hz with servo 3 missing: {windows}")
    elapsed = time.monotonic() - start
    assert r.emu.requests(3) - probes <= elapsed / 1.0 + 2  # re-probed about once a second, not every tick
    bus = r.status()["bus"]
    assert bus["skipped_missing"] - bus0["skipped_missing"] >= 30 * elapsed  # refused without traffic every tick
    print(f"\nloop with servo 3 missing: {windows[-1]}")

    r.emu.set_missing(3, False)
    state = r.states.wait(where=lambda m: m["missing"] == [] and m["ok"], timeout=3)[-1]
    assert r.joints.wait(where=lambda m: m["name"] == NAMES)
    assert r.torque() == [0, 0, 0, 0]


def test_corrupted_replies_are_counted_and_survived(rig, protocol):
    # The emulator answers from this test's process: on a loaded machine its thread can be late by more than the
    # service's 10 ms silence timeout, and a corrupted reply that late counts as a timeout (its bytes land in the
    # next exchange) instead of as corrupt. A real servo answers within its return delay (≤ 0.5 ms); a longer
    # timeout here keeps the count exact while costing only one timeout per corrupted reply.
    r = rig(protocol, "leader", "--timeout", "0.1")
    before = r.status()["bus"]
    r.emu.corrupt_replies(8)
    # 1.0: each corrupted reply is one failed read. 2.0: a SYNC READ with bad replies counts once, then each servo
    # it lost is read again alone.
    least = 8 if protocol == 1 else 3
    wait_for(lambda: r.status()["bus"]["corrupt"] - before["corrupt"] >= least, 5, f"{least} corrupt replies")
    n = len(r.joints.messages)
    r.joints.wait(n + 10, where=lambda m: m["name"] == NAMES)  # all four answer again
    st = r.status()
    corrupt = st["bus"]["corrupt"] - before["corrupt"]
    assert corrupt == 8 if protocol == 1 else least <= corrupt <= 8, (corrupt, st["bus"])
    assert st["bus"]["retries"] > before["retries"]
    assert r.proc.alive() and st["errors"] == 0 and st["missing"] == [] and st["connected"] is True


def test_a_lost_port_gives_ok_false_then_reconnects(rig, tmp_path):
    link = tmp_path / "ttyDXL"
    first = DynamixelEmulator(1, {i: "AX-12A" for i in IDS})
    os.symlink(first.port, link)
    try:
        r = rig(1, "leader", port=str(link))
        first.move_by_hand(1, 600)
        r.joints.wait(where=lambda m: m["position"][0] == pytest.approx(joint_rad(1, "head_tilt", 600)))
        first.close()  # the adapter is unplugged
        r.states.wait(where=lambda m: m["ok"] is False and m["connected"] is False, timeout=5)
        n = len(r.joints.messages)
        r.states.wait(len(r.states.messages) + 3)  # state keeps coming while the port is gone ...
        assert len(r.joints.messages) <= n + 1  # ... joints do not (nothing to report)
        second = DynamixelEmulator(1, {i: "AX-12A" for i in IDS})  # plugged back: a new device node
        r.emus.append(second)
        second.move_by_hand(1, 400)
        tmp = tmp_path / "ttyDXL.new"
        os.symlink(second.port, tmp)
        os.replace(tmp, link)
        r.joints.wait(where=lambda m: m["position"][0] == pytest.approx(joint_rad(1, "head_tilt", 400)), timeout=5)
        r.states.wait(where=lambda m: m["ok"] is True and m["connected"] is True)
        st = r.status()
        assert r.proc.alive() and st["connects"] == 2 and st["losses"] == 1 and st["connected"]
        assert [second.register(i, "torque_enable") for i in IDS] == [0, 0, 0, 0]
    finally:
        first.close()


def test_follower_takes_commands_in_imitate_as_in_play(rig):
    """Imitate: a person puppets the spine live (docs/WIRE.md §10); the follower engages as in play."""
    r = rig(2, "follower")
    r.set_mode("imitate")
    deadline = time.monotonic() + 5
    while r.torque() != [1, 1, 1, 1]:
        assert time.monotonic() < deadline, f"torque {r.torque()} in imitate"
        r.send([0.2, 0.1, -0.1, 0.0])
        time.sleep(0.05)  # the command rate (20 Hz), not a synchronisation
    r.set_mode("idle")
    wait_for(lambda: r.torque() == [0, 0, 0, 0], 5, "limp again in idle")
