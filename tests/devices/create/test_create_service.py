"""The Create device service alone on Zenoh (``sbd run device --driver create``) against the emulator over a
real pty: commands become Open Interface bytes, the watchdog stops the robot, actions play songs, faults are
reported and recovered, junk is counted. Plus its pure parts (backoff, watchdog, Passive guard, options)."""
from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from common.config import ConfigError, parse
from services.devices.create import protocol as oi
from services.devices.create.emulator import RESET_BANNER, CreateEmulator, EmulatorConfig
from services.devices.create.profiles import CREATE2
from services.devices.create.service import CreateOptions, PassiveGuard, parse_song
from services.devices.safety import Backoff, CommandWatchdog
from support import Collector, ServiceProcess, set_mode, wait_for, wait_status

STOP = bytes([145, 0, 0, 0, 0])


def repoint(link: Path, target: str) -> None:
    """Atomically make ``link`` point at ``target`` (what udev does for a stable device name)."""
    tmp = link.with_name(link.name + ".new")
    if tmp.is_symlink():
        tmp.unlink()
    tmp.symlink_to(target)
    os.replace(tmp, link)


@dataclass
class Robot:
    proc: ServiceProcess | Any  # the process, or the service served in this process (``run_served``)
    bus: object
    cmd: object
    action: object
    mode: object
    states: Collector
    emu: CreateEmulator
    link: Path

    def drive(self, v: float, omega: float = 0.0) -> None:
        self.cmd.put({"t": time.time(), "kind": "drive", "v": v, "omega": omega})

    def status(self) -> dict:
        return wait_status(self.bus, "device", "r1")

    def set_mode(self, mode: str) -> dict:
        return set_mode(self.bus, self.mode, mode, "device", "r1")

    def next_state(self, where, timeout: float = 5.0) -> dict:
        """Wait for a state published after this call that satisfies ``where``."""
        mark = time.monotonic()
        deadline = mark + timeout
        while True:
            with self.states._cond:
                hits = [m for t, _, m in self.states.items if t >= mark and where(m)]
                if hits:
                    return hits[0]
                left = deadline - time.monotonic()
                if left <= 0:
                    last = self.states.items[-1][2] if self.states.items else None
                    raise AssertionError(f"no matching state in {timeout} s; last: {last}")
                self.states._cond.wait(left)


@pytest.fixture
def emu():
    e = CreateEmulator(EmulatorConfig(accel_limit=2.0))
    yield e
    e.close()


@pytest.fixture
def robot(spawn, run_served, buses, emu, tmp_path):
    def start(*extra: str, mode: str = "play", process: bool = False) -> Robot:
        """The service on the emulator, in ``mode`` (in ``idle`` it refuses drive: docs/SECURITY.md §6): served
        in this process, or as ``sbd run`` with ``process`` (for what the process itself does)."""
        link = tmp_path / "create2"
        link.symlink_to(emu.port)
        argv = ("device", "--driver", "create", "--robot", "r1", "--port", str(link), "--profile", "create2", *extra)
        proc, endpoint = spawn.service(*argv) if process else run_served(*argv)
        bus = buses([endpoint])
        wait_status(bus, "device", "r1")
        states = Collector()
        bus.subscribe("state", states, "r1")
        cmd = bus.publisher("cmd", "r1")
        action = bus.publisher("action", "r1")
        wait_for(lambda: cmd.matched and action.matched, 5, "the service subscribed to cmd/r1 and action/r1")
        r = Robot(proc, bus, cmd, action, bus.publisher("mode"), states, emu, link)
        r.next_state(lambda m: m["ok"])
        if mode != "idle":
            r.set_mode(mode)
        return r
    return start


# --- the service on the bus ----------------------------------------------------------------------------------

