"""Pure logic of a differential-drive base on two ODrive axes: wheel geometry (body command ↔ motor turns/s,
motor turns ↔ wheel metres) and heartbeat supervision (when may the axes be driven). Time is passed in."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

from common.diff_drive import Wheels, clamp_wheels, wheel_speeds
from services.devices.odrive.cansimple import AxisState, state_name
from services.devices.odrive.driver import AxisStatus


class GeometryError(ValueError):
    """A wheel geometry value out of range; the message names it."""


@dataclass(frozen=True)
class WheelGeometry:
    """Two driven wheels, left and right, each on one motor."""

    wheel_radius: float = 0.0825           # m (a 6.5" hub motor wheel, common on ODrive bases; our choice)
    wheel_base: float = 0.40               # m between the wheels' contact points (our choice)
    max_wheel_speed: float = 1.0           # m/s per wheel; faster commands are scaled down, path kept (our choice)
    gear_ratio: float = 1.0                # motor turns per wheel turn (hub motors: 1)
    directions: tuple[int, int] = (1, -1)  # sign of motor turns for forward travel, (left, right): mirrored
                                           # motors turn opposite ways (our choice; flip for your wiring)

    def __post_init__(self) -> None:
        for name in ("wheel_radius", "wheel_base", "max_wheel_speed", "gear_ratio"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise GeometryError(f"{name} must be a finite number > 0, got {value!r}")
        if len(self.directions) != 2 or any(d not in (1, -1) for d in self.directions):
            raise GeometryError(f"directions must be two of 1 / -1 (left, right), got {self.directions!r}")

    @property
    def metres_per_wheel_turn(self) -> float:
        return 2.0 * math.pi * self.wheel_radius

    def wheel_speeds(self, v: float, omega: float) -> Wheels:
        """(left, right) wheel speeds in m/s for body ``v`` m/s, ``omega`` rad/s, clamped to ``max_wheel_speed``."""
        v, omega = clamp_wheels(v, omega, self.wheel_base, self.max_wheel_speed)
        return wheel_speeds(v, omega, self.wheel_base)

    def to_motor(self, wheel: Sequence[float]) -> tuple[float, float]:
        """(left, right) m/s (or m) → motor turns/s (or turns)."""
        k = self.gear_ratio / self.metres_per_wheel_turn
        return (wheel[0] * k * self.directions[0], wheel[1] * k * self.directions[1])

    def to_wheel(self, motor: Sequence[float]) -> tuple[float, float]:
        """(left, right) motor turns/s (or turns) → wheel m/s (or m)."""
        k = self.metres_per_wheel_turn / self.gear_ratio
        return (motor[0] * k * self.directions[0], motor[1] * k * self.directions[1])

    def motor_speeds(self, v: float, omega: float) -> tuple[float, float]:
        """(left, right) motor turns/s for a body command."""
        return self.to_motor(self.wheel_speeds(v, omega))


class AxisSupervisor:
    """Are the axes fit to drive? A missing heartbeat for over ``heartbeat_timeout`` s, an axis error, or an
    armed axis not in closed loop ``arm_timeout`` s after the request latches a fault: the caller stops and
    idles the axes (``update`` returns True once). The fault stays latched until the condition is gone *and* a
    new drive command arrives: ``on_drive`` then answers ``"arm"`` (request closed loop, then drive).

    Axis errors are latched by the ODrive itself: they go away only with Clear Errors (0x18), which the
    service sends when asked (``srv/device/<id>/clear_errors``), never by itself.
    """

    def __init__(self, nodes: Sequence[int], heartbeat_timeout: float = 0.5, arm_timeout: float = 0.5,
                 started: float = 0.0) -> None:
        self.nodes = tuple(nodes)
        self.heartbeat_timeout = heartbeat_timeout  # s (task: a heartbeat missing for > 0.5 s is a fault)
        self.arm_timeout = arm_timeout              # s for an axis to report closed loop after the request
        self.started = started                      # heartbeats are awaited from here on
        self.armed = False                          # closed loop requested and not given up since
        self.armed_at = 0.0
        self.fault: str | None = None               # "heartbeat", "axis_error" or "not_closed_loop" while latched
        self.reason: str | None = None              # which node and what
        self.active: tuple[str, str] | None = None  # the condition found by the last update (None: all fine)
        self.waiting = True                         # some axis has not sent a heartbeat yet (within the timeout)
        self.faults = 0
        self.arms = 0

    def restart(self, now: float) -> None:
        """A new bus connection: heartbeats are awaited again from ``now``."""
        self.started = now

    def problem(self, axes: Mapping[int, AxisStatus], now: float) -> tuple[str, str] | None:
        """The first thing wrong now, as ``(kind, reason)``, or None."""
        self.waiting = False
        for node in self.nodes:
            a = axes.get(node)
            if a is None or a.heartbeat_time is None or a.heartbeat is None:
                if now - self.started > self.heartbeat_timeout:
                    return "heartbeat", f"node {node}: no heartbeat"
                self.waiting = True
                continue
            age = now - a.heartbeat_time
            if age > self.heartbeat_timeout:
                return "heartbeat", f"node {node}: no heartbeat for {age:.2f} s"
            if a.heartbeat.has_error:
                return "axis_error", f"node {node}: axis error 0x{a.heartbeat.axis_error:X}" + (
                    " (motor/encoder/controller flag)" if not a.heartbeat.axis_error else "")
            if (self.armed and now - self.armed_at > self.arm_timeout
                    and a.heartbeat.axis_state != AxisState.CLOSED_LOOP_CONTROL):
                return "not_closed_loop", f"node {node}: {state_name(a.heartbeat.axis_state)}"
        return None

    def update(self, axes: Mapping[int, AxisStatus], now: float) -> bool:
        """Check the axes; True when a fault was latched just now (stop and idle them)."""
        self.active = self.problem(axes, now)
        if self.active is None:
            return False
        kind, reason = self.active
        if self.fault is None:
            self.fault, self.reason = kind, reason
            self.faults += 1
            self.armed = False
            return True
        self.reason = reason
        return False

    @property
    def cleared(self) -> bool:
        """A fault is latched but its condition is gone: the next drive command re-arms."""
        return self.fault is not None and self.active is None

    def arm(self, now: float) -> None:
        """Closed loop was requested at ``now``."""
        self.armed = True
        self.armed_at = now
        self.arms += 1

    def on_drive(self, now: float) -> str:
        """``"drive"``, ``"arm"`` (request closed loop first) or ``"refuse"`` for a new drive command."""
        if self.fault is not None:
            if self.active is not None:
                return "refuse"
            self.fault = self.reason = None
        if self.armed:
            return "drive"
        self.arm(now)
        return "arm"
