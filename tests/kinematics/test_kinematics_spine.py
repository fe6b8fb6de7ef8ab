from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from services.devices.sim.servo_chain import ServoChain
from bodies import Joint, SpineBody
from services.kinematics.profiles import SpineProfile, load_spine_profile
from services.kinematics.spine import MIN_VELOCITY, JointTargetError, JointsTarget, SpineModel, weight_delta

TICK = 1.0 / 40.0
SPINE = load_spine_profile("spine")
ONE = SpineProfile(body=SpineBody(name="one", joints=(Joint("j", -1.0, 1.0, 4.0),)))


def target(position, delta, names=("j",), dt=TICK):
    return {"kind": "joints", "name": list(names), "position": list(position), "delta": list(delta), "dt": dt}


def test_the_80_150_rule():
    model = SpineModel(ONE)
    # toward the target position (0.5 from 0.0): amplified to 150%
    assert model.command(target([0.5], [0.01]), [0.0]).position[0] == pytest.approx(0.015)
    # away from it: damped to 80%
    assert model.command(target([0.5], [-0.01]), [0.0]).position[0] == pytest.approx(-0.008)
    # the target below the current position flips the sense
    assert model.command(target([-0.5], [-0.01]), [0.2]).position[0] == pytest.approx(0.2 - 0.015)
    # at the target every motion moves away from it
    assert model.command(target([0.3], [0.01]), [0.3]).position[0] == pytest.approx(0.308)
    assert model.command(target([0.3], [0.0]), [0.1]).position[0] == pytest.approx(0.1)
    assert weight_delta(0.02, 0.0, 1.0, 0.8, 1.5) == pytest.approx(0.03)


def test_delta_is_applied_at_the_current_position():
    model = SpineModel(ONE)
    # the taught moment was at 0.9; the joint is at -0.4: the delta happens here, not a jump to 0.9
    cmd = model.command(target([0.9], [0.01]), {"j": -0.4})
    assert cmd.position[0] == pytest.approx(-0.4 + 0.015)


def test_joint_limit_clamp():
    model = SpineModel(ONE)
    assert model.command(target([1.0], [0.05]), [0.99]).position[0] == 1.0
    assert model.command(target([-1.0], [-0.05]), [-0.99]).position[0] == -1.0


def test_joint_speed_clamp():
    model = SpineModel(ONE)
    cmd = model.command(target([1.0], [0.5]), [0.0])
    assert cmd.position[0] == pytest.approx(4.0 * TICK)
    assert cmd.velocity[0] == pytest.approx(4.0)


def test_a_joint_outside_its_range_comes_back_no_faster_than_its_speed():
    model = SpineModel(ONE)
    cmd = model.command(target([0.0], [0.0]), [1.5])  # moved by hand beyond the limit
    assert cmd.position[0] == pytest.approx(1.5 - 4.0 * TICK)


@settings(max_examples=200)
@given(
    st.lists(st.floats(-1.2, 1.2), min_size=4, max_size=4),
    st.lists(st.floats(-1, 1), min_size=4, max_size=4),
    st.lists(st.floats(-0.5, 0.5), min_size=4, max_size=4),
)
def test_every_goal_is_within_limits_and_speed(current, position, delta):
    model = SpineModel(SPINE)
    cmd = model.command(target(position, delta, SPINE.names), current)
    assert cmd.name == SPINE.names
    for j, c, g, v in zip(SPINE.joints, current, cmd.position, cmd.velocity):
        assert abs(g - c) <= j.max_speed * TICK + 1e-9
        if j.lower <= c <= j.upper:
            assert j.lower <= g <= j.upper
        assert MIN_VELOCITY <= v <= j.max_speed


def test_names_are_matched_not_positions():
    model = SpineModel(SPINE)
    cur = {n: 0.0 for n in SPINE.names}
    cmd = model.command(target([0.5, 0.5], [0.01, 0.02], names=("body_pan", "tail")), cur)
    got = dict(zip(cmd.name, cmd.position))
    assert got["body_pan"] == pytest.approx(0.015)
    assert got["head_tilt"] == 0.0  # not in the target: holds
    assert "tail" not in got  # unknown: ignored
    assert all(v >= MIN_VELOCITY for v in cmd.velocity)


def test_bad_targets_name_the_field():
    model = SpineModel(ONE)
    with pytest.raises(JointTargetError, match="delta"):
        model.command(target([0.5], [0.1, 0.2]), [0.0])
    with pytest.raises(JointTargetError, match="position"):
        model.command(target([math.nan], [0.1]), [0.0])
    with pytest.raises(JointTargetError, match="dt"):
        model.command(target([0.5], [0.1], dt=-1), [0.0])
    with pytest.raises(JointTargetError, match="name"):
        model.command({**target([0.5], [0.1]), "name": "j"}, [0.0])
    with pytest.raises(JointTargetError, match="current"):
        model.command(target([0.5], [0.1]), [0.0, 1.0])
    with pytest.raises(JointTargetError, match="current"):
        model.command(target([0.5], [0.1]), {"k": 0.0})
    assert isinstance(JointsTarget.coerce(target([0.5], [0.1])), JointsTarget)


def test_closed_loop_keeps_the_motion_and_drifts_to_the_taught_pose():
    """A sway taught around 0.4 rad, replayed on a joint starting at -0.4: it sways and comes over."""
    model = SpineModel(ONE)
    chain = ServoChain(["j"], [(-1.0, 1.0)], 4.0, initial=[-0.4])
    t = 0.0
    chain.step(t)
    swing = []
    for k in range(400):
        taught = 0.4 + 0.1 * math.sin(2 * math.pi * k * TICK)
        nxt = 0.4 + 0.1 * math.sin(2 * math.pi * (k + 1) * TICK)
        cmd = model.command(target([taught], [nxt - taught]), chain.positions, now=t)
        chain.command(cmd.position, t, velocity=cmd.velocity)
        t += TICK
        chain.step(t)
        swing.append(chain.positions[0])
    last_second = swing[-40:]
    assert abs(sum(last_second) / 40 - 0.4) < 0.05  # came over to the taught pose
    assert max(last_second) - min(last_second) > 0.1  # and still sways
