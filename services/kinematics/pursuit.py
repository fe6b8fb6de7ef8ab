"""The pursuit reference of the demo report: a plain follow-at-1-m controller, no style at all.

It drives along one arc toward the point ``distance`` from the leader on the line from the leader to the
robot (so it comes no closer than that), clamped to the robot's profile like every other command.
"""
from __future__ import annotations

import math
from typing import Sequence

from services.kinematics.diff_drive import Command, arc_to_point, clamp_to_profile, relative
from services.kinematics.profiles import DiffDriveProfile


class Pursuit:
    def __init__(self, profile: DiffDriveProfile, distance: float = 1.0, horizon_s: float = 1.0) -> None:
        self.profile = profile
        self.distance = distance    # m kept from the leader (our choice: 1 m, the demo's reference)
        self.horizon_s = horizon_s  # s to reach the goal point along the arc (our choice)
        self._last: Command = (0.0, 0.0)

    def command(self, robot: Sequence[float], leader: Sequence[float], dt: float) -> Command:
        lx, ly = leader[0], leader[1]
        away = math.hypot(robot[0] - lx, robot[1] - ly)
        if away < 1e-6:
            goal = (robot[0], robot[1])
        else:
            s = self.distance / away
            goal = (lx + (robot[0] - lx) * s, ly + (robot[1] - ly) * s)
        dx, dy, _ = relative(robot, (goal[0], goal[1], 0.0))
        if math.hypot(dx, dy) < 0.05:
            v, omega = 0.0, 0.0
        else:
            v, omega = arc_to_point(dx, dy, self.horizon_s, self.profile.allow_reverse)
        self._last = clamp_to_profile(v, omega, self.profile, self._last, dt)
        return self._last