@pytest.mark.slow
def test_drive_commands_become_clamped_drive_direct_and_teardown_leaves_passive(robot):
    r = robot(process=True)  # SIGTERM: the process's own way out
    assert r.emu.mode == "safe"
    cases = [((0.2, 0.0), [145, 0, 200, 0, 200]),
             ((0.1, 0.4), [145, 0, 147, 0, 53]),          # right = v + ωb/2, left = v − ωb/2, b = 0.235 m
             ((5.0, 0.0), [145, 1, 244, 1, 244]),         # 10× the limit: 500 mm/s each
             ((-5.0, 0.0), [145, 254, 12, 254, 12]),      # −500 mm/s
             ((0.0, 100.0), [145, 1, 244, 254, 12]),      # spin: right +500, left −500
             ((0.5, 4.0), [145, 1, 244, 0, 15])]          # 0.97/0.03 m/s scaled to 0.5/0.015, path kept
    for (v, omega), want in cases:
        since = len(r.emu.commands())
        r.drive(v, omega)
        assert r.emu.wait_for_command(bytes(want), 2.0, since=since) is not None, (v, omega, r.emu.commands()[since:])
    r.drive(0.3)
    assert r.emu.wait_until(lambda m: m.pose.x > 0.02, 2.0)
    n = len(r.emu.commands())
    r.proc.signal(signal.SIGTERM)
    assert r.proc.wait(5) == 0
    assert r.emu.wait_until(lambda m: m.mode == "passive" and not m.streaming, 2.0)  # so the robot charges
    assert r.emu.commands()[n:][-3:] == [STOP, bytes([150, 0]), bytes([128])]
    assert r.emu.wheel_speeds == (0.0, 0.0)


@pytest.mark.slow
def test_original_create_profile_uses_its_wheel_base_and_distance_angle_packets(robot):
    r = robot("--profile", "create")          # on a pty the baud rate is moot: the emulator answers either
    assert 19 in r.emu.stream_ids and 43 not in r.emu.stream_ids
    since = len(r.emu.commands())
    r.drive(0.1, 0.4)                         # b = 0.26 m: right 0.152, left 0.048
    assert r.emu.wait_for_command(bytes([145, 0, 152, 0, 48]), 2.0, since=since) is not None
    end = time.monotonic() + 0.4
    while time.monotonic() < end:
        r.drive(0.3)
        time.sleep(0.05)
    assert r.next_state(lambda m: m["odometry"][0] > 0.02)["ok"] is True


@pytest.mark.slow
def test_silence_stops_the_robot_within_0_25_s_and_stop_stops_at_once(robot):
    r = robot()
    n0 = len(r.emu.commands())
    end = time.monotonic() + 0.5
    while time.monotonic() < end:       # a command stream at 20 Hz, then silence
        r.drive(0.2)
        last = time.monotonic()
        time.sleep(0.05)
    assert r.emu.wait_for_command(STOP, 1.0, since=n0) is not None
    latency = time.monotonic() - last
    print(f"watchdog stop {latency * 1000:.1f} ms after the last command")
    # end to end across processes, wide bounds: the precise window is test_device_base.py's controlled clock
    assert 0.2 <= latency <= 1.0
    assert [c for c in r.emu.commands()[n0:] if c[0] == 145][-1] == STOP
    assert r.next_state(lambda m: m["watchdog"])["command"] == [0.0, 0.0]
    assert r.status()["watchdog_trips"] == 1

    r.drive(0.2)
    assert r.emu.wait_for_command(bytes([145, 0, 200, 0, 200]), 1.0, since=n0 + 1) is not None
    n1 = len(r.emu.commands())
    sent = time.monotonic()
    r.cmd.put({"t": time.time(), "kind": "stop"})
    assert r.emu.wait_for_command(STOP, 1.0, since=n1) is not None
    assert time.monotonic() - sent < 0.1
    assert r.status()["watchdog_trips"] == 1


@pytest.mark.slow
def test_state_at_20_hz_with_battery_bumps_mode_and_odometry(robot):
    r = robot()
    r.states.clear()
    msgs = r.states.wait(21, timeout=3.0)
    times = [t for t, _, _ in r.states.items[:21]]
    rate = 20 / (times[-1] - times[0])
    print(f"state rate {rate:.1f} Hz")
    assert rate >= 10.0
    s = msgs[-1]
    assert s["ok"] is True and s["connected"] is True and "fault" not in s
    assert s["battery"] == pytest.approx(2.5 / 2.7, abs=1e-3)
    assert s["voltage"] == pytest.approx(15.6) and s["charging"] is False
    assert s["bumps"] == {"left": False, "right": False}
    assert s["wheel_drops"] == {"left": False, "right": False}
    assert s["cliffs"] == {"left": False, "front_left": False, "front_right": False, "right": False}
    assert s["oi_mode"] == "safe" and s["bad_frames"] == 0 and len(s["odometry"]) == 3
    r.emu.set_bumps(right=True, left=False)
    assert r.next_state(lambda m: m.get("bumps", {}).get("right"))["bumps"]["left"] is False
    # odometry follows the robot: drive ahead for a while
    end = time.monotonic() + 0.6
    while time.monotonic() < end:
        r.drive(0.3)
        time.sleep(0.05)
    r.cmd.put({"t": time.time(), "kind": "stop"})
    assert r.emu.wait_until(lambda m: m.speed == (0.0, 0.0), 2.0)
    truth = r.emu.pose.x
    s = r.next_state(lambda m: abs(m["odometry"][0] - truth) < 0.01 * truth + 0.002)
    assert truth > 0.05 and abs(s["odometry"][1]) < 0.005


