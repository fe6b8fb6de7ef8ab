"""Synthetic demonstrations for the matcher tests: a leader walking a smooth path and a follower with a style."""
from __future__ import annotations

import numpy as np

RATE = 40.0


def leader_walk(n: int, seed: int = 0, rate: float = RATE) -> np.ndarray:
    """n×3 poses of a leader walking with varying speed and turning."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    ph = rng.uniform(0, 2 * np.pi, 4)
    v = 0.5 + 0.3 * np.sin(k / 37.0 + ph[0]) + 0.1 * np.sin(k / 5.3 + ph[1])
    w = 0.8 * np.sin(k / 23.0 + ph[2]) + 0.3 * np.sin(k / 7.1 + ph[3])
    th = np.cumsum(w) / rate
    x = np.cumsum(v * np.cos(th)) / rate
    y = np.cumsum(v * np.sin(th)) / rate
    return np.stack([x, y, th], axis=1)


def follower_style(leader: np.ndarray, back: float = -0.8, left: float = 0.5, wobble: float = 0.2) -> np.ndarray:
    """A follower keeping behind-left of the leader, its heading wobbling (a "style")."""
    n = leader.shape[0]
    c, s = np.cos(leader[:, 2]), np.sin(leader[:, 2])
    x = leader[:, 0] + c * back - s * left
    y = leader[:, 1] + s * back + c * left
    th = leader[:, 2] + wobble * np.sin(np.arange(n) / 11.0)
    return np.stack([x, y, th], axis=1)


def planar_demo(n: int, seed: int = 0, t0: float = 100.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, leader, follower) of a planar demonstration."""
    lead = leader_walk(n, seed)
    return t0 + np.arange(n) / RATE, lead, follower_style(lead)


LEADER_JOINTS = ["head_tilt", "body_roll", "body_pan", "body_tilt"]
FOLLOWER_JOINTS = ["f_head_tilt", "f_body_roll", "f_body_pan", "f_body_tilt"]


def joints_demo(n: int, seed: int = 0, t0: float = 100.0, period_s: float = 2.0, repeat_noise: float = 0.02) \
        -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, leader n×4, follower n×4): a periodic dance (the same move repeated with small variations), the
    follower answering the leader with a lag."""
    rng = np.random.default_rng(seed)
    k = np.arange(n)
    ph = 2 * np.pi * k / (period_s * RATE)
    amp = np.array([0.4, 0.3, 0.5, 0.2])
    lead = amp * np.sin(ph[:, None] + np.array([0.0, 0.7, 1.4, 2.1]))
    lead += np.cumsum(rng.normal(0, repeat_noise / 4, (n, 4)), axis=0) * 0.1 + rng.normal(0, repeat_noise, (n, 4))
    fol = np.roll(lead, 8, axis=0) * 0.8 + 0.05 * np.sin(ph[:, None] * 2)
    return t0 + k / RATE, lead, fol


def joints_state(names: list[str], pos: np.ndarray) -> dict:
    return {"name": list(names), "position": [float(v) for v in pos]}
