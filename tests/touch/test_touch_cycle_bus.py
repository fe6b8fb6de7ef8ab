"""The touch cycle over the bus, as processes: sim-humanoid (poked), motions and touch — play, pick, touch, teach
by slider, touch again: the interpretation is a new program version and the robot is shown it
(docs/TOUCH.md §6)."""
from __future__ import annotations

import numpy as np
import pytest

from bodies import load_body
from support import wait_for, wait_status

# the soles stand on the floor, and the trunk's sides and the upper arms touch one another at rest (the model's
# self-contacts flicker): never part of a pattern
IGNORE = "*ank_roll/bottom,body_link/*,*_sho_pitch/*"


@pytest.mark.slow
def test_touch_cycle_over_the_bus(spawn, buses, tmp_path):
    names = list(load_body("op3").names)
    dev, dev_ep = spawn.service("device", "--driver", "sim-humanoid", "--robot", "op3", "--fixed-base")
    _, mot_ep = spawn.service("motions", "--robot", "op3", "--data-dir", str(tmp_path / "motions"),
                              "--connect", dev_ep)
    _, touch_ep = spawn.service("touch", "--robot", "op3", "--user", "ann", "--data-dir", str(tmp_path / "touch"),
                                "--close-after", "0.3", "--ignore", IGNORE, "--connect", dev_ep)
    bus = buses([dev_ep, mot_ep, touch_ep])
    for service in ("device", "motions", "touch"):
        wait_status(bus, service, "op3", 20)
    call = lambda s, op, req=None: bus.call(bus.keys.srv(s, "op3", op), req or {}, timeout=6)  # noqa: E731
    knee = names.index("l_knee")
    crouch = np.zeros((2, len(names)))
    crouch[1, knee] = 0.3
    call("motions", "put", {"program": {"name": "crouch", "kind": "keyframes", "t": [0.0, 0.6], "names": names,
                                        "points": crouch.tolist()}})
    call("motions", "play", {"name": "crouch", "on": "robot", "force": True})
    wait_for(lambda: (p := wait_status(bus, "motions", "op3")["last_play"]) and p["complete"], 5, "played")
    status = lambda: wait_status(bus, "touch", "op3")   # noqa: E731
    picked = call("touch", "pick", {"t": 0.6})
    # no kinematics turns the targets into commands here: the robot stood, and the context is what it did
    assert picked["keyframe"] and abs(picked["context"]["joints"]["l_knee"]) < 0.05
    call("device", "poke", {"sensor": "l_knee/back", "seconds": 0.4})
    s = wait_for(lambda: (s := status())["counts"]["patterns"] >= 1 and s, 5, "the first touch")
    assert s["last"]["known"] is False and s["last"]["touch"] == {"l_knee/back": pytest.approx(0.4, abs=0.05)}
    call("touch", "teach", {"on": True, "limp": False})
    assert call("touch", "slider", {"name": ["l_knee"], "position": [0.5]})["example"]   # it means knee + 0.2
    call("device", "poke", {"sensor": "l_knee/back", "seconds": 0.4})
    s = wait_for(lambda: (s := status())["counts"]["applied"] >= 1 and s, 5, "the second touch applied")
    assert s["last"]["version"] == 3 and s["last"]["modification"]["l_knee"] == pytest.approx(0.2, abs=0.04)
    got = call("motions", "get", {"name": "crouch"})
    assert got["current"] == 3 and got["program"]["points"][1][knee] == pytest.approx(0.7, abs=0.04)
    # the robot is shown it: commanded there (the hung robot's foot meets the floor before the knee gets there)
    wait_for(lambda: abs(wait_status(bus, "device", "op3")["goal"][knee] - got["program"]["points"][1][knee]) < 1e-6,
             3, "the new keyframe commanded")
    assert call("motions", "undo", {"name": "crouch"})["version"] == 2
