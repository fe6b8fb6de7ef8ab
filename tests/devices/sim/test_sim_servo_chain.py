from __future__ import annotations

import numpy as np
import pytest

from services.devices.sim.servo_chain import ServoChain

NAMES = ["head_tilt", "body_roll", "body_pan", "body_tilt"]
LIMITS = {"head_tilt": (-0.8, 0.8), "body_roll": (-0.6, 0.6), "body_pan": (-1.0, 1.0), "body_tilt": (-0.6, 0.6)}


def chain(**kw) -> ServoChain:
    c = ServoChain(NAMES, LIMITS, 4.0, **kw)
    c.step(0.0)
    return c


def test_reaches_the_goal_at_the_speed_limit():
    c = chain()
    c.command([0.4, 0.0, 0.0, 0.0], 0.0)
    c.step(0.05)
    assert c.positions[0] == pytest.approx(0.2)
    assert c.velocities[0] == pytest.approx(4.0)
    c.step(0.2)
    assert c.positions[0] == pytest.approx(0.4)
    c.step(0.3)
    assert c.velocities[0] == 0.0


def test_never_exceeds_its_speed_limit_and_stays_within_limits():
    rng = np.random.default_rng(7)
    c = chain()
    t = 0.0
    for _ in range(500):
        goal = rng.uniform(-2.0, 2.0, 4)
        vel = rng.uniform(0.5, 10.0, 4) if rng.random() < 0.5 else None
        c.command(list(goal), t, velocity=None if vel is None else list(vel))
        before = c.positions
        dt = rng.uniform(0.001, 0.1)
        t += dt
        c.step(t)
        for i, (a, b) in enumerate(zip(before, c.positions)):
            cap = 4.0 if vel is None else min(4.0, vel[i])
            assert abs(b - a) <= cap * dt + 1e-12
            lo, hi = LIMITS[NAMES[i]]
            assert lo <= b <= hi


def test_commands_by_name_may_name_a_subset():
    c = chain()
    c.command({"body_pan": 0.1}, 0.0)
    c.step(1.0)
    assert c.positions == pytest.approx((0.0, 0.0, 0.1, 0.0))
    with pytest.raises(ValueError, match="tail"):
        c.command({"tail": 0.1}, 1.0)
    with pytest.raises(ValueError, match="position"):
        c.command([0.1, 0.2], 1.0)


def test_limp_ignores_commands_and_is_moved_by_hand():
    c = chain()
    c.set_limp(True, 0.0)
    assert c.command([0.5, 0.5, 0.5, 0.5], 0.0) is False
    c.step(1.0)
    assert c.positions == (0.0, 0.0, 0.0, 0.0)
    assert c.move_by_hand({"head_tilt": 0.3, "body_roll": 5.0}, 1.0) is True
    assert c.positions[:2] == (0.3, 0.6)  # by hand, still within the limits
    c.step(2.0)
    assert c.positions[:2] == (0.3, 0.6)  # a limp servo holds where it is put
    assert c.state()["position"][:2] == [0.3, 0.6]
    # torque on again: it holds there, and takes commands again
    c.set_limp(False, 2.0)
    c.step(3.0)
    assert c.positions[:2] == (0.3, 0.6)
    assert c.move_by_hand([0.0] * 4, 3.0) is False
    assert c.command([0.0] * 4, 3.0) is True
    c.step(4.0)
    assert c.positions == (0.0, 0.0, 0.0, 0.0)


def test_starts_limp_and_clamps_its_start():
    c = ServoChain(NAMES, list(LIMITS.values()), [1.0, 2.0, 3.0, 4.0], initial=[2.0, 0.0, 0.0, 0.0], limp=True)
    assert c.limp and c.positions[0] == 0.8
    assert c.max_speed == (1.0, 2.0, 3.0, 4.0)


def test_bad_construction_is_refused():
    with pytest.raises(ValueError, match="limits"):
        ServoChain(NAMES, {"head_tilt": (0, 1)}, 1.0)
    with pytest.raises(ValueError, match="max_speed"):
        ServoChain(NAMES, LIMITS, 0.0)
    with pytest.raises(ValueError, match="joints"):
        ServoChain(["a", "a"], [(0, 1), (0, 1)], 1.0)
    with pytest.raises(ValueError, match="limits"):
        ServoChain(["a"], [(1, 0)], 1.0)
