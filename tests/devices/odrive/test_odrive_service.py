"""The ODrive device service on Zenoh against the fake ODrive node.

python-can's ``virtual`` interface joins buses of one process only (docs/DEVICES.md §5.1), so most tests run the
service in this process (its loop in a thread, its own Zenoh session on a free port) with the fake node on a
virtual bus; one test runs ``sbd run device --driver odrive`` as a separate process over ``udp_multicast``, where
multicast loops back on this machine.
"""
from __future__ import annotations

import math
import signal
import threading
import time
import uuid
from dataclasses import dataclass

import pytest

import common.service
from common.config import ConfigError, parse
from services.devices.odrive import cansimple as cs
from services.devices.odrive.cansimple import AxisState
from services.devices.odrive.fake_node import FakeOdrive
from services.devices.odrive.service import OdriveOptions, OdriveService
from support import Collector, free_port, set_mode, wait_for, wait_status

from odrive_support import multicast_works

RADIUS = 0.0825                  # the service's default wheel radius, m
TURN = 2 * math.pi * RADIUS      # m per wheel turn


@dataclass
class Rig:
    svc: OdriveService | None
    fake: FakeOdrive
    bus: object
    cmd: object
    mode: object
    states: Collector

    def drive(self, v: float, omega: float = 0.0) -> None:
        self.cmd.put({"t": time.time(), "kind": "drive", "v": v, "omega": omega})

    def stop(self) -> None:
        self.cmd.put({"t": time.time(), "kind": "stop"})

    def status(self) -> dict:
        return wait_status(self.bus, "device", "r1")

    def set_mode(self, mode: str) -> dict:
        return set_mode(self.bus, self.mode, mode, "device", "r1")

    def next_state(self, where, timeout: float = 5.0) -> dict:
        mark = time.monotonic()
        deadline = mark + timeout
        with self.states._cond:
            while True:
                hits = [m for t, _, m in self.states.items if t >= mark and where(m)]
                if hits:
                    return hits[0]
                left = deadline - time.monotonic()
                if left <= 0:
                    last = self.states.items[-1][2] if self.states.items else None
                    raise AssertionError(f"no matching state in {timeout} s; last: {last}")
                self.states._cond.wait(left)

    def input_vel(self, node: int) -> float:
        return self.fake.axis(node)["input_vel"]


def connect(bus, svc, fake, mode: str = "play") -> Rig:
    """The test's side of a started service, the service in ``mode`` (in ``idle`` it refuses drive:
    docs/SECURITY.md §6)."""
    wait_status(bus, "device", "r1")
    states = Collector()
    bus.subscribe("state", states, "r1")
    cmd = bus.publisher("cmd", "r1")
    wait_for(lambda: cmd.matched, 5, "the service subscribed to cmd/r1")
    rig = Rig(svc, fake, bus, cmd, bus.publisher("mode"), states)
    rig.next_state(lambda m: m["ok"])
    if mode != "idle":
        rig.set_mode(mode)
    return rig


@pytest.fixture
def rig(monkeypatch, buses):
    """The service in this process (signals are the main thread's business: not installed) with a fake node."""
    monkeypatch.setattr(common.service, "install_signal_handlers", lambda: None)
    started: list[tuple[OdriveService, threading.Thread, FakeOdrive]] = []

    def start(*extra: str, mode: str = "play") -> Rig:
        channel = f"svc-{uuid.uuid4().hex[:8]}"
        fake = FakeOdrive("virtual", channel, (0, 1))
        endpoint = f"tcp/127.0.0.1:{free_port()}"
        options = parse(OdriveOptions, ["--driver", "odrive", "--robot", "r1", "--interface", "virtual",
                                        "--channel", channel, "--listen", endpoint, *extra])
        svc = OdriveService(options)
        thread = threading.Thread(target=svc.run, name="odrive-service", daemon=True)
        thread.start()
        started.append((svc, thread, fake))
        return connect(buses([endpoint]), svc, fake, mode)

    yield start
    for svc, thread, fake in started:
        svc.stop()
        thread.join(5)
        fake.close()


def zero_vel_after(fake: FakeOdrive, node: int, t: float) -> float | None:
    for r in fake.commands(node, cs.SET_INPUT_VEL):
        if r.time > t and cs.decode_set_input_vel(r.data)[0] == 0.0:
            return r.time
    return None


