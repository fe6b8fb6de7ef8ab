"""The servos' motion profile (docs/DEVICES.md §6.1), one timestep at a time: the goal a position servo sees is
moved toward the commanded goal at up to the joint's speed limit, accelerating from rest and decelerating to stop
on the goal, as a servo's profile does (a step in the goal's speed would make the servo overshoot that speed).
The simulator performs it (services/devices/sim/mujoco_sim.py) and the rehearsal predicts it
(services/kinematics/imitation/rehearse.py): one formula, so a prediction cannot drift from the performance."""
from __future__ import annotations

import numpy as np

# s from rest to a joint's max_speed (our choice: long against the stiffest servo's oscillation (about 40 ms), so
# that the SO-101's lightly damped servo follows its ramp without overshooting the speed limit)
ACCEL_TIME_S = 0.2


def profile_step(goal: np.ndarray, at: np.ndarray, u: np.ndarray, speed: np.ndarray, accel: np.ndarray,
                 dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One timestep ``dt`` of the profile from the servo's goal ``at`` moving at ``u`` (rad/s) toward ``goal``,
    within ``speed`` (rad/s) and ``accel`` (rad/s²) per joint: ``(new at, new u)``. A joint that reaches or
    crosses its goal stops on it. Few numpy calls: the simulator runs it every timestep of a motion."""
    gap = goal - at
    want = np.copysign(np.minimum(speed, np.sqrt(2.0 * accel * np.abs(gap))), gap)
    step = accel * dt
    u = u + np.minimum(np.maximum(want - u, -step), step)
    new = at + u * dt
    arrived = (goal - new) * gap <= 0.0   # crossed or on the goal
    if arrived.any():
        new[arrived] = goal[arrived]
        u[arrived] = 0.0
    return new, u
