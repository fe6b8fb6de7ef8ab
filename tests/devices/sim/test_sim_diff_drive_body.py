from __future__ import annotations

import math

import pytest

from services.devices.sim.diff_drive_body import DiffDriveBody, DiffDriveBodyConfig

TICK = 1.0 / 40.0


def drive(body: DiffDriveBody, v: float, omega: float, t0: float, seconds: float, rate: float = 40.0) -> float:
    """Command ``(v, omega)`` at ``rate`` Hz for ``seconds`` from ``t0``; returns the end time."""
    n = int(round(seconds * rate))
    for k in range(n):
        body.command(v, omega, t0 + k / rate)
    t = t0 + n / rate
    body.step(t)
    return t


def test_straight_at_0_2_for_2_s_moves_0_4_m_and_never_sideways():
    body = DiffDriveBody()
    t = drive(body, 0.2, 0.0, 0.0, 0.5)  # reach speed first (0.2 s at 1 m/s²)
    x0 = body.pose[0]
    ys, ths = [], []
    for k in range(80):
        body.command(0.2, 0.0, t + k * TICK)
        ys.append(body.pose[1])
        ths.append(body.pose[2])
    body.step(t + 2.0)
    assert body.pose[0] - x0 == pytest.approx(0.4, rel=0.05)
    assert max(abs(y) for y in ys) == 0.0 and max(abs(a) for a in ths) == 0.0


def test_from_rest_the_ramp_is_the_only_loss():
    cfg = DiffDriveBodyConfig()
    body = DiffDriveBody(cfg)
    drive(body, 0.2, 0.0, 0.0, 2.0)
    ramp_loss = 0.2 * 0.2 / (2 * cfg.max_accel)  # v²/2a
    assert body.pose[0] == pytest.approx(0.4 - ramp_loss, abs=1e-3)
    assert body.pose[1] == 0.0


def test_turned_robot_moves_along_its_heading_only():
    body = DiffDriveBody(DiffDriveBodyConfig(initial_pose=(0.0, 0.0, 0.7)))
    drive(body, 0.3, 0.0, 0.0, 2.0)
    x, y, th = body.pose
    assert th == pytest.approx(0.7)
    assert -math.sin(0.7) * x + math.cos(0.7) * y == pytest.approx(0.0, abs=1e-12)  # no lateral component


