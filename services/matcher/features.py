"""Per-tick feature vectors of the style matcher (docs/ALGORITHMS.md §1.2) and their normalisation.

planar (seed 000), from the leader's and the follower's floor poses ``(x, y, theta)``, in this order:

    group               feature                 unit
    follower_motion     follower_v              m/s    forward speed (displacement on the previous heading / dt)
                        follower_omega          rad/s  turn rate (wrapped heading difference / dt)
    leader_motion       leader_v, leader_omega  same, for the leader
    relative_position   leader_in_follower_x/y  m      the leader's position in the follower's frame
                        follower_in_leader_x/y  m      the follower's position in the leader's frame
    look                follower_look_sin/cos   1      direction of the leader seen from the follower, relative
                                                       to the follower's heading (cos = 1: looks straight at it)
                        leader_look_sin/cos     1      the same seen from the leader

Velocities are finite differences over one tick (``dt`` = time between the two ticks), lightly filtered by
exponential smoothing ``s += alpha·(raw - s)`` starting from 0; the first tick of a recording (or of play) has
raw velocity 0. The batch function over a whole recording and the stateful ``FeatureExtractor`` compute the same
numbers (to rounding).

joints (seed 001): the leader's joint positions then the follower's, groups ``leader`` and ``follower``; names
``leader.<joint>`` and ``follower.<joint>``.

Normalisation: ``(raw - mean) · weight_of_group / std`` with mean and std per feature over all training frames
(a std below ``STD_FLOOR`` counts as 1: a feature constant in training is compared in its own units). The mean
does not change distances; subtracting it keeps the search's dot products well conditioned.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from common.geometry import wrap_angle
from common.config import check_fields, option

KINDS = ("planar", "joints")

PLANAR_FEATURES: tuple[str, ...] = (
    "follower_v", "follower_omega", "leader_v", "leader_omega",
    "leader_in_follower_x", "leader_in_follower_y", "follower_in_leader_x", "follower_in_leader_y",
    "follower_look_sin", "follower_look_cos", "leader_look_sin", "leader_look_cos",
)
PLANAR_GROUPS: tuple[str, ...] = (
    "follower_motion", "follower_motion", "leader_motion", "leader_motion",
    "relative_position", "relative_position", "relative_position", "relative_position",
    "look", "look", "look", "look",
)
# each planar feature of a recording's left-right mirror image (datasets.mirrored) is the original's times this
PLANAR_MIRROR = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, -1.0, 1.0, -1.0, 1.0])
JOINTS_GROUPS: tuple[str, ...] = ("leader", "follower")
GROUPS = {"planar": tuple(dict.fromkeys(PLANAR_GROUPS)), "joints": JOINTS_GROUPS}

STD_FLOOR = 1e-9  # a training std below this counts as 1 (feature constant in training); our choice
_CLOSE = 1e-9     # m; two poses closer than this look "straight ahead" at each other; our choice
_EMA_BLOCK = 256  # frames per block of the vectorised exponential smoothing; our choice


class FeatureError(ValueError):
    """Bad state or feature input; the message names the field at fault."""


@dataclass
class FeatureConfig:
    kind: str = option("planar", choices=KINDS)  # "planar" (seed 000) or "joints" (seed 001)
    rate: float = option(40.0, gt=0)  # nominal tick rate, Hz (seeds 000 and 001); dt when two ticks share a time
    velocity_alpha: float = option(0.5, gt=0, le=1)  # exponential smoothing factor of finite-difference velocities; ours ("lightly")
    group_weights: dict[str, float] = field(default_factory=dict)  # group weights, default 1 (docs/ALGORITHMS.md §1.2)

    def check(self) -> None:
        check_fields(self, FeatureError, "{}")
        for g, w in self.group_weights.items():
            if g not in GROUPS[self.kind]:
                raise FeatureError(f"group_weights: unknown group {g!r} for {self.kind}; "
                                   f"expected {', '.join(GROUPS[self.kind])}")
            if not (isinstance(w, (int, float)) and math.isfinite(w) and w >= 0):
                raise FeatureError(f"group_weights.{g}: must be a finite number >= 0, got {w!r}")


# -- states -----------------------------------------------------------------------------------------------------
def planar_state(name: str, state: Any) -> tuple[float, float, float]:
    """Validate a planar state ``(x, y, theta)``."""
    try:
        x, y, th = (float(v) for v in state)
    except (TypeError, ValueError):
        raise FeatureError(f"{name}: expected (x, y, theta), got {state!r}") from None
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(th)):
        raise FeatureError(f"{name}: non-finite pose {state!r}")
    return x, y, th


def joints_state(name: str, state: Any, names: Sequence[str] | None = None) -> tuple[list[str], np.ndarray]:
    """Validate a joints state ``{name: [...], position: [...]}``; with ``names``, reorder to them."""
    if not isinstance(state, Mapping) or "name" not in state or "position" not in state:
        raise FeatureError(f"{name}: expected {{name: [...], position: [...]}}, got {type(state).__name__}")
    jn = list(state["name"])
    if any(not isinstance(j, str) for j in jn):
        raise FeatureError(f"{name}.name: expected strings")
    try:
        pos = np.asarray(state["position"], dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise FeatureError(f"{name}.position: expected numbers") from None
    if pos.shape[0] != len(jn):
        raise FeatureError(f"{name}.position: {pos.shape[0]} positions for {len(jn)} names")
    if len(set(jn)) != len(jn):
        raise FeatureError(f"{name}.name: duplicate joint name")
    if not np.all(np.isfinite(pos)):
        raise FeatureError(f"{name}.position: non-finite number")
    if names is not None and list(names) != jn:
        where = {j: k for k, j in enumerate(jn)}
        missing = [j for j in names if j not in where]
        if missing:
            raise FeatureError(f"{name}.name: missing joint {missing[0]!r}")
        pos = pos[[where[j] for j in names]]
        jn = list(names)
    return jn, pos


def feature_names(kind: str, leader_joints: Sequence[str] = (), follower_joints: Sequence[str] = ()) \
        -> tuple[list[str], list[str]]:
    """(feature names, group of each feature) for ``kind``."""
    if kind == "planar":
        return list(PLANAR_FEATURES), list(PLANAR_GROUPS)
    if kind == "joints":
        names = [f"leader.{j}" for j in leader_joints] + [f"follower.{j}" for j in follower_joints]
        groups = ["leader"] * len(leader_joints) + ["follower"] * len(follower_joints)
        return names, groups
    raise FeatureError(f"kind: unknown {kind!r}")


# -- batch ------------------------------------------------------------------------------------------------------
def ema(raw: np.ndarray, alpha: float) -> np.ndarray:
    """Exponential smoothing along axis 0, ``s_k = s_{k-1} + alpha·(raw_k - s_{k-1})`` with ``s_{-1} = 0``,
    vectorised in blocks (a lower-triangular matrix product per block, a carry between blocks)."""
    raw = np.asarray(raw, dtype=np.float64)
    n = raw.shape[0]
    if alpha >= 1.0 or n == 0:
        return raw.copy()
    flat = raw.reshape(n, -1)
    B = min(_EMA_BLOCK, n)
    nb = -(-n // B)
    pad = np.zeros((nb * B, flat.shape[1]))
    pad[:n] = flat
    k = np.arange(B)
    decay = (1.0 - alpha) ** k
    lag = k[:, None] - k[None, :]
    P = np.where(lag >= 0, alpha * (1.0 - alpha) ** np.maximum(lag, 0), 0.0)
    local = np.matmul(P, pad.reshape(nb, B, -1))                # zero initial state per block
    carry_decay = decay * (1.0 - alpha)                          # (1-a)^(k+1)
    prev = np.zeros(flat.shape[1])
    for b in range(nb):                                          # one step per block of B frames
        local[b] += carry_decay[:, None] * prev
        prev = local[b, -1]
    return local.reshape(nb * B, -1)[:n].reshape(raw.shape)


def _frame_dt(t: np.ndarray, rate: float) -> np.ndarray:
    dt = np.diff(t)
    return np.where(dt > 1e-6, dt, 1.0 / rate)


def _planar_velocity(t: np.ndarray, p: np.ndarray, rate: float) -> np.ndarray:
    """Raw (v, omega) per frame; 0 at the first frame."""
    out = np.zeros((p.shape[0], 2))
    if p.shape[0] > 1:
        dt = _frame_dt(t, rate)
        d = np.diff(p[:, :2], axis=0)
        th0 = p[:-1, 2]
        out[1:, 0] = (d[:, 0] * np.cos(th0) + d[:, 1] * np.sin(th0)) / dt
        out[1:, 1] = wrap_angle(np.diff(p[:, 2])) / dt
    return out


def _in_frame(origin: np.ndarray, other: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position of ``other`` in the frame of ``origin`` (arrays of poses)."""
    dx = other[..., 0] - origin[..., 0]
    dy = other[..., 1] - origin[..., 1]
    c, s = np.cos(origin[..., 2]), np.sin(origin[..., 2])
    return c * dx + s * dy, -s * dx + c * dy


