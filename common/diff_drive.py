"""A differential drive's two wheels and a body command ``(v, omega)``: the one conversion between them.

``Wheels`` is named, ``(left, right)``, so that no caller depends on an order; a device whose wire order differs
(the Create's Drive Direct sends right first) reorders in its own codec. Speeds are m/s (or travel in m: the
relations are linear), ``omega`` rad/s counter-clockwise, ``wheel_base`` m between the wheels' contact points.
"""
from __future__ import annotations

from typing import NamedTuple


class Wheels(NamedTuple):
    """Left and right wheel speeds (m/s) or travels (m)."""

    left: float
    right: float


def wheel_speeds(v: float, omega: float, wheel_base: float) -> Wheels:
    """The wheel speeds that drive the body at ``v`` m/s turning at ``omega`` rad/s."""
    half = 0.5 * wheel_base * omega
    return Wheels(v - half, v + half)


def body_command(wheels: Wheels | tuple[float, float], wheel_base: float) -> tuple[float, float]:
    """``(v, omega)`` of the body for wheel speeds ``(left, right)`` (or ``(distance, turn)`` for travels)."""
    left, right = wheels
    return (0.5 * (left + right), (right - left) / wheel_base)


def limit_wheels(wheels: Wheels | tuple[float, float], max_wheel_speed: float) -> Wheels:
    """Both wheels scaled down by one factor until neither exceeds ``±max_wheel_speed``: the curvature of the
    path is kept, the robot only goes slower."""
    left, right = wheels
    peak = max(abs(left), abs(right))
    if peak > max_wheel_speed:
        return Wheels(left * max_wheel_speed / peak, right * max_wheel_speed / peak)
    return Wheels(left, right)


def clamp_wheels(v: float, omega: float, wheel_base: float, max_wheel_speed: float) -> tuple[float, float]:
    """Scale ``(v, omega)`` down until both wheels are within ``±max_wheel_speed``; the curvature is kept."""
    left, right = wheel_speeds(v, omega, wheel_base)
    peak = max(abs(left), abs(right))
    if peak <= max_wheel_speed:
        return (v, omega)
    scale = max_wheel_speed / peak
    return (v * scale, omega * scale)
