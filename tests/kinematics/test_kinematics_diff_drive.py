from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.diff_drive import wheel_speeds
from common.geometry import compose, integrate_arc, relative
from services.devices.sim.diff_drive_body import DiffDriveBody, DiffDriveBodyConfig
from services.kinematics.diff_drive import (
    DiffDriveModel,
    PlanarTarget,
    TargetError,
    arc_to_point,
    blend,
    clamp_to_profile,
    high_frequency_command,
    localisation_correction,
    look_error,
    low_frequency_command,
)
from services.kinematics.profiles import DiffDriveProfile, load_diff_drive_profile

CREATE = load_diff_drive_profile("create")
TICK = 1.0 / 40.0
coord = st.floats(-3.0, 3.0, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


def close(a, b, tol=1e-9):
    return all(abs(x - y) <= tol for x, y in zip(a, b))


# ---------------------------------------------------------------------------------------- poses


@given(coord, coord, angle, coord, coord, angle)
def test_relative_undoes_compose(ax, ay, at, bx, by, bt):
    a, b = (ax, ay, at), (bx, by, bt)
    back = compose(a, relative(a, b))
    assert close(back[:2], b[:2], 1e-9)
    assert abs(math.remainder(back[2] - bt, 2 * math.pi)) < 1e-9


# ---------------------------------------------------------------------------------------- arcs


def test_arc_formula_on_known_points():
    assert arc_to_point(1.0, 0.0, 0.5) == (2.0, 0.0)
    v, w = arc_to_point(0.0, 1.0, 0.5)  # half circle of radius 0.5: length pi/2 in 0.5 s
    assert v == pytest.approx(math.pi) and w == pytest.approx(2 * math.pi)
    v, w = arc_to_point(0.0, -1.0, 0.5)
    assert v == pytest.approx(math.pi) and w == pytest.approx(-2 * math.pi)
    assert arc_to_point(0.0, 0.0, 0.5) == (0.0, 0.0)
    assert arc_to_point(-1.0, 0.0, 0.5) == (-2.0, 0.0)  # straight back in reverse
    with pytest.raises(ValueError, match="horizon_s"):
        arc_to_point(1.0, 0.0, 0.0)


@settings(max_examples=200)
@given(st.floats(-2, 2), st.floats(-2, 2), st.booleans())
def test_arc_ends_on_the_point(dx, dy, reverse):
    if math.hypot(dx, dy) < 1e-3 or (not reverse and dx < 0):
        return
    v, w = arc_to_point(dx, dy, 0.5, reverse)
    end = integrate_arc((0.0, 0.0, 0.0), v, w, 0.5)
    assert close(end[:2], (dx, dy), 1e-6)
    assert (v < 0) == (reverse and dx < 0)


def test_reverse_is_shorter_for_points_behind():
    for dx, dy in [(-0.5, 0.3), (-1.0, -0.2), (-0.2, 0.9)]:
        v_rev, _ = arc_to_point(dx, dy, 0.5, True)
        v_fwd, _ = arc_to_point(dx, dy, 0.5, False)
        assert v_rev < 0 and v_fwd == 0.0  # forward-only turns on the spot first
    # in front, reverse is never used
    assert arc_to_point(0.4, -0.3, 0.5, True)[0] > 0


def test_forward_only_turns_toward_a_point_behind():
    v, w = arc_to_point(-1.0, 0.2, 0.5, allow_reverse=False)
    assert v == 0.0 and w > 0
    v, w = arc_to_point(-1.0, -0.2, 0.5, allow_reverse=False)
    assert v == 0.0 and w < 0


def drive_to(goal_xy, profile: DiffDriveProfile, start=(0.0, 0.0, 0.0), seconds=12.0):
    body = DiffDriveBody(DiffDriveBodyConfig(wheel_base=profile.wheel_base, initial_pose=start))
    prev = (0.0, 0.0)
    t = 0.0
    body.step(t)
    while t < seconds:
        gx, gy, _ = relative(body.pose, (goal_xy[0], goal_xy[1], 0.0))
        v, w = arc_to_point(gx, gy, profile.horizon_s, profile.allow_reverse)
        prev = clamp_to_profile(v, w, profile, prev, TICK)
        body.command(prev[0], prev[1], t)
        t += TICK
        body.step(t)
    return body


@pytest.mark.parametrize(
    "goal", [(1.0, 0.0), (0.5, 0.5), (0.0, 1.0), (1.2, -0.7), (-0.8, 0.2), (-1.0, 0.0), (-0.5, -0.6), (0.05, 0.02)]
)
def test_closed_loop_reaches_points(goal):
    body = drive_to(goal, CREATE, start=(0.3, -0.2, 0.4))
    # the goal is given in the world; the robot starts elsewhere, turned
    assert math.hypot(body.pose[0] - goal[0], body.pose[1] - goal[1]) < 0.02


def test_closed_loop_reaches_points_behind_in_reverse():
    body = drive_to((-1.0, 0.3), CREATE)
    assert math.hypot(body.pose[0] + 1.0, body.pose[1] - 0.3) < 0.02
    # it backed there: the heading stayed on the forward side
    assert abs(body.pose[2]) < math.pi / 2


def test_closed_loop_reaches_points_behind_forward_only():
    forward = replace(CREATE, allow_reverse=False)
    body = drive_to((-1.0, 0.3), forward)
    assert math.hypot(body.pose[0] + 1.0, body.pose[1] - 0.3) < 0.02


def test_low_frequency_aims_at_the_leader_relative_goal():
    leader = (1.0, 1.0, math.pi / 2)
    rel = (-0.5, 0.0, 0.0)  # half a metre behind the leader: world (1.0, 0.5)
    robot = (1.0, 0.0, math.pi / 2)  # facing it, 0.5 m short
    v, w = low_frequency_command(robot, leader, rel, 0.5)
    assert v == pytest.approx(1.0) and w == pytest.approx(0.0, abs=1e-12)


# ---------------------------------------------------------------------------------------- deltas


@settings(max_examples=200)
@given(st.floats(-0.5, 0.5), st.floats(-4, 4))
def test_high_frequency_reproduces_a_unicycle_delta_exactly(v, w):
    delta = relative((0.0, 0.0, 0.0), integrate_arc((0.0, 0.0, 0.0), v, w, TICK))
    hv, hw = high_frequency_command(delta, TICK)
    assert hv == pytest.approx(v, abs=1e-9) and hw == pytest.approx(w, abs=1e-9)


def test_high_frequency_drops_sideways_motion():
    assert high_frequency_command((0.0, 0.01, 0.0), TICK) == pytest.approx((0.0, 0.0))
    v, w = high_frequency_command((0.01, 0.004, 0.0), TICK)
    assert v == pytest.approx(0.4) and w == 0.0
    with pytest.raises(ValueError, match="dt"):
        high_frequency_command((0.01, 0.0, 0.0), 0.0)


def fit_circle(xy: np.ndarray) -> tuple[float, float, float]:
    x, y = xy[:, 0], xy[:, 1]
    a = np.stack([x, y, np.ones_like(x)], axis=1)
    sol, *_ = np.linalg.lstsq(a, x * x + y * y, rcond=None)
    cx, cy = sol[0] / 2, sol[1] / 2
    return cx, cy, math.sqrt(sol[2] + cx * cx + cy * cy)


def test_circle_taught_at_one_place_is_drawn_at_another():
    radius, speed = 0.5, 0.25
    taught = [(0.0, 0.0, 0.0)]
    for _ in range(int(2 * math.pi * radius / speed / TICK) + 1):
        taught.append(integrate_arc(taught[-1], speed, speed / radius, TICK))
    deltas = [relative(a, b) for a, b in zip(taught, taught[1:])]
    start = (1.5, -1.0, 2.0)
    body = DiffDriveBody(DiffDriveBodyConfig(initial_pose=start))
    model = DiffDriveModel(CREATE, ratio_high=1.0)
    path = []
    t = 0.0
    body.step(t)
    for d in deltas:
        target = {"rel": [0.0, 0.0, 0.0], "delta": list(d), "dt": TICK}
        body.command(*model.command(target, body.pose, (0.0, 0.0, 0.0), t), t)
        t += TICK
        body.step(t)
        path.append(body.pose[:2])
    cx, cy, r = fit_circle(np.array(path[20:]))  # after the start-up ramp
    assert r == pytest.approx(radius, rel=0.05)
    assert math.hypot(cx - 0.0, cy - 0.5) > 1.0  # not where it was taught
    # drawn from the current place: the circle passes (near) the start
    assert abs(math.hypot(start[0] - cx, start[1] - cy) - r) < 0.05


# ---------------------------------------------------------------------------------------- blend and clamps


def test_blend():
    assert blend((1.0, 2.0), (0.0, 0.0), 0.7) == pytest.approx((0.7, 1.4))
    assert blend((1.0, 2.0), (3.0, -1.0), 0.0) == (3.0, -1.0)
    assert blend((1.0, 2.0), (3.0, -1.0), 1.0) == (1.0, 2.0)
    with pytest.raises(ValueError, match="ratio_high"):
        blend((0, 0), (0, 0), 1.2)


@settings(max_examples=200)
@given(st.floats(-3, 3), st.floats(-20, 20))
def test_wheel_clamp_keeps_curvature(v, w):
    cv, cw = clamp_to_profile(v, w, CREATE)
    left, right = wheel_speeds(cv, cw, CREATE.wheel_base)
    assert max(abs(left), abs(right)) <= CREATE.max_wheel_speed + 1e-9
    assert cv * w == pytest.approx(cw * v, abs=1e-9)  # same ratio omega/v
    assert abs(cv) <= abs(v) + 1e-12 and abs(cw) <= abs(w) + 1e-12


def test_wheel_clamp_examples():
    assert clamp_to_profile(1.0, 0.0, CREATE) == (0.5, 0.0)
    v, w = clamp_to_profile(0.0, 10.0, CREATE)  # spin: each wheel at 0.5 m/s
    assert v == 0.0 and w == pytest.approx(2 * 0.5 / 0.26)
    assert clamp_to_profile(0.2, 0.5, CREATE) == (0.2, 0.5)  # within limits: untouched


@settings(max_examples=200)
@given(st.floats(-0.5, 0.5), st.floats(-3, 3), st.floats(-1, 1), st.floats(-5, 5), st.floats(0.001, 0.1))
def test_acceleration_limit(pv, pw, v, w, dt):
    prev = clamp_to_profile(pv, pw, CREATE)
    cmd = clamp_to_profile(v, w, CREATE, prev, dt)
    pl, pr = wheel_speeds(*prev, CREATE.wheel_base)
    left, right = wheel_speeds(*cmd, CREATE.wheel_base)
    assert abs(left - pl) <= CREATE.max_accel * dt + 1e-9
    assert abs(right - pr) <= CREATE.max_accel * dt + 1e-9
    assert max(abs(left), abs(right)) <= CREATE.max_wheel_speed + 1e-9


def test_acceleration_limit_example_and_no_reverse():
    assert clamp_to_profile(0.5, 0.0, CREATE, (0.0, 0.0), 0.1) == pytest.approx((0.1, 0.0))
    assert clamp_to_profile(0.5, 0.0, CREATE, (0.3, 0.0), 0.0) == pytest.approx((0.3, 0.0))
    forward = replace(CREATE, allow_reverse=False)
    assert clamp_to_profile(-0.3, 1.0, forward) == (0.0, 1.0)
    with pytest.raises(ValueError):
        clamp_to_profile(float("nan"), 0.0, CREATE)


# ---------------------------------------------------------------------------------------- the model


AVERAGE = replace(CREATE, blend="average", horizon_s=0.5, deadband_m=0.0)  # seed 000's blend, word for word


def test_model_blends_then_clamps_and_remembers():
    model = DiffDriveModel(AVERAGE)
    assert model.ratio_high == 0.7
    target = PlanarTarget(rel=(-0.8, 0.0, 0.0), delta=(0.01, 0.0, 0.0), dt=TICK)
    leader, robot = (1.0, 0.0, 0.0), (0.0, 0.0, 0.0)
    v0, w0 = model.command(target, robot, leader, now=10.0)
    # from rest: one tick of acceleration at most
    assert v0 == pytest.approx(CREATE.max_accel * TICK) and w0 == pytest.approx(0.0)
    v1, _ = model.command(target, robot, leader, now=10.0 + TICK)
    assert v1 == pytest.approx(2 * CREATE.max_accel * TICK)
    for k in range(2, 80):
        model.command(target, robot, leader, now=10.0 + k * TICK)
    high, low = high_frequency_command(target.delta, TICK), low_frequency_command(robot, leader, target.rel, 0.5)
    assert model.last_command == pytest.approx(blend(high, low, 0.7))  # settled: 0.7·0.4 + 0.3·0.4
    # after a silence as long as the device watchdog the robot is standing: ramp again from zero
    v, _ = model.command(target, robot, leader, now=100.0)
    assert v == pytest.approx(CREATE.max_accel * TICK)
    model.reset()
    assert model.last_command == (0.0, 0.0)


def settled(model: DiffDriveModel, target: PlanarTarget, robot, leader, ticks: int = 80):
    for k in range(ticks):
        model.command(target, robot, leader, now=10.0 + k * TICK)
    return model.last_command


def test_correction_blend_keeps_the_texture_whole_near_the_goal():
    weave = PlanarTarget(rel=(-0.8, 0.3, 0.0), delta=(0.005, 0.0, 0.02), dt=TICK)  # 0.2 m/s, 0.8 rad/s
    leader = (1.0, 0.0, 0.0)
    # 0.36 m from the goal (0.2, 0.3): inside the 1 m deadband; turned so that it sees the leader at the bearing
    # the teacher saw it (no look correction either)
    robot = (0.4, 0.0, math.atan2(0.3, 0.8))
    high = high_frequency_command(weave.delta, TICK)
    assert settled(DiffDriveModel(CREATE), weave, robot, leader) == pytest.approx(high)
    # seed 000's average scales the same texture down toward a near-zero pull
    v, w = settled(DiffDriveModel(replace(CREATE, blend="average", deadband_m=0.15)), weave, robot, leader)
    assert abs(w) < 0.75 * high[1]


def test_correction_blend_pulls_toward_a_far_goal_and_fades_in():
    still = PlanarTarget(rel=(-0.8, 0.0, 0.0), delta=(0.0, 0.0, 0.0), dt=TICK)
    leader = (3.0, 0.0, 0.0)  # goal (2.2, 0, 0): straight ahead of the robot
    near = settled(DiffDriveModel(CREATE), still, (1.1, 0.0, 0.0), leader)  # 1.1 m off: just past the deadband
    far = settled(DiffDriveModel(CREATE), still, (0.2, 0.0, 0.0), leader)  # 2.0 m off
    assert 0.0 < near[0] < far[0]
    # the correction: the 1 s arc's 2 m/s faded by (2.0 - 1.0) / 2.0 to 1 m/s, capped by the wheels at 0.5 m/s;
    # the blend passes 30% of it
    assert far == pytest.approx((0.3 * CREATE.max_wheel_speed, 0.0))
    cv, _ = localisation_correction((0.2, 0.0, 0.0), leader, still.rel, 1.0, True, 1.0)
    assert cv == pytest.approx(1.0)
    assert localisation_correction((1.5, 0.0, 0.0), leader, still.rel, 1.0, True, 1.0) == (0.0, 0.0)


def test_look_error_is_the_turn_that_shows_the_leader_where_the_teacher_saw_it():
    leader = (2.0, 0.0, math.pi)
    # the teacher stood 1 m in front of the leader, facing it: the leader straight ahead
    facing = (1.0, 0.0, math.pi)
    assert look_error((0.0, 0.0, 0.0), leader, facing) == pytest.approx(0.0)
    # the robot looks 0.5 rad to the left of the leader: turn right
    assert look_error((0.0, 0.0, 0.5), leader, facing) == pytest.approx(-0.5)
    # it holds off the teacher's spot too: 0.6 m to the side, the robot still has to face the leader
    assert look_error((0.0, 0.6, math.atan2(-0.6, 2.0)), leader, facing) == pytest.approx(0.0, abs=1e-12)
    # no bearing on top of the leader
    assert look_error((2.0, 0.05, 1.0), leader, facing) == 0.0


def test_correction_blend_turns_toward_the_leader_with_a_still_texture():
    still = PlanarTarget(rel=(1.0, 0.0, math.pi), delta=(0.0, 0.0, 0.0), dt=TICK)  # facing the leader, 1 m
    leader = (2.0, 0.0, math.pi)
    robot = (1.0, 0.0, 0.5)  # on its spot, looking 0.5 rad left of the leader
    v, w = settled(DiffDriveModel(CREATE), still, robot, leader)
    assert v == pytest.approx(0.0, abs=1e-9)
    assert w == pytest.approx(0.3 * CREATE.look_gain * -0.5)
    assert settled(DiffDriveModel(replace(CREATE, look_gain=0.0)), still, robot, leader) == pytest.approx((0, 0))


def test_model_accepts_message_maps_and_names_bad_fields():
    model = DiffDriveModel(CREATE, ratio_high=1.0)
    msg = {"t": 1.0, "kind": "planar", "leader": "person", "rel": [0, 0, 0], "delta": [0.001, 0, 0], "dt": TICK}
    assert model.command(msg, (0, 0, 0), (0, 0, 0), now=0.0)[0] == pytest.approx(0.025)
    for bad, field in [
        ({k: v for k, v in msg.items() if k != "delta"}, "delta"),
        ({**msg, "rel": [0, 0]}, "rel"),
        ({**msg, "rel": [0, float("inf"), 0]}, "rel"),
        ({**msg, "dt": 0.0}, "dt"),
        ({**msg, "dt": "soon"}, "dt"),
        ({**msg, "delta": "abc"}, "delta"),
    ]:
        with pytest.raises(TargetError, match=field):
            model.command(bad, (0, 0, 0), (0, 0, 0), now=1.0)
    with pytest.raises(ValueError, match="ratio_high"):
        DiffDriveModel(CREATE, ratio_high=-0.1)


def test_pursuit_reference_settles_one_metre_from_a_still_leader():
    from services.devices.sim.diff_drive_body import DiffDriveBody, DiffDriveBodyConfig
    from services.kinematics.profiles import load_diff_drive_profile
    from services.kinematics.pursuit import Pursuit

    profile = load_diff_drive_profile("create")
    body = DiffDriveBody(DiffDriveBodyConfig(initial_pose=(-2.0, 1.0, 0.0)))
    pursuit = Pursuit(profile)
    leader = (1.0, 0.0, 0.0)
    dt = 0.025
    for k in range(40 * 20):
        body.step(k * dt)
        v, omega = pursuit.command(body.pose, leader, dt)
        body.command(v, omega, k * dt)
    x, y, _ = body.pose
    assert math.hypot(x - leader[0], y - leader[1]) == pytest.approx(1.0, abs=0.06)


def test_a_validated_target_message_is_taken_as_coerce_takes_it():
    from common import messages
    msg = messages.decode("target", messages.encode("target", {
        "t": 1.0, "kind": "planar", "leader": "p", "rel": [0.4, -0.8, 1], "delta": [0.01, 0.002, 0.03], "dt": 0.025,
        "dataset": "d", "frame": 3}))
    assert PlanarTarget.of_message(msg) == PlanarTarget.coerce(msg)
    model, other = DiffDriveModel(DiffDriveProfile()), DiffDriveModel(DiffDriveProfile())
    assert model.command(PlanarTarget.of_message(msg), (0.1, 0.2, 0.3), (1.0, 0.5, 2.0), 1.0) == \
        other.command(msg, (0.1, 0.2, 0.3), (1.0, 0.5, 2.0), 1.0)
