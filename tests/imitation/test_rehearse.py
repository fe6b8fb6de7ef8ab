"""Rehearsal (seed 004's mental rehearsal; docs/IMITATION.md §4): the arm model's IK and FK perform a path without
a robot; a reachable path is predicted on its goal, an unreachable stretch is reported with its times, and the
prediction is what the simulated arm then does."""
import math

import numpy as np
import pytest

from bodies import load_body
from services.devices.sim.mujoco_sim import BodySim
from services.kinematics.arm import ArmModel, ArmProfile
from services.kinematics.imitation.rehearse import RATE_HZ, ServoModel, path_distance, rehearse


@pytest.fixture(scope="module")
def model():
    return ArmModel(ArmProfile())


def circle(centre=(0.22, -0.05, 0.13), r=0.03, seconds=3.0, fps=30.0):
    t = np.arange(0, seconds, 1 / fps)
    a = 2 * math.pi * t / seconds
    return t, np.array(centre) + r * np.column_stack([np.zeros_like(a), np.cos(a), np.sin(a)])


def perform(model, plan):
    """The simulated arm (the sim-arm device's simulation) following the rehearsed goals as the kinematics
    drives it: each tick a command from the joints it reads."""
    sim = BodySim(load_body("so101"), touch=False)
    model.reset()
    done = []
    for goal in plan.goal:
        cmd = model.command({"kind": "effector", "position": goal.tolist()}, sim.positions(), 1 / RATE_HZ)
        sim.command(dict(zip(cmd.name, cmd.position)), dict(zip(cmd.name, cmd.velocity)))
        sim.step(1 / RATE_HZ)
        done.append(sim.effector())
    model.reset()
    return np.array(done)


def test_a_reachable_path_is_predicted_on_its_goal_and_the_robot_then_does_it(model):
    t, pts = circle()
    plan = rehearse(model, t, pts)
    assert plan.reachable and plan.unreachable == [] and 0.2 < plan.lead_in_s < 1.0
    settled = plan.t >= 1.0   # the rest pose is 0.3 m away: the first second is the way there
    assert plan.error[settled].max() < 0.003
    assert model.q is None      # the model's last command was not left behind for the robot
    # the simulated arm, driven toward the same goals, is where the rehearsal said, tick by tick
    done = perform(model, plan)
    assert np.linalg.norm(done - plan.predicted, axis=1)[settled].max() < 0.001


def test_the_servos_cutting_a_sharp_corner_are_predicted(model):
    # a zigzag at 20 cm/s, turning back on itself every 0.3 s: the servos' profile rounds each turn (measured:
    # the commands' own path 4.0 mm off the performed one, the prediction 0.27 mm)
    t = np.arange(0.0, 2.4, 1 / 30)
    side = 0.03 * (2 * np.abs((t / 0.6) % 1.0 - 0.5) * 2 - 1)
    pts = np.column_stack([np.full_like(t, 0.22), -0.04 + side, 0.10 + 0.01 * t])
    plan = rehearse(model, t, pts)
    done = perform(model, plan)
    on = plan.t >= plan.lead_in_s + 0.5
    apart = path_distance(done[on], plan.predicted)
    commanded = np.array([model.fk(q)[0] for q in plan.joints])   # what the body does if servos were instant
    assert apart.max() < 0.0005 and path_distance(done[on], commanded).max() > 0.002
    assert np.linalg.norm(done - plan.predicted, axis=1)[on].max() < 0.001


def test_the_servo_model_is_the_body_file_s():
    body = load_body("so101")
    servo = ServoModel(body)
    assert servo.lag_s == pytest.approx((body.servo.kv + body.servo.damping) / body.servo.kp)
    assert servo.timestep == body.timestep and np.allclose(servo.max_speed, [j.max_speed for j in body.joints])
    servo.reset(np.zeros(len(body.names)))
    servo.command(np.full(len(body.names), 1.0))
    q = servo.step(0.1)          # accelerating at max_speed / 0.2 s: 0.5 at² = 0.1 rad in 0.1 s
    assert q == pytest.approx(np.full(len(body.names), 0.1), abs=0.01) and (q < 0.1).all()
    with pytest.raises(ValueError, match="accel_time"):
        ServoModel(body, accel_time=0.0)


def test_an_unreachable_stretch_is_reported_with_its_times(model):
    t, pts = circle()
    far = (t > 1.5) & (t < 2.0)
    pts = pts.copy()
    pts[far] = [0.9, 0.0, 0.2]          # 0.9 m out: beyond the arm's 0.41 m
    plan = rehearse(model, t, pts)
    assert not plan.reachable
    (t0, t1, worst), *_ = plan.unreachable
    assert 1.5 <= t0 <= 1.56 and 1.95 <= t1 <= 2.5 and worst > 0.4
    summary = plan.summary()
    assert summary["reachable"] is False and summary["unreachable"][0][0] == pytest.approx(t0, abs=1e-3)


def test_rehearse_rejects_a_bad_path(model):
    with pytest.raises(ValueError, match="points"):
        rehearse(model, [0.0, 0.1], [[0.2, 0.0, 0.1]])


def test_path_distance_is_shape_not_timing():
    path = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], float)
    pts = np.array([[0.5, 0.1, 0], [1.2, 0.5, 0], [0, 0, 0]], float)
    assert np.allclose(path_distance(pts, path), [0.1, 0.2, 0.0])
