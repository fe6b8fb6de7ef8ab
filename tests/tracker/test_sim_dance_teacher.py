"""Tests of the scripted dance teacher (services/tracker/sim_dance_teacher.py)."""

from __future__ import annotations

import numpy as np
import pytest

from services.tracker.sim_dance_teacher import (DANCE_STYLES, DanceTeacherConfig, DanceTeacherError,
                                                SimDanceTeacher, UnknownDanceStyleError, run_dance)
from services.tracker.sim_puppet import JOINT_NAMES, SimPuppet

RATE = 40.0
DT = 1.0 / RATE


def _with_puppet(style: str, seed: int, seconds: float = 60.0, config: DanceTeacherConfig | None = None):
    puppet = SimPuppet(seed=seed)
    teacher = SimDanceTeacher(style, config, seed=seed + 1000)
    lead, foll = [], []
    for _ in range(int(seconds * RATE)):
        _, lp = puppet.step(DT)
        names, fp = teacher.step(DT, lp)
        assert names == JOINT_NAMES
        lead.append(lp)
        foll.append(fp)
    return teacher, np.array(lead), np.array(foll)


def _lagged_corr(lead: np.ndarray, foll: np.ndarray, lag: int) -> np.ndarray:
    return np.array([np.corrcoef(lead[: len(lead) - lag, j], foll[lag:, j])[0, 1] for j in range(4)])


@pytest.fixture(scope="module")
def dances():
    return {(st, seed): _with_puppet(st, seed) for st in DANCE_STYLES for seed in (1, 2)}


@pytest.mark.slow
def test_limits(dances) -> None:
    for (style, _), (teacher, _, foll) in dances.items():
        assert np.all(np.abs(foll) <= 1.0)
        assert np.max(np.abs(np.diff(foll, axis=0))) <= teacher.config.max_speed * DT + 1e-12, style


def test_styles_distinct(dances) -> None:
    for seed in (1, 2):
        signs = {}
        for style in DANCE_STYLES:
            teacher, lead, foll = dances[(style, seed)]
            lag = int(round(teacher.delay * RATE))
            signs[style] = _lagged_corr(lead, foll, lag)
        # mirror: head and tilt copied, roll and pan negated; counter: the opposite; sway: its own dance
        assert np.all(signs["mirror"] * np.array([1, -1, -1, 1]) > 0.8), signs["mirror"]
        assert np.all(signs["counter"] * np.array([-1, 1, 1, -1]) > 0.8), signs["counter"]
        assert np.all(np.abs(signs["sway"]) < 0.3), signs["sway"]
        _, _, sway = dances[("sway", seed)]
        spectrum = np.abs(np.fft.rfft(sway[:, 1] - sway[:, 1].mean()))
        peak = np.fft.rfftfreq(len(sway), DT)[np.argmax(spectrum)]
        assert 0.25 <= peak <= 0.55  # slow sway, not the beat (~1.7-2 Hz)


def test_reaction_delay(dances) -> None:
    for seed in (1, 2):
        teacher, lead, foll = dances[("mirror", seed)]
        assert 0.15 <= teacher.delay <= 0.25
        lags = np.arange(0, 30)
        score = [np.mean(np.abs(_lagged_corr(lead, foll, int(k)))) for k in lags]
        best = lags[int(np.argmax(score))] * DT
        assert best == pytest.approx(teacher.delay, abs=0.05)


def test_sway_follows_the_leaders_energy() -> None:
    calm = SimDanceTeacher("sway", seed=3)
    lively = SimDanceTeacher("sway", seed=3)
    puppet = SimPuppet(seed=3)
    a, b = [], []
    for _ in range(int(30 * RATE)):
        a.append(calm.step(DT, (0.0, 0.0, 0.0, 0.0))[1])
        b.append(lively.step(DT, puppet.step(DT)[1])[1])
    a, b = np.array(a)[200:], np.array(b)[200:]
    assert np.sqrt(np.mean(b[:, 1] ** 2)) > 2.0 * np.sqrt(np.mean(a[:, 1] ** 2))
    assert lively.energy > calm.energy


def test_deterministic_and_run_dance() -> None:
    a = run_dance("counter", 10.0, RATE, 7)
    b = run_dance("counter", 10.0, RATE, 7)
    c = run_dance("counter", 10.0, RATE, 8)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[2], c[2])
    assert a[1].shape == a[2].shape == (400, 4)


def test_inputs() -> None:
    t = SimDanceTeacher("mirror")
    names, pos = t.step(DT, {"head_tilt": 0.1, "body_roll": 0.2, "body_pan": 0.0, "body_tilt": 0.0, "extra": 5})
    assert names == JOINT_NAMES and len(pos) == 4
    with pytest.raises(DanceTeacherError, match="joint 'body_pan' missing"):
        t.step(DT, {"head_tilt": 0.1, "body_roll": 0.2, "body_tilt": 0.0})
    with pytest.raises(DanceTeacherError, match="expected 4 values"):
        t.step(DT, (0.1, 0.2))
    with pytest.raises(DanceTeacherError, match="body_roll: not finite"):
        t.step(DT, (0.1, float("inf"), 0.0, 0.0))
    with pytest.raises(UnknownDanceStyleError, match="known: mirror, counter, sway"):
        SimDanceTeacher("tango")
    with pytest.raises(DanceTeacherError, match="max_speed"):
        DanceTeacherConfig(max_speed=0.0)
    # a slow spine lags behind a big step by its speed limit
    slow = SimDanceTeacher("mirror", DanceTeacherConfig(max_speed=1.0, delay=(0.0, 0.0), drift=0.0), seed=0)
    for _ in range(10):
        _, pos = slow.step(DT, (0.9, 0.0, 0.0, 0.0))
    assert pos[0] == pytest.approx(10 * 1.0 * DT)