@pytest.mark.slow
def test_actions_play_their_songs_and_unknown_ones_are_counted(robot):
    r = robot("--song", "wave=60:0.5,64:0.25")
    for name, expected in [("happy", CREATE2.song("happy")), ("sad", CREATE2.song("sad")),
                           ("wave", (oi.Note(60, 0.5), oi.Note(64, 0.25)))]:
        since = len(r.emu.commands())
        r.action.put({"t": time.time(), "action": name})
        played = r.emu.wait_for_command(bytes([141, 0]), 2.0, since=since)
        assert played is not None
        cmds = r.emu.commands()[since:]
        song = bytes([140, 0, len(expected)] + [b for n in expected for b in (n.midi, round(n.duration * 64))])
        assert cmds.index(song) < cmds.index(bytes([141, 0])), cmds
    r.action.put({"t": time.time(), "action": "tango"})
    wait_for(lambda: r.status()["unknown_actions"] == 1, 5, "the unknown action to be counted")
    assert r.next_state(lambda m: m["unknown_actions"] == 1)["ok"] is True
    assert r.proc.alive()
    assert r.emu.log().played_songs == [0, 0, 0]
    st = r.status()
    assert st["songs"] == 3 and st["actions"] == 4


@pytest.mark.parametrize("reason", ["wheel_drop", "cliff"])
@pytest.mark.slow
def test_drop_to_passive_is_reported_and_safe_waits_for_clear_and_a_new_command(robot, reason):
    r = robot("--fault-clear", "0")          # the 0.3 s debounce is the pure guard's test below
    r.drive(0.2)
    assert r.emu.wait_for_command(bytes([145, 0, 200, 0, 200]), 2.0) is not None
    r.emu.drop_to_passive(reason)
    s = r.next_state(lambda m: m.get("fault") == "passive")
    assert s["ok"] is False and s["oi_mode"] == "passive" and s["fault_reason"] == reason
    assert s["fault_cleared"] is False
    if reason == "wheel_drop":
        assert s["wheel_drops"] == {"left": True, "right": True}
    else:
        assert all(s["cliffs"].values())
    n = len(r.emu.commands())
    for i in range(1, 4):                    # commands while the condition lasts: refused
        r.drive(0.2)
        wait_for(lambda: r.status()["refused"] >= i, 5, f"{i} refused commands")
    r.emu.clear_fault()
    s = r.next_state(lambda m: m.get("fault_cleared"))
    assert s["fault"] == "passive" and s["ok"] is False
    r.states.wait(len(r.states.items) + 3)   # three state periods later still: no command, so no Safe
    assert bytes([131]) not in r.emu.commands()[n:]
    assert r.emu.mode == "passive"
    r.drive(0.2)
    assert r.emu.wait_for_command(bytes([145, 0, 200, 0, 200]), 2.0, since=n) is not None
    cmds = r.emu.commands()[n:]
    assert cmds.index(bytes([131])) < cmds.index(bytes([145, 0, 200, 0, 200]))
    s = r.next_state(lambda m: m["ok"])
    assert s["oi_mode"] == "safe" and "fault" not in s
    assert r.emu.mode == "safe"
    st = r.status()
    assert st["faults"] == 1 and st["rearms"] == 1


@pytest.mark.slow
def test_lost_port_is_reported_and_the_service_reconnects(robot):
    r = robot()
    r.drive(0.2)
    assert r.emu.wait_for_command(bytes([145, 0, 200, 0, 200]), 2.0) is not None
    r.emu.vanish()
    s = r.next_state(lambda m: not m["ok"], timeout=3.0)
    assert s["connected"] is False and s["error"]
    r.drive(0.2)                                  # refused, not a crash
    assert r.proc.alive()
    repoint(r.link, r.emu.reappear())
    lost = time.monotonic()
    r.next_state(lambda m: m["ok"], timeout=8.0)
    print(f"back to ok {time.monotonic() - lost:.2f} s after the port reappeared")
    st = r.status()
    assert st["connects"] == 2 and st["losses"] == 1 and st["connected"] is True
    n = len(r.emu.commands())
    r.drive(0.1)
    assert r.emu.wait_for_command(bytes([145, 0, 100, 0, 100]), 2.0, since=n) is not None


