"""Tests of the scripted broomstick teacher (services/tracker/sim_demonstrator.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.fidelity import confusion, signature, summary
from common.geometry import wrap_angle
from services.tracker.sim_demonstrator import (STYLE_RANGES, STYLES, Demonstrator, DemonstratorConfig,
                                               DemonstratorConfigError, UnknownStyleError, run_demonstration)
from services.tracker.sim_walker import ScriptedPath, ScriptedWalker

RATE = 40.0
DT = 1.0 / RATE
DEMO_SEEDS = (1, 2, 3)
GEN_SEEDS = (11, 12, 13)
SUMMARY_KEYS = ("mean_distance", "mean_speed", "still_share", "mean_turn_rate")


@pytest.fixture(scope="module")
def runs():
    """(style, seed) -> (t, leader, robot), 60 s at 40 Hz with a SimWalker person."""
    return {(s, seed): run_demonstration(s, 60.0, RATE, seed) for s in STYLES for seed in DEMO_SEEDS + GEN_SEEDS}


@pytest.fixture(scope="module")
def sigs(runs):
    return {key: signature(leader, robot, RATE) for key, (_, leader, robot) in runs.items()}


def _wheels(robot: np.ndarray, wheel_base: float = 0.26):
    """Wheel speeds and sideways slip per tick, reconstructed from successive poses (exact arcs)."""
    dth = wrap_angle(np.diff(robot[:, 2]))
    mid = robot[:-1, 2] + dth / 2
    disp = np.diff(robot[:, :2], axis=0)
    forward = disp[:, 0] * np.cos(mid) + disp[:, 1] * np.sin(mid)
    lateral = -disp[:, 0] * np.sin(mid) + disp[:, 1] * np.cos(mid)
    half = dth / 2
    sinc = np.where(np.abs(half) > 1e-12, np.sin(half) / np.where(half == 0, 1, half), 1.0)
    v = forward / DT / sinc
    w = dth / DT
    return v - w * wheel_base / 2, v + w * wheel_base / 2, lateral


@pytest.mark.slow
def test_signature_ranges_per_style(sigs) -> None:
    for (style, seed), sig in sigs.items():
        s = summary(sig)
        for key, (lo, hi) in STYLE_RANGES[style].items():
            assert lo <= s[key] <= hi, f"{style} seed {seed}: {key} = {s[key]:.3f} outside [{lo}, {hi}]"


def test_styles_told_apart_by_summary(sigs) -> None:
    def vec(style: str, seed: int) -> np.ndarray:
        s = summary(sigs[(style, seed)])
        return np.array([s[k] for k in SUMMARY_KEYS])

    train = {st: np.array([vec(st, seed) for seed in DEMO_SEEDS]) for st in STYLES}
    centroid = {st: v.mean(axis=0) for st, v in train.items()}
    scale = np.concatenate(list(train.values())).std(axis=0)
    for st in STYLES:
        for seed in GEN_SEEDS:
            v = vec(st, seed)
            guess = min(centroid, key=lambda c: float(np.linalg.norm((v - centroid[c]) / scale)))
            assert guess == st, f"{st} seed {seed} classified as {guess}"


def test_fidelity_confusion_diagonal_is_row_minimum(sigs) -> None:
    for demo_seed, gen_seed in zip(DEMO_SEEDS, GEN_SEEDS):
        demos = {st: sigs[(st, demo_seed)] for st in STYLES}
        gens = {st: sigs[(st, gen_seed)] for st in STYLES}
        c = confusion(gens, demos)
        for st in STYLES:
            row = c[st]
            assert min(row, key=row.get) == st, f"seeds {demo_seed}/{gen_seed}: {st} row {row}"


def test_create_constraints_never_violated(runs) -> None:
    for (style, seed), (_, _, robot) in runs.items():
        left, right, lateral = _wheels(robot)
        assert np.max(np.abs(lateral)) < 1e-9, f"{style}/{seed}: sideways motion"
        assert np.max(np.abs(left)) <= 0.5 + 1e-9 and np.max(np.abs(right)) <= 0.5 + 1e-9, f"{style}/{seed}"
        assert np.max(np.abs(np.diff(left))) <= 1.0 * DT + 1e-9, f"{style}/{seed}: left wheel acceleration"
        assert np.max(np.abs(np.diff(right))) <= 1.0 * DT + 1e-9, f"{style}/{seed}: right wheel acceleration"
        assert np.all(np.abs(robot[:, :2]) <= 3.0 - 0.17), f"{style}/{seed}: left the arena"


def test_first_step_starts_from_rest() -> None:
    d = Demonstrator("burglar", DemonstratorConfig(start=(0.0, 0.0, 0.0)), seed=0)
    x, y, th = d.step(DT, (2.0, 0.0, math.pi))
    assert abs(x) <= 1.0 * DT * DT + 1e-12  # one tick at the speed one tick of full acceleration gives
    assert max(abs(s) for s in d.wheel_speeds) <= 1.0 * DT + 1e-12


def test_deterministic_for_a_seed() -> None:
    a = run_demonstration("happy", 10.0, RATE, 5)
    b = run_demonstration("happy", 10.0, RATE, 5)
    c = run_demonstration("happy", 10.0, RATE, 6)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[2], c[2])
    t, leader, robot = a
    assert t.shape == (400,) and leader.shape == robot.shape == (400, 3)
    assert t[0] == pytest.approx(DT) and t[-1] == pytest.approx(10.0)


def test_unknown_style() -> None:
    with pytest.raises(UnknownStyleError, match=r"unknown style 'sneaky' \(known: burglar, happy, polite, stalker\)"):
        Demonstrator("sneaky")
    assert issubclass(UnknownStyleError, ValueError)
    assert set(STYLES) == set(STYLE_RANGES) == {"polite", "stalker", "happy", "burglar"}


def test_input_errors() -> None:
    d = Demonstrator("polite")
    with pytest.raises(DemonstratorConfigError, match="leader_pose"):
        d.step(DT, (0.0, float("nan"), 0.0))
    with pytest.raises(DemonstratorConfigError, match="leader_pose"):
        d.step(DT, (0.0, 1.0))  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="dt"):
        d.step(-DT, (0.0, 0.0, 0.0))
    with pytest.raises(DemonstratorConfigError, match="start_distance"):
        DemonstratorConfig(start_distance=(2.0, 1.0))
    with pytest.raises(DemonstratorConfigError, match="rate"):
        run_demonstration("polite", rate=0)


# -- each style's character, against scripted people -------------------------------------------------------------

def _drive(style: str, walker: ScriptedWalker, start: tuple[float, float, float], seconds: float, seed: int = 0):
    d = Demonstrator(style, DemonstratorConfig(start=start), seed=seed)
    leader, robot = [], []
    for _ in range(int(seconds * RATE)):
        lp = walker.step(DT)
        leader.append(lp)
        robot.append(d.step(DT, lp))
    return np.array(leader), np.array(robot)


def _standing(x: float, y: float, theta: float) -> ScriptedWalker:
    return ScriptedWalker(ScriptedPath.from_rows([(0.0, x, y, theta), (1.0, x, y, theta)]))


def test_polite_follows_and_stops_when_the_person_stops() -> None:
    # the person strolls 2 m at 0.25 m/s, then stands
    walk = ScriptedWalker(ScriptedPath.from_rows([(0, -1.0, 0.0), (8, 1.0, 0.0), (30, 1.0, 0.0)]))
    leader, robot = _drive("polite", walk, (-2.4, 0.0, 0.0), 20.0)
    sig = signature(leader, robot, RATE)
    t = np.arange(1, len(sig["speed"]) + 1) * DT
    assert np.max(sig["speed"][t < 8]) > 0.15  # it followed
    assert np.max(sig["speed"]) <= 0.35  # slowly
    assert np.max(np.abs(sig["speed"][t > 10])) < 0.02  # and stopped with the person
    assert np.all(sig["distance"] >= 0.9) and np.all(sig["distance"][t > 10] <= 1.6)
    assert np.all(robot[:, 0] < leader[:, 0])  # behind


def test_stalker_freezes_when_faced_and_creeps_behind_the_back() -> None:
    # the person looks at the robot: it does not move
    _, robot = _drive("stalker", _standing(0.0, 0.0, 0.0), (2.5, 0.0, math.pi), 15.0)
    assert np.all(robot == robot[0])
    # the person turns their back: it creeps closer, slowly
    leader, robot = _drive("stalker", _standing(0.0, 0.0, math.pi), (3.0, 0.0, math.pi), 20.0)
    sig = signature(leader, robot, RATE)
    assert sig["distance"][-1] < 2.5
    assert np.max(sig["speed"]) < 0.25


def test_happy_circles_the_person() -> None:
    leader, robot = _drive("happy", _standing(0.0, 0.0, 0.0), (2.0, 0.0, math.pi), 60.0, seed=3)
    sig = signature(leader, robot, RATE)
    angle = np.unwrap(np.arctan2(robot[:, 1], robot[:, 0]))
    assert np.sum(np.abs(np.diff(angle))) > 4 * math.pi  # went round (either way) at least twice in total
    assert np.mean(sig["distance"][400:]) < 1.3
    assert np.mean(np.abs(sig["turn_rate"])) > 0.6  # wiggles


def test_burglar_charges_and_retreats() -> None:
    leader, robot = _drive("burglar", _standing(0.0, 0.0, 0.0), (2.0, 1.0, 0.0), 60.0, seed=2)
    sig = signature(leader, robot, RATE)
    d = sig["distance"]
    close = d < 0.8
    strikes = int(np.sum(close[1:] & ~close[:-1]))
    assert strikes >= 4
    assert np.max(d[200:]) > 2.0
    assert np.min(sig["speed"]) < -0.35 and np.max(sig["speed"]) > 0.45  # fast both ways
    assert np.mean(np.abs(sig["speed"]) < 0.05) > 0.1  # with hard stops
