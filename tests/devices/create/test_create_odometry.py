from __future__ import annotations

import math

import pytest

from common.geometry import wrap_angle
from services.devices.create.odometry import Odometry, Pose, encoder_delta
from services.devices.create.protocol import ENCODER_M_PER_COUNT


def test_encoder_delta_wraps() -> None:
    assert encoder_delta(5, 65530) == 11
    assert encoder_delta(65530, 5) == -11
    assert encoder_delta(1234, 1200) == 34
    assert encoder_delta(0, 0) == 0


def test_counts_to_metres() -> None:
    assert ENCODER_M_PER_COUNT * 1000 == pytest.approx(math.pi * 72 / 508.8)


def test_straight_across_the_wrap() -> None:
    odo = Odometry(0.235)
    counts = 65000
    odo.update_encoders(counts, counts)
    for _ in range(100):  # 100 steps of 20 counts: crosses 65535 -> 0
        counts = (counts + 20) & 0xFFFF
        odo.update_encoders(counts, counts)
    assert odo.pose.x == pytest.approx(2000 * ENCODER_M_PER_COUNT)
    assert odo.pose.y == pytest.approx(0.0) and odo.pose.theta == pytest.approx(0.0)


def test_backwards_across_the_wrap() -> None:
    odo = Odometry(0.235)
    odo.update_encoders(10, 10)
    odo.update_encoders(65526, 65526)
    assert odo.pose.x == pytest.approx(-20 * ENCODER_M_PER_COUNT)


def test_circle_is_exact() -> None:
    b = 0.235
    odo = Odometry(b)
    # left wheel still, right wheel travels a full circle of radius b around the left wheel
    step = 2 * math.pi * b / 1000
    for _ in range(250):
        odo.update_wheels(0.0, step)
    # a quarter turn about the left wheel at (0, b/2): centre ends at (b/2, b/2)
    assert odo.pose.theta == pytest.approx(math.pi / 2)
    assert odo.pose.x == pytest.approx(b / 2) and odo.pose.y == pytest.approx(b / 2)


def test_one_big_step_is_still_an_arc() -> None:
    odo = Odometry(0.2)
    odo.update_wheels(math.pi / 2 * 0.9, math.pi / 2 * 1.1)  # radius 1 m, a quarter turn
    assert odo.pose.x == pytest.approx(1.0) and odo.pose.y == pytest.approx(1.0)


def test_distance_angle_updates_and_reset() -> None:
    odo = Odometry(0.26, pose=Pose(1.0, 2.0, 0.0))
    odo.update_distance_angle(0.0, math.pi)
    odo.update_distance_angle(1.0, 0.0)
    assert odo.pose.x == pytest.approx(0.0) and odo.pose.y == pytest.approx(2.0)
    assert abs(odo.pose.theta) == pytest.approx(math.pi)
    odo.reset()
    assert odo.pose == Pose(0.0, 0.0, 0.0)


def test_wrap_angle() -> None:
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-0.5) == -0.5
