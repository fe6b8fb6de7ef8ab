"""Rehearsal (seed 004's mental rehearsal; docs/IMITATION.md §4): the arm model's IK and FK perform a path without
a robot; a reachable path is predicted on its goal, an unreachable stretch is reported with its times, and the
prediction is what the simulated arm then does."""
import math

import numpy as np
import pytest

from bodies import load_body
from services.devices.sim.mujoco_sim import BodySim
from services.kinematics.arm import ArmModel, ArmProfile
from services.kinematics.imitation.rehearse import RATE_HZ, path_distance, rehearse


@pytest.fixture(scope="module")
def model():
    return ArmModel(ArmProfile())


def circle(centre=(0.22, -0.05, 0.13), r=0.03, seconds=3.0, fps=30.0):
    t = np.arange(0, seconds, 1 / fps)
    a = 2 * math.pi * t / seconds
    return t, np.array(centre) + r * np.column_stack([np.zeros_like(a), np.cos(a), np.sin(a)])


def test_a_reachable_path_is_predicted_on_its_goal_and_the_robot_then_does_it(model):
    t, pts = circle()
    plan = rehearse(model, t, pts)
    assert plan.reachable and plan.unreachable == [] and 0.2 < plan.lead_in_s < 1.0
    settled = plan.t >= 1.0   # the rest pose is 0.3 m away: the first second is the way there
    assert plan.error[settled].max() < 0.003
    assert model.q is None      # the model's last command was not left behind for the robot
    # the simulated arm, given the same commands, draws the predicted path
    sim = BodySim(load_body("so101"), touch=False)
    done = []
    for q in plan.joints:
        sim.command(dict(zip(model.names, q)))
        sim.step(1 / RATE_HZ)
        done.append(sim.effector())
    assert path_distance(np.array(done)[settled], plan.predicted).max() < 0.002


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
