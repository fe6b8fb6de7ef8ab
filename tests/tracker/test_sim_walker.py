"""Tests of the simulated and scripted walkers (services/tracker/sim_walker.py)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from common.geometry import wrap_angle
from services.tracker.sim_walker import (Arena, PathError, ScriptedPath, ScriptedWalker, SimWalker, WalkerConfig,
                                         WALKERS, WalkerConfigError, load_path, make_walker, parse_path, walker_config)

RATE = 40.0
DT = 1.0 / RATE


def _run(seed: int, seconds: float = 300.0, config: WalkerConfig | None = None):
    w = SimWalker(config, seed)
    poses, phases, segments = [w.pose], [w.phase], [w.segment]
    for _ in range(int(seconds * RATE)):
        poses.append(w.step(DT))
        phases.append(w.phase)
        segments.append(w.segment)
    return np.array(poses), phases, np.array(segments)


@pytest.fixture(scope="module")
def runs():
    return {seed: _run(seed) for seed in (0, 1, 2)}


def test_stays_in_arena_with_margin(runs) -> None:
    for poses, _, _ in runs.values():
        assert np.all(np.abs(poses[:, :2]) <= 3.0 - 0.4 + 1e-9)
        assert np.all(poses[:, 2] > -math.pi) and np.all(poses[:, 2] <= math.pi)


def test_speeds_while_walking_and_heading_is_direction(runs) -> None:
    for poses, phases, seg in runs.values():
        disp = np.diff(poses[:, :2], axis=0)
        speed = np.hypot(disp[:, 0], disp[:, 1]) * RATE
        walking = np.array([phases[k] == "walk" and phases[k + 1] == "walk" for k in range(len(phases) - 1)])
        pure = walking & (seg[1:] == seg[:-1])
        assert pure.sum() > 1000
        assert np.all(speed[pure] >= 0.3 - 1e-9) and np.all(speed[pure] <= 1.2 + 1e-9)
        direction = np.arctan2(disp[pure, 1], disp[pure, 0])
        assert np.allclose(wrap_angle(direction - poses[1:, 2][pure]), 0.0, atol=1e-9)
        assert np.all(speed <= 1.2 + 1e-9)  # never faster, whatever the phase


def test_turns_on_the_spot_at_bounded_rate(runs) -> None:
    for poses, phases, seg in runs.values():
        dth = np.abs(wrap_angle(np.diff(poses[:, 2])))
        assert np.all(dth <= 2.5 * DT + 1e-9)
        turning = np.array([phases[k] == "turn" and phases[k + 1] == "turn" for k in range(len(phases) - 1)])
        turning &= seg[1:] == seg[:-1]
        assert turning.sum() > 100
        assert np.allclose(np.diff(poses[:, :2], axis=0)[turning], 0.0)


def test_pauses_happen(runs) -> None:
    for poses, phases, seg in runs.values():
        pausing = np.array([p == "pause" for p in phases])
        assert pausing.any()
        # longest stretch of ticks with no motion at all
        still = np.all(np.diff(poses, axis=0) == 0.0, axis=1)
        best = run = 0
        for s in still:
            run = run + 1 if s else 0
            best = max(best, run)
        assert best * DT >= 0.5
    # over a minute, some pause happens for these seeds
    for seed in range(5):
        _, phases, _ = _run(seed, 60.0)
        assert "pause" in phases


def test_deterministic_for_a_seed() -> None:
    a, _, _ = _run(7, 30.0)
    b, _, _ = _run(7, 30.0)
    c, _, _ = _run(8, 30.0)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_step_size_does_not_change_the_path() -> None:
    fine = SimWalker(seed=3)
    coarse = SimWalker(seed=3)
    for _ in range(400):
        fine.step(0.01)
    for _ in range(40):
        coarse.step(0.1)
    assert np.allclose(fine.pose, coarse.pose, atol=1e-9)
    assert fine.t == pytest.approx(4.0)


def test_start_pose_and_config_errors() -> None:
    w = SimWalker(WalkerConfig(start=(1.0, -1.0, 0.5)), seed=0)
    assert w.pose == (1.0, -1.0, 0.5)
    with pytest.raises(WalkerConfigError, match="max_speed"):
        WalkerConfig(min_speed=1.0, max_speed=0.5)
    with pytest.raises(WalkerConfigError, match="start"):
        WalkerConfig(start=(5.0, 0.0, 0.0))
    with pytest.raises(WalkerConfigError, match="x_max"):
        Arena(x_min=1.0, x_max=1.0)
    with pytest.raises(WalkerConfigError, match="margin"):
        WalkerConfig(margin=3.0)
    for bad in (-0.1, float("nan"), float("inf"), "0.1", True):
        with pytest.raises(ValueError, match="dt"):
            w.step(bad)  # type: ignore[arg-type]


def test_walks_around_an_obstacle() -> None:
    obstacle = (0.3, -0.2)
    for seed in range(3):
        w = SimWalker(WalkerConfig(start=(-2.0, -2.0, 0.0)), seed)
        d = []
        for _ in range(int(120 * RATE)):
            x, y, _ = w.step(DT, avoid=obstacle)
            d.append(math.hypot(x - obstacle[0], y - obstacle[1]))
        assert min(d) >= 0.6


def test_arena_ray_distance() -> None:
    a = Arena()
    assert a.ray_distance(0.0, 0.0, 0.0) == pytest.approx(3.0)
    assert a.ray_distance(0.0, 0.0, math.pi / 4, margin=1.0) == pytest.approx(2.0 * math.sqrt(2))
    assert a.ray_distance(2.9, 0.0, 0.0, margin=0.35) == 0.0
    assert a.ray_distance(2.9, 0.0, math.pi, margin=0.35) == pytest.approx(2.9 + 2.65)


# -- scripted paths ---------------------------------------------------------------------------------------------

def test_csv_path_with_header_and_motion_heading(tmp_path) -> None:
    f = tmp_path / "walk.csv"
    f.write_text("# a square walk\nt,x,y,note\n0,0,0,a\n2,1,0,b\n3,1,0,c\n5,1,2,d\n", encoding="utf-8")
    w = ScriptedWalker(load_path(f))
    assert w.pose == pytest.approx((0.0, 0.0, 0.0))
    assert w.pose_at(1.0) == pytest.approx((0.5, 0.0, 0.0))
    assert w.pose_at(2.5) == pytest.approx((1.0, 0.0, 0.0))  # standing: heading held
    assert w.pose_at(4.0) == pytest.approx((1.0, 1.0, math.pi / 2))
    assert w.pose_at(99.0) == pytest.approx((1.0, 2.0, math.pi / 2))  # holds the end
    for _ in range(40):
        w.step(0.025)
    assert w.t == pytest.approx(1.0)
    assert w.pose == pytest.approx((0.5, 0.0, 0.0))


def test_csv_without_header_and_given_theta() -> None:
    p = parse_path("0,0,0,3.0\n1,0,0,-3.0\n", "csv")
    w = ScriptedWalker(p)
    th = w.pose_at(0.5)[2]
    assert abs(abs(th) - math.pi) < 1e-9  # the short way round, through pi
    assert w.pose_at(0.25)[2] == pytest.approx(3.0 + (2 * math.pi - 6.0) / 4)


def test_json_paths(tmp_path) -> None:
    f = tmp_path / "walk.json"
    f.write_text(json.dumps([{"t": 0, "x": 0, "y": 0}, {"t": 1, "x": 0, "y": -1}]), encoding="utf-8")
    w = make_walker(f)
    assert isinstance(w, ScriptedWalker)
    assert w.pose_at(0.5) == pytest.approx((0.0, -0.5, -math.pi / 2))
    p = parse_path("[[10, 0, 0, 0.5], [12, 2, 0, 0.5]]", "json")
    assert ScriptedWalker(p).pose == pytest.approx((0.0, 0.0, 0.5))
    assert ScriptedWalker(p).pose_at(11.0) == pytest.approx((1.0, 0.0, 0.5))


def test_loop() -> None:
    p = ScriptedPath.from_rows([(0, 0, 0), (1, 1, 0), (2, 0, 0)])
    w = ScriptedWalker(p, loop=True)
    assert w.pose_at(2.5)[:2] == pytest.approx((0.5, 0.0))
    assert w.pose_at(0.5)[:2] == pytest.approx((0.5, 0.0))


@pytest.mark.parametrize("text, fmt, match", [
    ("0,0,0\n0,1,0\n", "csv", "row 1: t: must increase"),
    ("0,0,0\n1,a,0\n", "csv", "row 1: x: expected a number"),
    ("0,0,0\n1,0,nan\n", "csv", "row 1: y: not finite"),
    ("t,x\n0,0\n", "csv", "missing column 'y'"),
    ("0,0,0\n1,1,0,0.5\n", "csv", "theta must be given on every row or on none"),
    ("0,0\n", "csv", "row 0: expected t,x,y"),
    ("", "csv", "no rows"),
    ("{\"t\": 0}", "json", "expected a JSON list"),
    ("[{\"t\": 0, \"x\": 1}]", "json", "row 0: y: missing"),
    ("[1, 2]", "json", "row 0: expected an object"),
    ("[[0, 0, true]]", "json", "row 0: y: expected a number"),
    ("nope", "json", "not valid JSON"),
    ("0,0,0", "xml", "unknown path format"),
])
def test_path_errors(text: str, fmt: str, match: str) -> None:
    with pytest.raises(PathError, match=match):
        parse_path(text, fmt)


def test_missing_file(tmp_path) -> None:
    with pytest.raises(PathError, match="cannot read"):
        load_path(tmp_path / "none.csv")
    assert issubclass(PathError, ValueError)


def test_the_unseen_walker_is_another_person_and_a_bad_name_is_named() -> None:
    assert walker_config("default") == WalkerConfig()
    unseen = walker_config("unseen")
    assert set(WALKERS) >= {"default", "unseen"}

    def figures(config: WalkerConfig) -> tuple[float, float, float, int]:
        speeds, turns, pauses = [], [], []
        for seed in range(5):
            poses, phases, _ = _run(seed, 120.0, config)
            step = np.hypot(*np.diff(poses[:, :2], axis=0).T) * RATE
            speeds.append(step[step > 1e-6].mean())
            turns.append((np.abs(wrap_angle(np.diff(poses[:, 2]))) * RATE).max())
            still = np.diff(np.r_[0, [p == "pause" for p in phases], 0].astype(int))
            pauses += list((np.flatnonzero(still == -1) - np.flatnonzero(still == 1)) / RATE)
        return float(np.mean(speeds)), float(np.max(turns)), float(np.mean(pauses)), len(pauses)

    (v0, w0, p0, n0), (v1, w1, p1, n1) = figures(WalkerConfig()), figures(unseen)
    assert v1 > v0 + 0.1                                  # faster
    assert w1 <= unseen.max_turn_rate + 1e-6 < w0 - 0.5   # turns slower
    assert p1 > p0 + 1.0 and n1 < 0.7 * n0                # pauses fewer and longer
    with pytest.raises(WalkerConfigError, match="walker: unknown 'brisk'; expected one of default, unseen"):
        walker_config("brisk")