def test_closed_loop_on_start_and_drive_becomes_wheel_turns(rig):
    r = rig()
    assert all(r.fake.axis(n)["state"] == AxisState.CLOSED_LOOP_CONTROL for n in (0, 1))
    assert [c.name for c in r.fake.commands()[:2]] == ["set_axis_state", "set_axis_state"]
    for (v, omega), (left, right) in [((0.5, 0.0), (0.5, 0.5)),
                                      ((0.0, 1.0), (-0.2, 0.2)),        # wheel base 0.40 m
                                      ((5.0, 0.0), (1.0, 1.0)),         # clamped to 1 m/s per wheel
                                      ((1.0, 5.0), (0.0, 1.0))]:        # 0/2 m/s scaled to 0/1, path kept
        r.drive(v, omega)
        want = (left / TURN, -right / TURN)                           # directions 1,-1: the right motor mirrored
        assert r.fake.wait_until(lambda f: all(math.isclose(f.axis(n)["input_vel"], w, rel_tol=1e-6, abs_tol=1e-6)
                                               for n, w in zip((0, 1), want)), 2.0), (v, omega, want)
    s = r.next_state(lambda m: m["command"] == pytest.approx([0.0, 1.0]))
    assert s["armed"] and s["ok"] and [a["state"] for a in s["axes"]] == ["closed_loop_control"] * 2


def test_odometry_follows_the_encoder_estimates(rig):
    r = rig()
    end = time.monotonic() + 0.6
    while time.monotonic() < end:
        r.drive(0.5)
        time.sleep(0.05)
    r.stop()
    assert r.fake.wait_until(lambda f: f.axis(0)["velocity"] == 0.0, 1.0)
    travelled = r.fake.axis(0)["position"] * TURN
    right = -r.fake.axis(1)["position"] * TURN  # the right motor is mounted mirrored
    # the two axes get their setpoints in two CAN frames, a moment apart on a loaded machine: the wheels may
    # differ a little, and the odometry must turn by exactly that difference
    assert right == pytest.approx(travelled, rel=2e-3)
    s = r.next_state(lambda m: m["odometry"][0] == pytest.approx((travelled + right) / 2, rel=1e-3))
    assert travelled > 0.2 and abs(s["odometry"][1]) < 1e-3
    assert s["odometry"][2] == pytest.approx((right - travelled) / 0.40, abs=1e-5)
    assert s["wheels"] == [0.0, 0.0]


def test_silence_stops_within_0_25_s_and_stop_holds_at_once(rig):
    r = rig()
    end = time.monotonic() + 0.4
    while time.monotonic() < end:
        r.drive(0.3)
        last = time.monotonic()
        time.sleep(0.05)
    assert r.fake.wait_until(lambda f: zero_vel_after(f, 0, last) is not None, 1.0)
    latency = zero_vel_after(r.fake, 0, last) - last
    print(f"watchdog velocity 0 {latency * 1000:.1f} ms after the last command")
    # end to end across processes, wide bounds: the precise window is test_device_base.py's controlled clock
    assert 0.2 <= latency <= 1.0
    assert r.next_state(lambda m: m["watchdog"])["command"] == [0.0, 0.0]
    assert r.fake.axis(0)["state"] == AxisState.CLOSED_LOOP_CONTROL      # velocity 0, holding

    r.drive(0.3)
    assert r.fake.wait_until(lambda f: f.axis(0)["input_vel"] > 0, 1.0)
    sent = time.monotonic()
    r.stop()
    assert r.fake.wait_until(lambda f: zero_vel_after(f, 0, sent) is not None, 1.0)
    assert zero_vel_after(r.fake, 0, sent) - sent < 0.05
    assert r.fake.axis(1)["state"] == AxisState.CLOSED_LOOP_CONTROL
    assert r.status()["watchdog_trips"] == 1


def test_heartbeat_loss_stops_and_idles_and_recovery_needs_a_new_command(rig):
    r = rig()
    r.drive(0.3)
    assert r.fake.wait_until(lambda f: f.axis(0)["input_vel"] > 0, 1.0)
    lost = time.monotonic()
    r.fake.stop_heartbeats(1)
    s = r.next_state(lambda m: m.get("fault") == "heartbeat", timeout=3.0)
    detected = time.monotonic() - lost
    print(f"heartbeat loss reported {detected * 1000:.0f} ms after the node fell silent")
    assert 0.4 <= detected <= 0.5 + 0.2              # the last heartbeat came up to 0.1 s before
    assert s["ok"] is False and "node 1" in s["fault_reason"] and not s["fault_cleared"]
    assert r.fake.axis(0)["state"] == AxisState.IDLE and r.input_vel(0) == 0.0
    n = len(r.fake.commands(cmd=cs.SET_AXIS_STATE))
    r.drive(0.3)
    wait_for(lambda: r.status()["refused"] >= 1, 5, "a refused command")
    r.fake.resume_heartbeats(1)
    s = r.next_state(lambda m: m.get("fault_cleared"))
    assert s["ok"] is False
    r.states.wait(len(r.states.items) + 3)          # still no closed-loop request without a command
    assert len(r.fake.commands(cmd=cs.SET_AXIS_STATE)) == n
    r.drive(0.3)
    assert r.fake.wait_until(lambda f: all(f.axis(x)["state"] == AxisState.CLOSED_LOOP_CONTROL for x in (0, 1))
                             and f.axis(0)["input_vel"] > 0, 2.0)
    assert r.next_state(lambda m: m["ok"])["armed"] is True
    st = r.status()
    assert st["faults"] == 1 and st["arms"] == 2


