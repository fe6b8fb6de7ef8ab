"""Tests of the dancing leader puppet (services/tracker/sim_puppet.py)."""

from __future__ import annotations

import numpy as np
import pytest

from services.tracker.sim_puppet import JOINT_NAMES, MOVES, PuppetConfig, PuppetConfigError, SimPuppet

RATE = 40.0
DT = 1.0 / RATE


def _dance(seed: int, seconds: float = 60.0, config: PuppetConfig | None = None):
    p = SimPuppet(config, seed)
    pos, moves = [], []
    for _ in range(int(seconds * RATE)):
        names, q = p.step(DT)
        assert names == JOINT_NAMES
        pos.append(q)
        moves.append(p.move)
    return p, np.array(pos), moves


def test_names_and_joint_limits() -> None:
    assert JOINT_NAMES == ("head_tilt", "body_roll", "body_pan", "body_tilt")
    for seed in range(5):
        _, pos, _ = _dance(seed)
        assert pos.shape == (2400, 4)
        assert np.all(np.abs(pos) <= 1.0)
        assert np.all(np.std(pos, axis=0) > 0.02)  # every joint dances at some point


def test_deterministic_for_a_seed() -> None:
    _, a, ma = _dance(4, 20.0)
    _, b, mb = _dance(4, 20.0)
    _, c, _ = _dance(5, 20.0)
    assert np.array_equal(a, b) and ma == mb
    assert not np.array_equal(a, c)


def test_tempo_and_moves_switch_on_bars() -> None:
    for seed in range(5):
        p, _, moves = _dance(seed)
        assert 100.0 <= p.tempo_bpm <= 120.0
        assert all(m in MOVES for m in moves)
        changes = [k for k in range(1, len(moves)) if moves[k] != moves[k - 1]]
        assert len(set(moves)) >= 3 and len(changes) >= 4  # 60 s at ~110 bpm is ~27 bars
        beats_per_tick = p.tempo_bpm / 60.0 * DT
        for k in changes:  # a change falls on the tick that crosses a bar line
            beat = (k + 1) * beats_per_tick
            assert (beat % 4.0) < beats_per_tick + 1e-9
        spans = np.diff([0] + changes) * beats_per_tick
        assert np.all(spans[1:] >= 2 * 4 - 2 * beats_per_tick) and np.all(spans <= 4 * 4 + 2 * beats_per_tick)


def test_smooth_motion() -> None:
    for seed in range(5):
        _, pos, _ = _dance(seed)
        speed = np.abs(np.diff(pos, axis=0)) * RATE
        assert np.max(speed) < 8.0  # rad/s: no jumps, also across move changes
        accel = np.abs(np.diff(pos, n=2, axis=0)) * RATE * RATE
        assert np.max(accel) < 150.0


def test_beat_locked() -> None:
    p, pos, _ = _dance(2, 120.0, PuppetConfig(moves=("nod", "bounce")))  # both once a beat
    spectrum = np.abs(np.fft.rfft(pos[:, 0] - pos[:, 0].mean()))
    freqs = np.fft.rfftfreq(len(pos), DT)
    assert freqs[np.argmax(spectrum)] == pytest.approx(p.tempo_bpm / 60.0, abs=0.03)


def test_config_errors() -> None:
    with pytest.raises(PuppetConfigError, match="moves: unknown move 'moonwalk'"):
        PuppetConfig(moves=("nod", "moonwalk"))
    with pytest.raises(PuppetConfigError, match="tempo_bpm"):
        PuppetConfig(tempo_bpm=(120.0, 100.0))
    with pytest.raises(PuppetConfigError, match="bars_per_move"):
        PuppetConfig(bars_per_move=(0, 2))
    with pytest.raises(ValueError, match="dt"):
        SimPuppet().step(float("nan"))
    single = SimPuppet(PuppetConfig(moves=("sway",)), seed=0)
    for _ in range(2000):
        single.step(DT)
    assert single.move == "sway"
