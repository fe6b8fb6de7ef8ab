"""The simulated devices in-process on Zenoh: sim-create "plays" action/<robot> as events on its state, and the
simulated spine takes commands in imitate (a person puppeting it live) as in play."""
import time

from common.config import parse
from services.devices.sim.service import SimCreateOptions, SimCreateService, SimServosOptions, SimServosService
from support import Collector, wait_for


def test_sim_create_plays_actions_as_events_on_its_state(serve, buses):
    served = serve(SimCreateService(parse(SimCreateOptions, ["--robot", "r1"])))
    bus = buses([served.endpoint])
    states = Collector()
    bus.subscribe("state", states, "r1")
    states.wait(1, timeout=10)
    assert "action" not in states.messages[-1]  # nothing played yet
    action = bus.publisher("action", "r1")
    wait_for(lambda: action.matched, 5, "sim-create subscribed to action/r1")
    sent = time.time()
    action.put({"t": sent, "action": "happy"})
    got = states.wait(1, timeout=5, where=lambda m: m.get("played") == {"happy": 1})[0]
    assert got["action"]["action"] == "happy" and got["action"]["t"] >= sent - 0.01
    action.put({"t": time.time(), "action": "sad"})
    got = states.wait(1, timeout=5, where=lambda m: m.get("played") == {"happy": 1, "sad": 1})[0]
    assert got["action"]["action"] == "sad"
    assert served.service.device_status()["played"] == {"happy": 1, "sad": 1}


def test_sim_servos_follow_commands_in_imitate_and_go_limp_in_idle(serve, buses):
    served = serve(SimServosService(parse(SimServosOptions, ["--robot", "spine", "--joints", "a,b"])))
    bus = buses([served.endpoint])
    joints = Collector()
    bus.subscribe("joints", joints, "spine")
    mode, cmd = bus.publisher("mode"), bus.publisher("cmd", "spine")
    wait_for(lambda: cmd.matched, 5, "sim-servos subscribed to cmd/spine")

    def command_until(where, timeout=5.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            cmd.put({"t": time.time(), "kind": "joints", "name": ["a", "b"], "position": [0.4, -0.2]})
            if where():
                return True
            time.sleep(0.05)  # a command stream at 20 Hz, under the watchdog's 0.25 s
        return False

    assert not command_until(lambda: served.service.commands > 0, 0.5)  # idle: limp, ignored
    mode.put({"t": time.time(), "mode": "imitate"})
    wait_for(lambda: served.service.mode == "imitate", 5, "imitate followed")
    assert command_until(lambda: abs(joints.messages[-1]["position"][0] - 0.4) < 1e-6)
    mode.put({"t": time.time(), "mode": "idle"})
    wait_for(lambda: served.service.device_status()["limp"], 5, "limp again in idle")
