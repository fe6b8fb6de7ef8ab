"""A simulated iRobot Create body: a differential drive on a walled floor, time injected.

It behaves the way the device service for the real Create must: wheel speeds clamped to ``±max_wheel_speed``
(curvature kept), wheels that speed up at ``max_accel`` at most, and no sideways motion. It has no watchdog of
its own: it keeps its last command until told otherwise; the device service that puts it on the bus stops it
with the watchdog every device shares (``services.devices.base``), and the benches and tests that drive it on
simulated time command it every tick. The floor is an arena whose walls the robot cannot pass: a step that
would take the robot's disc through a wall keeps its rotation but not its translation, and sets ``bump``.
Motion is integrated as exact arcs over sub-steps of at most ``max_substep_s``; with constant wheel speeds the
result is exact whatever the sub-step.

Two kinds of imperfection, both off by default and seeded: actuation error (each wheel's true speed is off by a
fixed scale drawn once, ``wheel_scale_std``, plus white noise per sub-step, ``wheel_noise``), which makes the
true path drift from the commanded one as a real robot's does; and odometry noise (``odom_noise``), which only
corrupts the dead-reckoned pose the robot reports about itself. The true pose is what a tracker would see.

This module shares no code with `services.kinematics`: it stands for the physical world, against which the
kinematic model is tested, so a mistake in the model cannot cancel out here. Both use the plain geometry of
`common.geometry` and `common.diff_drive`, and the body's facts of `bodies/create.toml` by default.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from bodies import DiffDriveBody, load_body
from common.config import check_fields, option
from common.diff_drive import Wheels, body_command, limit_wheels, wheel_speeds
from common.geometry import Pose, advance, wrap_angle

_CREATE = load_body("create")


def _advance(pose: Pose, dl: float, dr: float, wheel_base: float) -> Pose:
    """Pose after the wheels roll ``dl`` and ``dr`` metres, along the exact arc."""
    return advance(pose, *body_command((dl, dr), wheel_base))


@dataclass(frozen=True)
class DiffDriveBodyConfig:
    """Configuration of the simulated Create body."""

    wheel_base: float = option(_CREATE.wheel_base, "m between the wheels (bodies/create.toml)", gt=0)
    max_wheel_speed: float = option(_CREATE.max_wheel_speed, "m/s per wheel (bodies/create.toml)", gt=0)
    max_accel: float = option(_CREATE.max_accel, "m/s² per wheel (bodies/create.toml)", gt=0)
    radius: float = option(_CREATE.radius, "m, the body's disc (bodies/create.toml)", ge=0)
    arena: tuple[float, float, float, float] | None = (-3.0, 3.0, -3.0, 3.0)  # xmin, xmax, ymin, ymax; our choice
    initial_pose: Pose = (0.0, 0.0, 0.0)  # x, y, theta at start; our choice
    wheel_scale_std: float = option(0.0, "relative std of each wheel's fixed speed error (drawn once); our "
                                         "choice", ge=0)
    wheel_noise: float = option(0.0, "relative std of the per-sub-step wheel speed noise; our choice", ge=0)
    odom_noise: float = option(0.0, "relative std of the error on each wheel's measured travel (odometry "
                                    "only)", ge=0)
    seed: int | None = 0  # seed of the noise generator
    max_substep_s: float = option(0.005, "s, longest integration sub-step; our choice", gt=0)

    @classmethod
    def for_body(cls, body: DiffDriveBody, **settings: Any) -> DiffDriveBodyConfig:
        """The simulated ``body`` (its wheel base, limits and size), with the other ``settings``."""
        return cls(wheel_base=body.wheel_base, max_wheel_speed=body.max_wheel_speed, max_accel=body.max_accel,
                   radius=body.radius, **settings)

    def __post_init__(self) -> None:
        check_fields(self)
        if self.arena is not None:
            xmin, xmax, ymin, ymax = self.arena
            if xmax - xmin <= 2 * self.radius or ymax - ymin <= 2 * self.radius:
                raise ValueError(f"arena {self.arena!r} is too small for radius {self.radius}")
            x, y, _ = self.initial_pose
            if not (xmin + self.radius <= x <= xmax - self.radius and ymin + self.radius <= y <= ymax - self.radius):
                raise ValueError(f"initial_pose {self.initial_pose!r} is outside the arena {self.arena!r}")


class DiffDriveBody:
    """The simulated body. All methods take ``now`` (s); the first call sets the clock without moving."""

    def __init__(self, config: DiffDriveBodyConfig | None = None) -> None:
        self.config = config or DiffDriveBodyConfig()
        c = self.config
        self._rng = np.random.default_rng(c.seed)
        self._scale = (
            1.0 + c.wheel_scale_std * float(self._rng.standard_normal()),
            1.0 + c.wheel_scale_std * float(self._rng.standard_normal()),
        )
        self._pose: Pose = tuple(float(v) for v in c.initial_pose)  # type: ignore[assignment]
        self._odom: Pose = self._pose
        self._t: float | None = None
        self._cmd = Wheels(0.0, 0.0)  # commanded wheel speeds, m/s
        self._wheels = Wheels(0.0, 0.0)  # actual wheel speeds, m/s
        self.bump = False  # a wall blocked the body during the last step
        self.distance = 0.0  # m, total true travel (for telemetry and tests)

    # ----------------------------------------------------------------------------------------- readings

    @property
    def t(self) -> float | None:
        return self._t

    @property
    def pose(self) -> Pose:
        """True pose (what a tracker sees)."""
        return self._pose

    @property
    def odometry(self) -> Pose:
        """Dead-reckoned pose from the (noisy) wheel measurements, starting at the initial pose."""
        return self._odom

    @property
    def wheel_speeds(self) -> Wheels:
        """Actual wheel speeds, m/s."""
        return self._wheels

    @property
    def velocity(self) -> tuple[float, float]:
        """Actual (v, omega)."""
        return body_command(self._wheels, self.config.wheel_base)

    @property
    def moving(self) -> bool:
        return self._wheels != (0.0, 0.0) or self._cmd != (0.0, 0.0)

    def state(self) -> dict[str, Any]:
        """Telemetry in the shape of `state/<robot>` (without ``t``)."""
        v, omega = self.velocity
        return {
            "ok": True,
            "bump": self.bump,
            "v": v,
            "omega": omega,
            "wheels": list(self._wheels),
            "odometry": list(self._odom),
        }

    def set_pose(self, pose: Pose) -> None:
        """Put the body somewhere by hand (odometry follows); it keeps its speeds."""
        self._pose = (float(pose[0]), float(pose[1]), float(wrap_angle(float(pose[2]))))
        self._odom = self._pose

    # ----------------------------------------------------------------------------------------- commands

    def command(self, v: float, omega: float, now: float) -> None:
        """Drive at ``(v, omega)`` from ``now`` on; clamped to the wheel limits with the curvature kept."""
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise ValueError(f"command must be finite, got v={v!r}, omega={omega!r}")
        self.step(now)
        c = self.config
        self._cmd = limit_wheels(wheel_speeds(v, omega, c.wheel_base), c.max_wheel_speed)

    def stop(self, now: float) -> None:
        """Stop now and hold (the Create brakes at once; no ramp down)."""
        self.step(now)
        self._cmd = Wheels(0.0, 0.0)
        self._wheels = Wheels(0.0, 0.0)

    def step(self, now: float) -> None:
        """Integrate up to ``now``. A time before the body's clock is ignored."""
        if self._t is None:
            self._t = float(now)
            return
        if now <= self._t:
            return
        self.bump = False
        if self.moving:
            self._integrate(now)
        self._t = float(now)

    # ------------------------------------------------------------------------------------- integration

    def _integrate(self, until: float) -> None:
        c = self.config
        span = until - (self._t if self._t is not None else until)
        n = max(1, math.ceil(span / c.max_substep_s - 1e-9))
        h = span / n
        for _ in range(n):
            self._substep(h)
        self._t = until

    def _substep(self, h: float) -> None:
        c = self.config
        wl, wr = self._wheels
        cl, cr = self._cmd
        dl, dr = cl - wl, cr - wr
        limit = c.max_accel * h
        peak = max(abs(dl), abs(dr))
        if peak > limit:
            dl, dr = dl * limit / peak, dr * limit / peak
        nl, nr = wl + dl, wr + dr
        self._wheels = Wheels(nl, nr)
        # wheel travel this sub-step (speeds ramp linearly within it)
        tl, tr = 0.5 * (wl + nl) * h, 0.5 * (wr + nr) * h
        if tl == 0.0 and tr == 0.0:
            return
        true_l, true_r = tl * self._scale[0], tr * self._scale[1]
        if c.wheel_noise > 0.0:
            nz = self._rng.standard_normal(2)
            true_l *= 1.0 + c.wheel_noise * float(nz[0])
            true_r *= 1.0 + c.wheel_noise * float(nz[1])
        meas_l, meas_r = true_l, true_r
        if c.odom_noise > 0.0:
            nz = self._rng.standard_normal(2)
            meas_l *= 1.0 + c.odom_noise * float(nz[0])
            meas_r *= 1.0 + c.odom_noise * float(nz[1])
        new = _advance(self._pose, true_l, true_r, c.wheel_base)
        if meas_l == true_l and meas_r == true_r and self._odom == self._pose:
            self._odom = new  # exact odometry from where the body is: the same arc, computed once
        else:
            self._odom = _advance(self._odom, meas_l, meas_r, c.wheel_base)  # wheels slip against a wall too
        if c.arena is not None and not self._inside(new[0], new[1]):
            self._pose = (self._pose[0], self._pose[1], new[2])
            self.bump = True
            return
        self.distance += math.hypot(new[0] - self._pose[0], new[1] - self._pose[1])
        self._pose = new

    def _inside(self, x: float, y: float) -> bool:
        xmin, xmax, ymin, ymax = self.config.arena  # type: ignore[misc]
        r = self.config.radius
        return xmin + r <= x <= xmax - r and ymin + r <= y <= ymax - r
