from __future__ import annotations

import math

import numpy as np
import pytest

from common.diff_drive import Wheels, body_command, clamp_wheels, limit_wheels, wheel_speeds
from common.geometry import advance, compose, integrate_arc, relative, wrap_angle


def test_wrap_angle_is_half_open_and_works_on_arrays() -> None:
    assert wrap_angle(-math.pi) == math.pi and wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-0.5) == -0.5
    arr = wrap_angle(np.array([-math.pi, 0.25, 2 * math.pi + 0.25]))
    assert arr == pytest.approx([math.pi, 0.25, 0.25])


def test_relative_undoes_compose() -> None:
    a, b = (1.0, -2.0, 2.5), (0.3, 0.4, -3.0)
    assert relative(a, compose(a, b)) == pytest.approx(b)


def test_a_quarter_circle_ends_where_geometry_says() -> None:
    # 1 m radius, left turn of pi/2: from the origin facing +x to (1, 1) facing +y
    end = integrate_arc((0.0, 0.0, 0.0), math.pi / 2, math.pi / 2, 1.0)
    assert end == pytest.approx((1.0, 1.0, math.pi / 2))
    assert advance((0.0, 0.0, 0.0), 2.0, 0.0) == (2.0, 0.0, 0.0)  # no turn: a straight line


def test_wheels_are_named_and_round_trip() -> None:
    w = wheel_speeds(0.2, 1.0, 0.26)
    assert isinstance(w, Wheels) and w.right > w.left and w.left == pytest.approx(0.2 - 0.13)
    assert body_command(w, 0.26) == pytest.approx((0.2, 1.0))


def test_limits_keep_the_curvature() -> None:
    w = limit_wheels(wheel_speeds(0.45, 1.5, 0.235), 0.5)
    assert max(abs(w.left), abs(w.right)) == pytest.approx(0.5)
    v, omega = body_command(w, 0.235)
    assert omega / v == pytest.approx(1.5 / 0.45)
    assert clamp_wheels(0.45, 1.5, 0.235, 0.5) == pytest.approx((v, omega))
    assert limit_wheels(Wheels(0.1, -0.2), 0.5) == (0.1, -0.2)
