"""Devices stay safe on their own (docs/SECURITY.md §6): even a command from the authorised identity does not
move a robot while the session's mode is ``idle``; the same command moves it in ``play`` (the control). A servo
chain stays limp; a wheeled base (sim-create, the Create on its emulator over a pty, the ODrive base on a fake
node) refuses ``drive`` and counts it, and stops at once when the mode becomes ``idle``, before its watchdog."""
from __future__ import annotations

import contextlib
import time
import uuid
from dataclasses import dataclass
from typing import Callable

import pytest

from common.config import parse
from services.devices.create import protocol as oi
from services.devices.create.emulator import CreateEmulator
from services.devices.create.service import CreateOptions, CreateService
from services.devices.odrive.fake_node import FakeOdrive
from services.devices.odrive.service import OdriveOptions, OdriveService
from services.devices.sim.service import SimCreateOptions, SimCreateService, SimServosOptions, SimServosService
from support import Collector, set_mode, wait_for

NAMES = ["head_tilt", "body_roll", "body_pan", "body_tilt"]


def test_a_servo_chain_refuses_to_move_in_idle(serve, buses):
    served = serve(SimServosService(SimServosOptions(robot="s1", max_speed=4.0)))
    bus = buses([served.endpoint])
    joints = Collector()
    bus.subscribe("joints", joints, "s1")
    cmd, mode = bus.publisher("cmd", "s1"), bus.publisher("mode")
    wait_for(lambda: cmd.matched and mode.matched, 5.0, "the device's subscriptions")
    joints.wait(1)
    device = served.service
    assert device.mode == "idle"
    command = {"kind": "joints", "name": NAMES, "position": [1.0, 1.0, 1.0, 1.0]}
    cmd.put({"t": time.time(), **command})
    wait_for(lambda: device.status()["ignored"] >= 1, 5.0, "the command refused in idle")
    joints.clear()
    joints.wait(5)
    assert all(p == 0.0 for m in joints.messages for p in m["position"])
    mode.put({"t": time.time(), "mode": "play"})
    wait_for(lambda: device.mode == "play", 5.0, "mode play")
    joints.clear()

    def moved() -> bool:
        cmd.put({"t": time.time(), **command})
        return any(m["position"][0] > 0.1 for m in joints.messages)

    wait_for(moved, 5.0, "the same command moving the chain in play", interval=0.05)


# --- wheeled bases ------------------------------------------------------------------------------------------

ROBOT = "g1"
WATCHDOG_S = 5.0  # far beyond the test: a stop on entering idle cannot be the watchdog's
AT_ONCE_S = 0.25  # "at once": before the default watchdog (0.25 s, docs/WIRE.md §4.2) would have stopped it
DRIVE = {"kind": "drive", "v": 0.3, "omega": 0.0}


@dataclass
class Base:
    """A wheeled base served in this process, and what its hardware (or simulated body) says."""

    service: object
    endpoint: str
    moving: Callable[[], bool]  # the wheels are commanded to turn, as the robot itself has it


def sim_create(serve, closing: contextlib.ExitStack) -> Base:
    served = serve(SimCreateService(SimCreateOptions(robot=ROBOT, watchdog=WATCHDOG_S)))
    return Base(served.service, served.endpoint, lambda: served.service.body.moving)


def create(serve, closing: contextlib.ExitStack) -> Base:
    emu = closing.enter_context(CreateEmulator())
    served = serve(CreateService(parse(CreateOptions, ["--robot", ROBOT, "--port", emu.port, "--profile", "create2",
                                                       "--watchdog", str(WATCHDOG_S)])))

    def moving() -> bool:  # the last Drive Direct the robot received says what its wheels do
        drives = [c for c in emu.commands() if c[0] == oi.DRIVE_DIRECT]
        return bool(drives) and drives[-1] != bytes([oi.DRIVE_DIRECT, 0, 0, 0, 0])

    return Base(served.service, served.endpoint, moving)


def odrive(serve, closing: contextlib.ExitStack) -> Base:
    channel = f"idle-{uuid.uuid4().hex[:8]}"
    fake = closing.enter_context(FakeOdrive("virtual", channel, (0, 1)))
    served = serve(OdriveService(parse(OdriveOptions, ["--robot", ROBOT, "--interface", "virtual", "--channel",
                                                       channel, "--watchdog", str(WATCHDOG_S)])))
    return Base(served.service, served.endpoint, lambda: any(fake.axis(n)["input_vel"] != 0.0 for n in (0, 1)))


@pytest.fixture
def closing():
    with contextlib.ExitStack() as stack:
        yield stack


@pytest.mark.parametrize("make", [sim_create, create, odrive], ids=["sim-create", "create", "odrive"])
def test_a_wheeled_base_refuses_to_drive_in_idle_and_stops_at_once_on_idle(closing, serve, buses, make):
    base = make(serve, closing)
    device = base.service
    bus = buses([base.endpoint])
    states = Collector()
    bus.subscribe("state", states, ROBOT)
    cmd, mode = bus.publisher("cmd", ROBOT), bus.publisher("mode")
    wait_for(lambda: cmd.matched and mode.matched, 5.0, "the device's subscriptions")
    states.wait(where=lambda m: m["ok"])  # connected (and, for the ODrive, in closed loop)

    def ticks_pass(n: int = 5) -> None:
        """Let the loop tick ``n`` times: a drive it had taken would be applied by then."""
        t = device.loop.ticks
        wait_for(lambda: device.loop.ticks >= t + n, 5.0, f"{n} ticks")

    # idle: refused and counted, and the robot does not move
    assert device.mode == "idle"
    cmd.put({"t": time.time(), **DRIVE})
    wait_for(lambda: device.status()["refused_idle"] == 1, 5.0, "the drive refused in idle")
    ticks_pass()
    assert not base.moving()

    # play: the same command moves it (the control)
    set_mode(bus, mode, "play", "device", ROBOT)

    def moved() -> bool:
        cmd.put({"t": time.time(), **DRIVE})
        return base.moving()

    wait_for(moved, 5.0, "the same drive moving the robot in play", interval=0.05)
    assert device.status()["refused_idle"] == 1

    # back to idle while it drives: stopped at once, not by the watchdog; a drive after it is refused
    sent = time.monotonic()
    mode.put({"t": time.time(), "mode": "idle"})
    wait_for(lambda: not base.moving(), 2.0, "the robot stopped on entering idle", interval=0.002)
    stopped_s = time.monotonic() - sent
    print(f"{device.driver_name}: stopped {stopped_s * 1000:.1f} ms after mode idle was put")
    assert stopped_s < AT_ONCE_S
    cmd.put({"t": time.time(), **DRIVE})
    wait_for(lambda: device.status()["refused_idle"] == 2, 5.0, "the drive refused in idle again")
    ticks_pass()
    assert not base.moving()
    assert device.mode == "idle" and device.status()["watchdog_trips"] == 0