def test_arc_integration_is_exact():
    body = DiffDriveBody(DiffDriveBodyConfig(max_substep_s=0.1))
    t = drive(body, 0.2, 0.5, 0.0, 1.0)  # up to speed
    start = body.pose
    for k in range(40):
        body.command(0.2, 0.5, t + k * 0.1)
    body.step(t + 4.0)
    # radius 0.4 m, 2 rad turned in 4 s
    cx, cy = start[0] - 0.4 * math.sin(start[2]), start[1] + 0.4 * math.cos(start[2])
    assert math.hypot(body.pose[0] - cx, body.pose[1] - cy) == pytest.approx(0.4, abs=1e-9)
    assert math.remainder(body.pose[2] - start[2] - 2.0, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


def test_keeps_its_last_command_until_told_otherwise():
    # no watchdog of its own: the device service's stops it (tests/devices/sim/test_sim_services.py)
    body = DiffDriveBody()
    t = drive(body, 0.3, 0.0, 0.0, 1.0)
    body.step(t + 1.0)
    assert body.velocity[0] == pytest.approx(0.3) and body.moving
    assert "watchdog" not in body.state()


def test_stop_is_immediate_and_holds():
    body = DiffDriveBody()
    t = drive(body, 0.4, 0.0, 0.0, 1.0)
    body.stop(t)
    here = body.pose
    body.step(t + 1.0)
    assert body.pose == here and body.velocity == (0.0, 0.0)


def test_a_long_idle_gap_costs_nothing():
    body = DiffDriveBody()
    body.command(0.3, 0.0, 1.7e9)
    body.stop(1.7e9 + 0.25)    # what the device's watchdog does
    body.step(1.7e9 + 3600.0)  # would be 7e8 sub-steps if it integrated standing still
    assert body.pose[0] == pytest.approx(0.3 * 0.25 - 0.3 * 0.3 / 2, abs=2e-3)  # ramp, cruise, stop


def test_wheel_speed_clamp_keeps_curvature():
    body = DiffDriveBody()
    drive(body, 1.0, 0.0, 0.0, 1.0)
    assert body.velocity[0] == pytest.approx(0.5)
    body = DiffDriveBody()
    drive(body, 0.5, 2.0, 0.0, 1.5)  # wanted wheels 0.24 and 0.76 m/s
    left, right = body.wheel_speeds
    assert right == pytest.approx(0.5) and left / right == pytest.approx(0.24 / 0.76)


def test_acceleration_limit():
    cfg = DiffDriveBodyConfig()
    body = DiffDriveBody(cfg)
    body.command(0.5, -3.0, 0.0)
    prev = body.wheel_speeds
    for k in range(1, 40):
        body.command(0.5, -3.0, k * 0.01)  # keeps the watchdog quiet
        now = body.wheel_speeds
        assert max(abs(a - b) for a, b in zip(now, prev)) <= cfg.max_accel * 0.01 + 1e-12
        prev = now


def test_walls_hold():
    cfg = DiffDriveBodyConfig()
    body = DiffDriveBody(cfg)
    t = drive(body, 0.5, 0.0, 0.0, 10.0)  # 5 m straight at the +x wall, 3 m away
    assert body.pose[0] <= 3.0 - cfg.radius and body.pose[0] > 3.0 - cfg.radius - 0.01
    assert body.bump and body.state()["bump"]
    # diagonally into the corner, then along: it never leaves the arena
    body = DiffDriveBody(DiffDriveBodyConfig(initial_pose=(0.0, 0.0, 0.8)))
    t = drive(body, 0.5, 0.05, 0.0, 20.0)
    x, y, _ = body.pose
    assert abs(x) <= 3.0 - cfg.radius and abs(y) <= 3.0 - cfg.radius
    # turning away frees it
    t = drive(body, 0.0, 1.0, t, math.pi)  # about half a turn
    t = drive(body, 0.3, 0.0, t, 1.0)
    assert not body.bump and math.hypot(body.pose[0] - x, body.pose[1] - y) > 0.2


def test_no_arena_no_walls():
    body = DiffDriveBody(DiffDriveBodyConfig(arena=None))
    drive(body, 0.5, 0.0, 0.0, 10.0)
    assert body.pose[0] > 4.5 and not body.bump


def test_odometry_noise_corrupts_only_the_odometry():
    clean = DiffDriveBody()
    noisy = DiffDriveBody(DiffDriveBodyConfig(odom_noise=0.05, seed=3))
    for b in (clean, noisy):
        drive(b, 0.3, 0.4, 0.0, 3.0)
    assert noisy.pose == pytest.approx(clean.pose)
    assert clean.odometry == pytest.approx(clean.pose)
    assert math.hypot(noisy.odometry[0] - noisy.pose[0], noisy.odometry[1] - noisy.pose[1]) > 1e-4
    again = DiffDriveBody(DiffDriveBodyConfig(odom_noise=0.05, seed=3))
    drive(again, 0.3, 0.4, 0.0, 3.0)
    assert again.odometry == noisy.odometry  # seeded


def test_actuation_error_makes_the_true_path_drift():
    clean = DiffDriveBody()
    worn = DiffDriveBody(DiffDriveBodyConfig(wheel_scale_std=0.03, wheel_noise=0.1, seed=1))
    for b in (clean, worn):
        drive(b, 0.3, 0.0, 0.0, 5.0)
    assert math.hypot(worn.pose[0] - clean.pose[0], worn.pose[1] - clean.pose[1]) > 0.005


def test_bad_config_and_commands_are_refused():
    with pytest.raises(ValueError, match="initial_pose"):
        DiffDriveBodyConfig(initial_pose=(5.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="wheel_base"):
        DiffDriveBodyConfig(wheel_base=0.0)
    with pytest.raises(ValueError):
        DiffDriveBody().command(float("nan"), 0.0, 0.0)
