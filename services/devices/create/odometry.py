"""Dead-reckoning pose of a Create from wheel encoder counts (Create 2) or distance/angle packets (Create)."""
from __future__ import annotations

from dataclasses import dataclass

from common.diff_drive import body_command
from common.geometry import advance, wrap_angle
from services.devices.create.protocol import ENCODER_M_PER_COUNT


@dataclass(frozen=True)
class Pose:
    x: float      # m, odometry frame (the start pose is the origin, facing +x)
    y: float      # m
    theta: float  # rad, CCW positive, wrapped to (-pi, pi]


def encoder_delta(new: int, old: int) -> int:
    """Signed change of an unsigned 16-bit counter that may have wrapped (|change| < 32768)."""
    return ((new - old + 0x8000) & 0xFFFF) - 0x8000


class Odometry:
    """Integrates wheel travel into a pose, each step taken as a circular arc (exact for constant wheel speeds).

    Create 2: ``update_encoders(left, right)`` with the raw counts of packets 43/44; the first call only sets
    the reference. Create: ``update_distance_angle(distance_m, angle_rad)`` with packets 19/20 (travel since
    the previous report).
    """

    def __init__(self, wheel_base: float, m_per_count: float = ENCODER_M_PER_COUNT,
                 pose: Pose | None = None) -> None:
        if wheel_base <= 0:
            raise ValueError(f"wheel_base must be > 0, got {wheel_base}")
        self.wheel_base = wheel_base
        self.m_per_count = m_per_count
        self._x, self._y, self._theta = (pose.x, pose.y, pose.theta) if pose else (0.0, 0.0, 0.0)
        self._last: tuple[int, int] | None = None
        self.distance = 0.0  # m travelled by the centre (signed sum)

    @property
    def pose(self) -> Pose:
        return Pose(self._x, self._y, float(wrap_angle(self._theta)))

    def reset(self, pose: Pose | None = None) -> None:
        """Set the pose (origin by default); keeps the encoder reference."""
        self._x, self._y, self._theta = (pose.x, pose.y, pose.theta) if pose else (0.0, 0.0, 0.0)
        self.distance = 0.0

    def forget_encoders(self) -> None:
        """Drop the encoder reference (after a reconnect the next reading becomes the new reference)."""
        self._last = None

    def update_encoders(self, left: int, right: int) -> Pose:
        if self._last is None:
            self._last = (left, right)
            return self.pose
        dl = encoder_delta(left, self._last[0]) * self.m_per_count
        dr = encoder_delta(right, self._last[1]) * self.m_per_count
        self._last = (left, right)
        return self._integrate(*body_command((dl, dr), self.wheel_base))

    def update_wheels(self, left_m: float, right_m: float) -> Pose:
        """Wheel travel in m since the last update."""
        return self._integrate(*body_command((left_m, right_m), self.wheel_base))

    def update_distance_angle(self, distance: float, angle: float) -> Pose:
        return self._integrate(distance, angle)

    def _integrate(self, d: float, dtheta: float) -> Pose:
        # each step is a circular arc: exact for constant wheel speeds
        self._x, self._y, self._theta = advance((self._x, self._y, self._theta), d, dtheta)
        self.distance += d
        return self.pose