def _look(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    r = np.hypot(x, y)
    close = r < _CLOSE
    safe = np.where(close, 1.0, r)
    return np.where(close, 0.0, y / safe), np.where(close, 1.0, x / safe)


def planar_static(leader: np.ndarray, follower: np.ndarray) -> np.ndarray:
    """The position/look part of the planar features (8 columns, from groups relative_position and look)."""
    lx, ly = _in_frame(follower, leader)
    fx, fy = _in_frame(leader, follower)
    fs, fc = _look(lx, ly)
    ls, lc = _look(fx, fy)
    return np.stack([lx, ly, fx, fy, fs, fc, ls, lc], axis=-1)


def planar_features(t: np.ndarray, leader: np.ndarray, follower: np.ndarray, rate: float = 40.0,
                    velocity_alpha: float = 0.5) -> np.ndarray:
    """Planar features (n×12, ``PLANAR_FEATURES`` order) of one recording: times ``t`` (n), poses n×3."""
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    leader = np.asarray(leader, dtype=np.float64)
    follower = np.asarray(follower, dtype=np.float64)
    n = t.shape[0]
    for name, arr in (("leader", leader), ("follower", follower)):
        if arr.shape != (n, 3):
            raise FeatureError(f"{name}: expected {n}×3 poses, got shape {arr.shape}")
    vel = np.concatenate([_planar_velocity(t, follower, rate), _planar_velocity(t, leader, rate)], axis=1)
    vel = ema(vel, velocity_alpha)
    return np.concatenate([vel, planar_static(leader, follower)], axis=1)


def joints_features(leader: np.ndarray, follower: np.ndarray) -> np.ndarray:
    """Joints features (n×(Jl+Jf)): leader positions then follower positions."""
    leader = np.asarray(leader, dtype=np.float64)
    follower = np.asarray(follower, dtype=np.float64)
    if leader.ndim != 2 or follower.ndim != 2 or leader.shape[0] != follower.shape[0]:
        raise FeatureError(f"follower: shapes {leader.shape} and {follower.shape} do not match frame by frame")
    return np.concatenate([leader, follower], axis=1)


# -- per tick ---------------------------------------------------------------------------------------------------
class FeatureExtractor:
    """Live features, one tick at a time (keeps the previous poses and the smoothed velocities)."""

    def __init__(self, config: FeatureConfig, leader_joints: Sequence[str] | None = None,
                 follower_joints: Sequence[str] | None = None) -> None:
        config.check()
        self.config = config
        self.leader_joints = list(leader_joints) if leader_joints is not None else None
        self.follower_joints = list(follower_joints) if follower_joints is not None else None
        self.reset()

    def reset(self) -> None:
        self._prev: tuple[float, tuple[float, float, float], tuple[float, float, float]] | None = None
        self._vel = [0.0, 0.0, 0.0, 0.0]

    @property
    def names(self) -> list[str]:
        return feature_names(self.config.kind, self.leader_joints or (), self.follower_joints or ())[0]

    def update(self, now: float, leader_state: Any, follower_state: Any) -> np.ndarray:
        """Raw (un-normalised) features of this tick."""
        if self.config.kind == "joints":
            ln, lp = joints_state("leader", leader_state, self.leader_joints)
            fn, fp = joints_state("follower", follower_state, self.follower_joints)
            self.leader_joints, self.follower_joints = ln, fn
            return np.concatenate([lp, fp])
        # plain floats, one pose at a time: NumPy calls on 3-element arrays cost more than the arithmetic; the
        # operations are those of ``planar_features`` in the same order, so the numbers are the same
        lead = planar_state("leader", leader_state)
        fol = planar_state("follower", follower_state)
        raw = [0.0, 0.0, 0.0, 0.0]
        if self._prev is not None:
            t0, l0, f0 = self._prev
            dt = now - t0
            if not dt > 1e-6:
                dt = 1.0 / self.config.rate
            for k, (p0, p1) in enumerate(((f0, fol), (l0, lead))):
                dx, dy = p1[0] - p0[0], p1[1] - p0[1]
                raw[2 * k] = (dx * math.cos(p0[2]) + dy * math.sin(p0[2])) / dt
                raw[2 * k + 1] = wrap_angle(p1[2] - p0[2]) / dt
        self._prev = (now, lead, fol)
        a = self.config.velocity_alpha
        self._vel = [v + a * (r - v) for v, r in zip(self._vel, raw)]
        lx, ly = _in_frame_one(fol, lead)
        fx, fy = _in_frame_one(lead, fol)
        return np.array(self._vel + [lx, ly, fx, fy, *_look_one(lx, ly), *_look_one(fx, fy)])


def _in_frame_one(origin: tuple[float, float, float], other: tuple[float, float, float]) -> tuple[float, float]:
    """``_in_frame`` of one pair of poses, in floats."""
    dx, dy = other[0] - origin[0], other[1] - origin[1]
    c, s = math.cos(origin[2]), math.sin(origin[2])
    return c * dx + s * dy, -s * dx + c * dy


def _look_one(x: float, y: float) -> tuple[float, float]:
    """``_look`` of one point; NumPy's hypot (``math.hypot`` rounds differently in the last bit)."""
    r = float(np.hypot(x, y))
    if r < _CLOSE:
        return 0.0, 1.0
    return y / r, x / r


def batch_features(kind: str, t: np.ndarray, leader: np.ndarray, follower: np.ndarray,
                   config: FeatureConfig | None = None) -> np.ndarray:
    """Raw features of a whole recording (same numbers as feeding it tick by tick to ``FeatureExtractor``)."""
    cfg = config or FeatureConfig(kind=kind)
    if kind == "planar":
        return planar_features(t, leader, follower, cfg.rate, cfg.velocity_alpha)
    if kind == "joints":
        return joints_features(leader, follower)
    raise FeatureError(f"kind: unknown {kind!r}")


# -- normalisation ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Normaliser:
    """``(raw - mean) · scale`` with ``scale = weight_of_group / std``."""

    mean: np.ndarray
    scale: np.ndarray

    @classmethod
    def fit(cls, frames: Sequence[np.ndarray], groups: Sequence[str],
            group_weights: Mapping[str, float] | None = None) -> Normaliser:
        """Per-feature mean and std over all training frames (a list of n_k×F arrays)."""
        blocks = [np.asarray(b, dtype=np.float64) for b in frames if len(b)]
        F = len(groups)
        if not blocks:
            return cls(np.zeros(F), np.array([float((group_weights or {}).get(g, 1.0)) for g in groups]))
        allf = np.concatenate(blocks, axis=0)
        if allf.shape[1] != F:
            raise FeatureError(f"frames: {allf.shape[1]} features but {F} groups")
        mean = allf.mean(axis=0)
        std = allf.std(axis=0)
        std = np.where(std < STD_FLOOR, 1.0, std)
        w = np.array([float((group_weights or {}).get(g, 1.0)) for g in groups])
        return cls(mean, w / std)

    def apply(self, raw: np.ndarray) -> np.ndarray:
        return (np.asarray(raw, dtype=np.float64) - self.mean) * self.scale
