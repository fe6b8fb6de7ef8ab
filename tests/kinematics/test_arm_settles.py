"""The arm model at a target out of reach comes to rest and keeps its flag (it used to chatter: near the
stretched arm's singularity each linear step overshot, the joints jumped between two poses at their speed limit
every tick and ``unreachable`` flickered with them)."""
from __future__ import annotations

import numpy as np

from services.kinematics.arm import ArmModel, ArmProfile

TICK = 1.0 / 40.0


def test_an_unreachable_target_ends_in_a_still_pose_always_flagged():
    arm = ArmModel(ArmProfile())
    q = np.array([0.4, -0.2, 0.2, 0.7, 0.0, 0.0])
    start = float(np.linalg.norm(arm.fk(q)[0] - [0.6, 0.0, 0.2]))
    steps, flags = [], []
    for _ in range(200):  # 5 s at 40 Hz
        out = np.array(arm.command({"kind": "effector", "position": [0.6, 0.0, 0.2]}, q, TICK).position)
        steps.append(float(np.abs(out - q).max()))
        flags.append(arm.unreachable)
        q = out
    assert max(steps[-100:]) < 1e-6          # the last 2.5 s: no motion at all
    assert all(flags[-100:])                 # and flagged on every tick
    assert np.all(q >= arm.lower) and np.all(q <= arm.upper)
    assert arm.distance_m < start - 0.1      # it did stretch toward the target
    assert arm.status()["backtracked"] > 0
