"""Devices stay safe on their own (docs/SECURITY.md §6): even a command from the authorised identity does not
move a servo chain while the session's mode is ``idle``; the same command moves it in ``play`` (the control)."""
from __future__ import annotations

import time

from services.devices.sim.service import SimServosOptions, SimServosService
from support import Collector, wait_for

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