@pytest.mark.slow
def test_junk_text_and_bad_checksums_are_counted_not_fatal(robot):
    r = robot()
    r.emu.corrupt_next_checksums(3)
    r.emu.inject_text(RESET_BANNER)
    s = r.next_state(lambda m: m["bad_frames"] >= 3 and m["junk_bytes"] >= len(RESET_BANNER))
    assert s["ok"] is True
    # bad_frames also counts headers the banner's bytes faked, so it can reach 3 before the third checksum
    wait_for(lambda: r.status()["bad_checksums"] >= 3, 5, "the three corrupted checksums counted")
    st = r.status()
    assert st["bad_checksums"] == 3 and st["connects"] == 1
    n = len(r.emu.commands())
    r.drive(0.2)
    assert r.emu.wait_for_command(bytes([145, 0, 200, 0, 200]), 2.0, since=n) is not None


# --- pure parts ------------------------------------------------------------------------------------------------

def test_backoff_doubles_to_its_limit_and_resets():
    b = Backoff(0.2, 5.0)
    assert [b.next() for _ in range(7)] == pytest.approx([0.2, 0.4, 0.8, 1.6, 3.2, 5.0, 5.0])
    b.reset()
    assert b.next() == 0.2


def test_command_watchdog_trips_once_at_its_deadline():
    w = CommandWatchdog(0.25)
    assert not w.expired(100.0)
    w.feed(10.0)
    assert w.deadline == pytest.approx(10.25)
    assert not w.expired(10.2)
    assert w.expired(10.25) and not w.expired(10.3)
    assert w.trips == 1 and w.tripped
    w.feed(11.0)
    w.disarm()                    # a stop command
    assert not w.expired(12.0) and w.trips == 1 and not w.tripped


def test_passive_guard_needs_clear_condition_and_a_new_command():
    g = PassiveGuard(clear_s=0.3, settle_s=0.5)
    g.connected("safe", None, 0.0)
    assert g.on_drive(0.1) == "drive"
    g.observe("passive", "wheel_drop", 1.0)
    assert (g.fault, g.reason, g.cleared) == ("passive", "wheel_drop", False)
    assert g.on_drive(1.1) == "refuse"
    g.observe("passive", None, 2.0)           # cleared at 2.0
    assert g.cleared and g.on_drive(2.1) == "refuse"   # not clear for 0.3 s yet
    assert g.on_drive(2.35) == "rearm"
    assert g.on_drive(2.36) == "drive"        # while Safe is being entered
    g.observe("passive", None, 2.37)          # a frame sent before 131 arrived
    assert g.fault == "passive"
    g.observe("safe", None, 2.40)
    assert g.fault is None and g.rearms == 1
    # Safe refused (the robot is on its charger, say): after settle_s it is a fault again
    g.observe("passive", None, 3.0)
    assert g.fault == "passive" and g.reason == "unknown"
    assert g.on_drive(3.4) == "rearm"
    g.observe("passive", None, 3.5)
    g.observe("passive", None, 3.91)
    assert g.fault == "passive" and g.faults == 2


def test_passive_guard_keeps_a_fault_across_a_reconnection():
    g = PassiveGuard(clear_s=0.0)
    g.connected("safe", None, 0.0)
    g.observe("passive", "cliff", 1.0)
    g.connected("safe", None, 2.0)            # reconnecting entered Safe, but that is not a new command
    assert g.fault == "passive"
    assert g.on_drive(2.1) == "rearm"


def test_song_option_is_parsed_and_bad_songs_name_the_option():
    assert parse_song("wave=60:0.5,64:0.25") == ("wave", (oi.Note(60, 0.5), oi.Note(64, 0.25)))
    opts = parse(CreateOptions, ["--port", "/dev/null", "--song", "happy=72:1.0", "--song", "x=40:0.1"])
    profile = opts.robot_profile()
    assert profile.song("happy") == (oi.Note(72, 1.0),) and profile.song("sad") == CREATE2.song("sad")
    for bad in ["happy", "happy=", "happy=72", "happy=20:0.5", "happy=72:9", "=72:0.5"]:
        with pytest.raises(ConfigError, match="song"):
            parse(CreateOptions, ["--song", bad])
    with pytest.raises(ConfigError, match="max_wheel_speed"):
        parse(CreateOptions, ["--max-wheel-speed", "0.7"])
