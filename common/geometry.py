"""Planar poses: angle wrapping, composing and relating frames, and the exact arc of a unicycle.

A pose is ``(x, y, theta)``: metres in some frame, theta in radians counter-clockwise from +x. Pure math (NumPy
only for arrays of angles); every module that moves a planar pose calls these, so that the kinematic model, the
device odometry, the simulators and the fidelity measure agree to the last bit.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np

Pose = tuple[float, float, float]

#: Below this turn (rad) an arc is computed by its small-angle limit, where ``sin(phi)/phi`` loses precision.
SMALL_TURN = 1e-9


def wrap_angle(a: np.ndarray | float) -> np.ndarray | float:
    """Wrap an angle (or an array of angles) in radians to (-pi, pi]."""
    if type(a) is float or np.ndim(a) == 0:  # a float first: np.ndim costs more than the wrapping
        w = math.pi - math.fmod(math.pi - float(a), 2.0 * math.pi)
        if w <= -math.pi:
            w += 2.0 * math.pi
        elif w > math.pi:
            w -= 2.0 * math.pi
        return w
    arr = np.asarray(a, dtype=float)
    w = math.pi - np.mod(math.pi - arr, 2.0 * math.pi)
    return np.where(w <= -math.pi, w + 2.0 * math.pi, w)


def compose(a: Sequence[float], b: Sequence[float]) -> Pose:
    """``a ⊕ b``: pose ``b`` given in ``a``'s frame, expressed in the frame ``a`` is given in."""
    ax, ay, at = a
    bx, by, bt = b
    c, s = math.cos(at), math.sin(at)
    return (ax + c * bx - s * by, ay + s * bx + c * by, float(wrap_angle(at + bt)))


def relative(a: Sequence[float], b: Sequence[float]) -> Pose:
    """``a⁻¹ ⊕ b``: pose ``b`` expressed in the frame of pose ``a`` (both given in the same frame)."""
    ax, ay, at = a
    bx, by, bt = b
    c, s = math.cos(at), math.sin(at)
    dx, dy = bx - ax, by - ay
    return (c * dx + s * dy, -s * dx + c * dy, float(wrap_angle(bt - at)))


def arc_step(distance: float, turn: float) -> Pose:
    """The motion, in the start frame, of travelling ``distance`` m along a circular arc that turns ``turn``
    rad (a straight line for no turn): ``(s·sin φ/φ, s·(1 − cos φ)/φ, φ)``."""
    s, phi = distance, turn
    if abs(phi) < SMALL_TURN:
        return (s, 0.5 * s * phi, phi)
    return (s * math.sin(phi) / phi, s * (1.0 - math.cos(phi)) / phi, phi)


def advance(pose: Sequence[float], distance: float, turn: float) -> Pose:
    """``pose`` after travelling ``distance`` m along an arc that turns ``turn`` rad (the exact motion of a
    differential drive whose wheels keep their speed ratio)."""
    return compose(pose, arc_step(distance, turn))


def integrate_arc(pose: Sequence[float], v: float, omega: float, dt: float) -> Pose:
    """Pose after holding ``(v, omega)`` for ``dt`` from ``pose``: the exact arc of a unicycle."""
    return advance(pose, v * dt, omega * dt)