def test_axis_error_stops_until_errors_are_cleared_and_a_command_comes(rig):
    r = rig()
    r.drive(0.3)
    assert r.fake.wait_until(lambda f: f.axis(1)["input_vel"] < 0, 1.0)
    r.fake.inject_error(0, 0x800)
    s = r.next_state(lambda m: m.get("fault") == "axis_error")
    assert "0x800" in s["fault_reason"] and s["ok"] is False
    assert r.fake.wait_until(lambda f: f.axis(1)["state"] == AxisState.IDLE, 1.0)  # the healthy axis idles too
    r.drive(0.3)
    wait_for(lambda: r.status()["refused"] >= 1, 5, "a refused command")
    assert r.fake.axis(0)["error"] == 0x800                   # the service never clears errors by itself
    assert r.bus.call(r.bus.keys.srv("device", "r1", "clear_errors")) == {"nodes": [0, 1]}
    r.next_state(lambda m: m.get("fault_cleared"))
    r.drive(0.3)
    assert r.fake.wait_until(lambda f: f.axis(0)["state"] == AxisState.CLOSED_LOOP_CONTROL
                             and f.axis(0)["input_vel"] > 0, 2.0)
    assert "fault" not in r.next_state(lambda m: m["ok"])


def test_teardown_idles_every_axis(rig):
    r = rig()
    r.drive(0.3)
    assert r.fake.wait_until(lambda f: f.axis(0)["input_vel"] > 0, 1.0)
    r.svc.stop()
    assert r.fake.wait_until(lambda f: all(f.axis(n)["state"] == AxisState.IDLE for n in (0, 1)), 2.0)
    assert r.input_vel(0) == 0.0 and r.input_vel(1) == 0.0


def test_missing_interface_is_not_ok_and_not_fatal(monkeypatch, buses):
    monkeypatch.setattr(common.service, "install_signal_handlers", lambda: None)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    svc = OdriveService(parse(OdriveOptions, ["--robot", "r1", "--interface", "socketcan", "--channel",
                                              "nosuchcan0", "--listen", endpoint, "--reconnect-min", "0.05"]))
    thread = threading.Thread(target=svc.run, daemon=True)
    thread.start()
    try:
        bus = buses([endpoint])
        states = Collector()
        bus.subscribe("state", states, "r1")
        # the interface is opened off the loop: states before the first attempt say "not connected"
        s = states.wait(1, where=lambda m: "nosuchcan0" in m.get("error", ""))[0]
        assert s["ok"] is False and s["connected"] is False
        assert all(m["ok"] is False for m in states.messages)
        wait_for(lambda: wait_status(bus, "device", "r1")["connect_failures"] >= 3, 5, "retries with backoff")
        assert thread.is_alive()
    finally:
        svc.stop()
        thread.join(5)


def test_options_are_checked():
    for argv, field in [(["--nodes", "0"], "nodes"), (["--nodes", "1,1"], "nodes"), (["--nodes", "0,64"], "nodes"),
                        (["--directions", "1,2"], "directions"), (["--wheel-radius", "0"], "wheel_radius"),
                        (["--watchdog", "0"], "watchdog"), (["--firmware", "0.4"], None)]:
        with pytest.raises((ConfigError, SystemExit)) as info:
            parse(OdriveOptions, argv)
        if field:
            assert field in str(info.value)
    opts = parse(OdriveOptions, ["--directions=-1,1", "--gear-ratio", "2"])
    assert opts.geometry().to_motor((TURN, TURN)) == pytest.approx((-2.0, 2.0))


@pytest.mark.skipif(not multicast_works(), reason="UDP multicast does not loop back on this machine")
@pytest.mark.slow
def test_service_process_over_udp_multicast(spawn, buses):
    port = free_port()
    group = "239.74.163.2"
    with FakeOdrive("udp_multicast", group, (0, 1), udp_port=port) as fake:
        proc, endpoint = spawn.service("device", "--driver", "odrive", "--robot", "r1", "--interface",
                                       "udp_multicast", "--channel", group, "--udp-port", str(port),
                                       "--firmware", "0.6")
        r = connect(buses([endpoint]), None, fake)
        r.drive(0.5)
        assert fake.wait_until(lambda f: math.isclose(f.axis(0)["input_vel"], 0.5 / TURN, rel_tol=1e-6), 2.0)
        sent = time.monotonic()
        assert fake.wait_until(lambda f: zero_vel_after(f, 0, sent) is not None, 1.0)   # the watchdog
        proc.signal(signal.SIGTERM)
        assert proc.wait(5) == 0
        assert fake.wait_until(lambda f: all(f.axis(n)["state"] == AxisState.IDLE for n in (0, 1)), 2.0)
